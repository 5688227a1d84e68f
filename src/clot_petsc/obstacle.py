"""Rigid obstacles held by stiff tethers ("target points"), with drag and lift.

Each marker k is tied to a fixed target Y_k by a spring, F_k = kappa_t (Y_k - X_k), and
otherwise moves with the fluid, so the body stays (almost) where it is put and the
fluid goes around it.  The coupled integrator applies the tether implicitly with the same
marker-space solve as the clot's bonds (:mod:`clot_petsc.ib.implicit`), with
K = kappa_t I: a tether as stiff as one likes stays stable, and as kappa_t grows the
solve becomes the rigid constraint J u^{n+1} = 0 with the tether forces its Lagrange
multipliers (the immersed-boundary projection of Taira & Colonius 2007, without the
viscous term in the marker system).  The defaults (markers one cell apart, kappa_t =
1e6) are that limit to 1e-5 in the drag.  Drag and lift are the force the fluid exerts
on the body, minus the sum of the tether forces spread into the fluid.

A delta kernel makes the surface the fluid sees lie outside the markers, by a fraction
of a cell that depends on the kernel (:data:`SURFACE_OFFSET`); the markers are placed
that far inside the outline (``obstacle.retract``), so the body has the size it is
given (docs/benchmarks/cylinder_drag.md: the cylinder's drag 5 % high at 20 cells per
diameter without it).
"""
from __future__ import annotations

import numpy as np

from .body import Body, StepRecord
from .errors import SceneError
from .io.rowfile import RowFile


#: How far outside its markers a body's surface lies for the fluid, in grid spacings, per
#: kernel: the no-slip wall of a flat IB plate in Poiseuille flow fitted by the profile's
#: zero (docs/benchmarks/cylinder_drag.md): peskin4 and cosine4 0.50 (0.44 at twice the
#: resolution), roma3 and hat2 0.30, peskin6 0.61.  ``obstacle.retract = -1`` places the
#: markers this far inside the outline, so that the surface the fluid sees is the outline.
SURFACE_OFFSET = {"peskin4": 0.5, "cosine4": 0.5, "roma3": 0.3, "hat2": 0.3, "peskin6": 0.6}


def retraction(o):
    """The markers' inset from the outline of an [obstacle] section, in grid spacings."""
    return SURFACE_OFFSET[o["kernel"]] if o["retract"] < 0 else o["retract"]


def circle_markers(cx, cy, radius, spacing):
    """Markers on a circle, about ``spacing`` apart (at least 8)."""
    n = max(8, int(np.ceil(2 * np.pi * radius / spacing)))
    th = 2 * np.pi * (np.arange(n) + 0.5) / n
    return np.stack([cx + radius * np.cos(th), cy + radius * np.sin(th)], axis=1)


def inset_polygon(vertices, d):
    """The polygon whose edges lie ``d`` inside the given one's (each edge moved along
    its inward normal, the vertices mitred)."""
    V = np.asarray(vertices, dtype=float)
    if d == 0:
        return V
    x, y = V[:, 0], V[:, 1]
    sign = 1.0 if np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0 else -1.0
    E = np.roll(V, -1, axis=0) - V                       # edge k: V_k -> V_k+1
    n = sign * np.stack([-E[:, 1], E[:, 0]], axis=1)     # inward normals
    n /= np.linalg.norm(n, axis=1)[:, None]
    n0 = np.roll(n, 1, axis=0)                           # the edge before each vertex
    return V + d * (n0 + n) / (1.0 + (n0 * n).sum(axis=1))[:, None]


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
        self.table = RowFile("obstacle.csv")
        self._pending = None   # (set_state's count of rows in obstacle.csv)

    @property
    def history(self):
        """Drag, lift and the largest offset from the tether points, one dict a step
        (the rows of obstacle.csv)."""
        return self.table.rows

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
        # (the rows are in obstacle.csv, written just before a checkpoint; it counts them)
        return {"X": self.X, "records": self.table.state()}

    def set_state(self, st):
        self.X = np.array(st["X"])
        self._pending = st.get("records")
        # (a checkpoint that carried the rows itself; else restore_records reads them)
        self.table.set_rows(st["history"] if self._pending is None else [])

    def restore_records(self, folder):
        if self._pending is not None:
            self.table.restore(folder, self._pending)
            self._pending = None

    def flush_records(self, out):
        self.table.flush(out)

    def summary(self):
        if not self.history:
            return {}
        h = self.history[-1]
        return {"drag": h["drag"], "lift": h["lift"], "max_offset": h["max_offset"]}

    def write_records(self, out):
        self.table.flush(out)

def build_obstacle(scene, grid):
    """The TetheredBody a scene's [obstacle] section describes."""
    o = scene["obstacle"]
    h = min(grid.hx, grid.hy)
    ds, d = o["spacing"] * h, retraction(o) * h
    if o["shape"] == "circle":
        if d >= o["radius"]:
            raise SceneError(f"obstacle.retract = {retraction(o):g} cells ({d:g}) is not "
                             f"less than the radius {o['radius']:g}")
        X = circle_markers(o["cx"], o["cy"], o["radius"] - d, ds)
    else:
        X = polygon_markers(inset_polygon(o["vertices"], d), ds)
    return TetheredBody(X, o["stiffness"], scene["time"]["dt"])
