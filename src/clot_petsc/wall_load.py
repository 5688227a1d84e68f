"""What a wall-mounted clot hands to the wall each step, and the flow's check of it.

The clot is a bead network whose boundary beads are the immersed boundary; the fluid
inside them stands on the wall under the clot.  In the immersed-boundary reading of an
incompressible body (Peskin 2002, Acta Numerica 11:479, section 6; Boffi, Gastaldi,
Heltai & Peskin 2008, CMAME 197:2210) the Eulerian pressure in the region the body
occupies is the body's own pressure, the Lagrange multiplier of its incompressibility,
and its stress is -p I plus the elastic stress.  The clot's traction across its
footprint on the wall is therefore three forces, each measured here:

* ``adhesion``: the elastic part, concentrated in the anchor bonds (the clot's record);
* ``enclosed``: the pressure part, the force of the fluid inside the clot on the wall
  under its feet (pressure relative to the wall's beside the clot, and its wall shear;
  :class:`clot_petsc.fluid.traction.TransmittedLoad`);
* ``image``: the part of the boundary's force that the delta kernel's wall images hand
  straight to the wall instead of the fluid (the coupling's
  ``wall_share``).

Their sum, the ``wall_load``, is what the clot holds on the wall with, in a transient
as well as in a steady state.  The flow measures the same load independently, as the
momentum balance of a box around the clot (``transmitted``, without the momentum the
box's fluid gains: a steady-state measure); the two agree where the flow is steady
(tests/test_wall_load.py, docs/benchmarks/adhesion.md).  For a porous clot the same
split is Terzaghi's: the anchors carry the effective stress, the pore fluid the rest.
"""
from __future__ import annotations

import numpy as np

from .clot.network import ANCHOR, BOUNDARY
from .fluid.traction import TransmittedLoad

#: the diagnostics columns this adds to each step's row (x and y of each)
COLUMNS = ("transmitted", "enclosed", "image", "wall_load")


