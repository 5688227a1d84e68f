"""Rigid obstacles held by stiff tethers ("target points"), with drag and lift.

Each marker k is tied to a fixed target Y_k by a spring, F_k = kappa_t (Y_k - X_k), and
otherwise moves with the fluid, so the body stays (almost) where it is put and the
fluid goes around it.  The tether is applied implicitly with the same marker-space solve
as the clot's bonds (:mod:`clot_petsc.ib.implicit`), with K = kappa_t I: a tether as
stiff as one likes stays stable.  Drag and lift are the force the fluid exerts on the
body, minus the sum of the tether forces spread into the fluid.
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from ..timing import phases
from .implicit import ImplicitForce
from .transfer import Transfer


def circle_markers(cx, cy, radius, spacing):
    """Markers on a circle, about ``spacing`` apart (at least 8)."""
    n = max(8, int(np.ceil(2 * np.pi * radius / spacing)))
    th = 2 * np.pi * (np.arange(n) + 0.5) / n
    return np.stack([cx + radius * np.cos(th), cy + radius * np.sin(th)], axis=1)


def polygon_markers(vertices, spacing):
    """Markers along a closed polygon's perimeter, evenly by arc length."""
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2 or len(V) < 3:
        raise SceneError("obstacle.vertices: need at least 3 [x, y] vertices")
    W = np.vstack([V, V[:1]])
    seg = np.linalg.norm(np.diff(W, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(8, int(np.ceil(s[-1] / spacing)))
    t = (np.arange(n) + 0.5) * s[-1] / n
    return np.stack([np.interp(t, s, W[:, 0]), np.interp(t, s, W[:, 1])], axis=1)


class TetheredBody:
    """A set of markers tethered to their initial positions.

    Parameters
    ----------
    X : (n, 2)
        Marker (and target) positions.
    grid : MACGrid
    stiffness : float
        Tether constant kappa_t (dimensionless force per length).
    dt : float
    kernel : str
    """

    def __init__(self, X, grid, stiffness, dt, kernel="peskin4"):
        self.Y = np.array(X, dtype=float)
        self.X = self.Y.copy()
        self.grid, self.kt, self.dt = grid, float(stiffness), float(dt)
        self.transfer = Transfer(grid, kernel=kernel)
        self.implicit = ImplicitForce(grid, kernel)
        self.K = self.kt * np.eye(2 * len(self.X))
        self.history = []
        self.timers = {}
        self._ph = phases(self.timers, "obstacle")

    def state(self):
        st = {"X": self.X, "history": self.history}
        if self.implicit._N_at is not None:
            st["N_at"] = self.implicit._N_at
        return st

    def set_state(self, st, stepper):
        self.X = np.array(st["X"])
        self.history = list(st["history"])
        if "N_at" in st:
            self.implicit.prepare(np.array(st["N_at"]), self.K, self.dt, stepper)

    def force(self, stepper):
        """Spread the known part of the tether force; return the stepper's callback."""
        with self._ph["obstacle"]:
            self._F0 = self.kt * (self.Y - self.X)
            self.implicit.prepare(self.X, self.K, self.dt, stepper)

        def fill(t, ru, rv, scale):   # (the stepper's body-force slot)
            self.transfer.spread(self.X, self._F0, ru, rv, add=True, scale=scale)
        return fill

    def after_projection(self, stepper):
        with self._ph["obstacle"]:
            self._U = self.implicit.correct(stepper)

    def finish(self, stepper):
        with self._ph["obstacle"]:
            self.X = self.X + self.dt * self._U
            F = self._F0 - self.dt * self.kt * self._U      # applied to the fluid
            drag, lift = -F.sum(axis=0)
            self.history.append(dict(step=int(stepper.step_count), t=float(stepper.t),
                                     drag=float(drag), lift=float(lift),
                                     max_offset=float(np.abs(self.X - self.Y).max())))


def build_obstacle(scene, grid):
    """The TetheredBody a scene's [obstacle] section describes."""
    o = scene["obstacle"]
    ds = o["spacing"] * min(grid.hx, grid.hy)
    if o["shape"] == "circle":
        X = circle_markers(o["cx"], o["cy"], o["radius"], ds)
    else:
        X = polygon_markers(o["vertices"], ds)
    return TetheredBody(X, grid, o["stiffness"], scene["time"]["dt"], kernel=o["kernel"])
