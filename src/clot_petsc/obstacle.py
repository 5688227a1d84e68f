"""Rigid obstacles held by stiff tethers ("target points"), with drag and lift.

Each marker k is tied to a fixed target Y_k by a spring, F_k = kappa_t (Y_k - X_k), and
otherwise moves with the fluid, so the body stays (almost) where it is put and the
fluid goes around it.  The coupled integrator applies the tether implicitly with the same
marker-space solve as the clot's bonds (:mod:`clot_petsc.ib.implicit`), with
K = kappa_t I: a tether as stiff as one likes stays stable.  Drag and lift are the force
the fluid exerts on the body, minus the sum of the tether forces spread into the fluid.
"""
from __future__ import annotations

import numpy as np

from .body import Body, StepRecord
from .errors import SceneError
from .io.atomic import write_csv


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


class TetheredBody(Body):
    """A set of markers tethered to their initial positions.

    Parameters
    ----------
    X : (n, 2)
        Marker (and target) positions.
    stiffness : float
        Tether constant kappa_t (dimensionless force per length).
    dt : float
    """

    name = "obstacle"

    def __init__(self, X, stiffness, dt):
        self.Y = np.array(X, dtype=float)
        self.X = self.Y.copy()
        self.kt, self.dt = float(stiffness), float(dt)
        self.K = self.kt * np.eye(2 * len(self.X))   # (one object: never rebuilt)
        self.history = []

    def markers(self):
        return self.X

    def stiffness(self, rebuild=True):
        return self.K

    def begin_step(self, X):
        return StepRecord(X=X, F=self.kt * (self.Y - X))

    def move(self, rec, step):
        rec.X1 = self.X = rec.X + self.dt * rec.U

    def record(self, rec, step, t):
        drag, lift = -rec.F_applied.sum(axis=0)
        self.history.append(dict(step=int(step), t=float(t), drag=float(drag),
                                 lift=float(lift),
                                 max_offset=float(np.abs(self.X - self.Y).max())))

    def state(self):
        return {"X": self.X, "history": self.history}

    def set_state(self, st):
        self.X = np.array(st["X"])
        self.history = list(st["history"])

    def summary(self):
        if not self.history:
            return {}
        h = self.history[-1]
        return {"drag": h["drag"], "lift": h["lift"], "max_offset": h["max_offset"]}

    def write_records(self, out):
        if self.history:
            write_csv(out / "obstacle.csv", self.history)

def build_obstacle(scene, grid):
    """The TetheredBody a scene's [obstacle] section describes."""
    o = scene["obstacle"]
    ds = o["spacing"] * min(grid.hx, grid.hy)
    if o["shape"] == "circle":
        X = circle_markers(o["cx"], o["cy"], o["radius"], ds)
    else:
        X = polygon_markers(o["vertices"], ds)
    return TetheredBody(X, o["stiffness"], scene["time"]["dt"])