class ClotWallLoad:
    """The clot's load on the wall, split by where it goes, for each step's row.

    The flow's check, ``transmitted``, is the momentum balance of a box around the
    pieces on the wall, one cell beyond their markers' delta supports.  The box follows
    the clot: it is made again, ``SLACK`` cells larger than it must be, whenever the
    pieces on the wall reach beyond it.  ``transmitted`` is NaN on a step where no box
    fits the channel, or where a free piece's markers lie in the box (their force would
    count as the clot's).

    Parameters
    ----------
    stepper : clot_petsc.fluid.stepper.Stepper
    feet : list of (xa, xb)
        The wall intervals the clot stands on (runs of anchors).
    margin : float
        How far the box keeps from the markers (beyond their delta supports).
    force_scale : float
        N per metre of depth per unit of dimensionless force (rho U^2 L).
    """

    #: cells of room the box is made with beyond what the clot needs now
    SLACK = 4

    def __init__(self, stepper, feet, margin, force_scale):
        self.stepper, self.feet = stepper, [tuple(map(float, f)) for f in feet]
        self.margin, self.force_scale = float(margin), float(force_scale)
        #: where the pressure is the wall's beside the clot (the gauge of the enclosed
        #: fluid's force on the feet): the wall a margin beyond the outer feet
        self.reference = (self.feet[0][0] - self.margin, self.feet[-1][1] + self.margin)
        self.probe, self._key = None, None

    @classmethod
    def around(cls, net, stepper, support, force_scale):
        """The load of a clot network standing on its anchors (the feet: the runs of
        anchor beads on the wall), with a box one cell beyond its markers' delta
        supports (``support``: the kernel's half-width in cells); None for a network
        without anchors."""
        g = stepper.grid
        xa = np.sort(net.X[net.kind == ANCHOR, 0])
        if not len(xa) or not np.any(net.kind == BOUNDARY):
            return None
        cut = np.flatnonzero(np.diff(xa) > 4.0 * g.hx)
        feet = [(run[0], run[-1]) for run in np.split(xa, cut + 1)]
        return cls(stepper, feet, (support + 1.0) * max(g.hx, g.hy), force_scale)

    def _box_for(self, P):
        """The probe whose box holds the points P and the feet with the margin to
        spare (None where none fits the channel).  The box's sides are rounded outward
        to multiples of ``SLACK`` cells, as far as the channel allows, so that it depends
        on the clot's positions alone (a restart makes the same box) and is made again
        only when the clot crosses one."""
        g, m, k = self.stepper.grid, self.margin, self.SLACK
        eps = 1e-9   # (a side on a cell boundary stays there despite round-off)
        need0 = int(np.floor((min(P[:, 0].min(), self.feet[0][0]) - m) / g.hx + eps))
        need1 = int(np.ceil((max(P[:, 0].max(), self.feet[-1][1]) + m) / g.hx - eps))
        needy = int(np.ceil((P[:, 1].max() + m) / g.hy - eps))
        # rounded outward, within what ControlBox accepts (2 cells from the ends, 1 from
        # the upper wall) but never inside what the clot needs
        i0 = min(max(need0 // k * k, 2), need0)
        i1 = max(min(-(-need1 // k) * k, g.nx - 2), need1)
        j1 = max(min(-(-needy // k) * k, g.ny - 1), needy)
        key = (i0, i1, j1)
        if self._key != key:
            self._key = key
            st = self.stepper
            try:    # (the probe's box is its extent plus the margin)
                self.probe = TransmittedLoad(g, (i0 * g.hx + m, i1 * g.hx - m,
                                                 j1 * g.hy - m), self.feet, m, st.Re,
                                             st.dt, st.upwind, st.scheme,
                                             reference=self.reference)
            except ValueError:
                self.probe = None
        return self.probe

    def columns(self, rec, coupling, row, points, on_wall, previous=None):
        """The step's columns (dimensionless, and the two loads in N per m of depth).

        Parameters
        ----------
        rec : clot_petsc.body.StepRecord
            The clot's record of the step (its markers' applied force).
        coupling
            The clot's coupling scheme (its ``wall_share``).
        row : dict
            The clot's diagnostics row of the step (its ``adhesion_x``, ``adhesion_y``).
        points, on_wall : (m, 2) ndarray, (m,) bool
            The clot's moving beads at the step's end, and which of them belong to
            pieces on the wall.
        previous : (u, v) pair of PETSc.Vec, optional
            The velocity a step earlier, for a ``transmitted`` load exact in a transient
            (:class:`~clot_petsc.fluid.traction.TransmittedLoad`).
        """
        st = self.stepper
        image = coupling.wall_share(rec.X, rec.F_applied, st.step_count)
        load = feet = np.full(2, np.nan)
        probe = self._box_for(points[on_wall]) if on_wall.any() else None
        if probe is not None:
            # the driving of the step's predictor (chorin at t^n, ab2cn at t^{n+1/2})
            tf = st.t - (st.dt if st.scheme == "chorin" else 0.5 * st.dt)
            load, feet = probe(st.u, st.v, st.p, st.inflow.driving(tf), previous)
            X0, X1, Y1 = probe.box.extent
            free, s = points[~on_wall], self.margin
            if np.any((free[:, 0] > X0 - s) & (free[:, 0] < X1 + s) & (free[:, 1] < Y1 + s)):
                load = np.full(2, np.nan)   # (a free piece's force would count as the clot's)
        wall = np.array([row["adhesion_x"], row["adhesion_y"]]) + image + feet
        out = {}
        for name, val in zip(COLUMNS, (load, feet, image, wall)):
            out[f"{name}_x"], out[f"{name}_y"] = float(val[0]), float(val[1])
        for name in ("transmitted", "wall_load"):
            for c in "xy":
                out[f"{name}_{c}_N_per_m"] = out[f"{name}_{c}"] * self.force_scale
        return out


def summary(history):
    """The peaks of the clot's load on the wall over a run's diagnostics (for
    summary.json), in N per metre of depth: ``max_wall_load_N_per_m`` (of its
    magnitude), ``max_wall_load_x_N_per_m`` (along the flow) and
    ``max_wall_load_y_N_per_m`` (away from the wall: the lift), over the steps where it
    was measured; empty for a run without any."""
    xy = np.array([(r["wall_load_x_N_per_m"], r["wall_load_y_N_per_m"]) for r in history
                   if "wall_load_x_N_per_m" in r], dtype=float).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]   # (NaN: a step where no box fitted)
    if not len(xy):
        return {}
    return dict(max_wall_load_N_per_m=float(np.hypot(xy[:, 0], xy[:, 1]).max()),
                max_wall_load_x_N_per_m=float(xy[:, 0].max()),
                max_wall_load_y_N_per_m=float(xy[:, 1].max()))
