"""How one body's markers are coupled to the fluid: the two coupling schemes.

Both offer the coupled integrator the same operations, in the order it calls them:
``stale`` / ``prepare`` (the lagged marker-space maps), ``begin`` (what the scheme needs
of the flow at the start), ``spread`` (the explicit force into the velocity right-hand
side), ``correct`` (after the projection), ``velocity`` (the markers' velocity over the
step) and ``applied_force`` (the force the markers put into the fluid, for the
diagnostics).

``implicit`` (the default; docs/model.md, the stability of the coupling)
    The linearised end-of-step force F0 - dt K U is applied with U = J u^{n+1}, by the
    marker-space solve of :class:`clot_petsc.ib.implicit.ImplicitForce` after the
    projection; the markers move with that U (backward Euler).  Stable for any stiffness
    and dashpot.
``explicit`` (the thesis)
    The full force at the start of the step is spread; the markers move by modified
    Euler, X~ = X + dt u^n(X), U = (u^n(X) + u^{n+1}(X~)) / 2.  Unstable for the
    thesis's dashpots; kept to reproduce the thesis and show the difference.
"""
from __future__ import annotations

import numpy as np

from ..errors import SimulationError
from ..grid.mac import STENCIL_WIDTH
from ..ib.implicit import ImplicitForce
from ..ib.transfer import Transfer, raise_outside

COUPLINGS = ("implicit", "explicit")


class _Scheme:
    """What both schemes share: the spreading of the explicit force."""

    kind = None

    def __init__(self, grid, name, kernel="peskin4", interpolation="delta"):
        self.grid, self.name = grid, name
        self.transfer = Transfer(grid, kernel=kernel, interpolation=interpolation)
        self._lay = None   # the step's marker layout (begin), None: the markers are X
        self._share_work = None
        #: wall seconds per phase of the scheme's own grid work (none by default)
        self.timers = {}

    def hint(self):
        return ""

    def blown_up(self, step, exc):
        """The error of a marker that left the grid or a force that is not finite."""
        return SimulationError(f"step {step}: {exc}; the {self.name} has blown up"
                               + self.hint())

    def spread(self, X, F, ru, rv, scale, step):
        """Add ``scale`` times the spread force density of F at X to ru, rv (through
        the step's marker layout, where :meth:`begin` was given one)."""
        lay = self._lay
        try:
            if lay is None:
                self.transfer.spread(X, F, ru, rv, add=True, scale=scale)
            else:
                self.transfer.spread(lay.positions(X), lay.forces(F), ru, rv, add=True,
                                     scale=scale)
        except ValueError as exc:
            raise self.blown_up(step, exc) from None

    def wall_share(self, X, F, step):
        """The part of the forces F at X (through the step's marker layout) that the
        kernel's wall images hand to the wall instead of the fluid: sum F minus the
        force density spread onto the faces, integrated (collective)."""
        g = self.grid
        if self._share_work is None:   # (two work vectors, made at the first call)
            self._share_work = (g.create_vec(), g.create_vec())
        fu, fv = self._share_work
        fu.zeroEntries()
        fv.zeroEntries()
        self.spread(X, F, fu, fv, 1.0, step)
        on_faces = g.hx * g.hy * np.array([fu.sum(), fv.sum()])
        return np.asarray(F).sum(axis=0) - on_faces

    def stale(self, X, layout=None, ids=None):
        return False

    def prepare(self, X, K, fluid, layout=None, ids=None):
        pass

    def begin(self, X, fluid, layout=None):
        self._lay = layout

    def correct(self, fluid):
        pass

    def applied_force(self, F):
        return F

    def solve_stats(self):
        """The scheme's per-step numbers for the diagnostics (none by default)."""
        return {}

    def state(self):
        return {}

    def set_state(self, st, K, fluid, layout_at=None):
        pass


class ExplicitCoupling(_Scheme):
    """The thesis's explicit coupling (module docstring).

    Parameters
    ----------
    grid : MACGrid
    name : str
        The body's name, for error messages.
    dt : float
    kernel : str
    interpolation : {'delta', 'bilinear'}
        How the flow's velocity is interpolated at the markers (with the boundary
        conditions' ghost values).
    """

    kind = "explicit"

    def __init__(self, grid, name, dt, kernel="peskin4", interpolation="delta"):
        super().__init__(grid, name, kernel, interpolation)
        self.dt = float(dt)
        self._U0 = None

    def hint(self):
        return (" (the explicit coupling is unstable for this eta*, dt and grid: use "
                "clot.coupling = 'implicit')")

    def _interpolate(self, fluid, X):
        lay = self._lay
        Xm = X if lay is None else lay.positions(X)
        try:
            if self.transfer.interpolation == "delta":   # (owned values: no ghosts)
                U = self.transfer.interpolate_vecs(fluid.u, fluid.v, Xm)
            else:
                UL, VL = fluid.local_velocity()
                U = self.transfer.interpolate(UL, VL, Xm)
        except ValueError as exc:   # a marker beyond the grid: the body has blown up
            raise self.blown_up(fluid.step_count, exc) from None
        return U if lay is None else lay.velocities(U)

    def begin(self, X, fluid, layout=None):
        self._lay = layout
        self._U0 = self._interpolate(fluid, X)

    def velocity(self, X, fluid):
        """Modified Euler with u^n (from :meth:`begin`) and u^{n+1} (the markers of the
        predicted positions in the step's layout)."""
        return 0.5 * (self._U0 + self._interpolate(fluid, X + self.dt * self._U0))


class ImplicitCoupling(_Scheme):
    """The implicit coupling (module docstring).

    Parameters
    ----------
    grid : MACGrid
    name : str
    dt : float
    kernel : str
    solver, rtol, rebuild, mobility
        The marker-space solve's settings (:class:`clot_petsc.ib.implicit.ImplicitForce`).
    """

    kind = "implicit"

    def __init__(self, grid, name, dt, kernel="peskin4", solver="auto", rtol=1e-6,
                 rebuild=0.1, mobility="kernel"):
        super().__init__(grid, name, kernel)
        self.dt = float(dt)
        self.marker_solve = ImplicitForce(grid, kernel, rebuild=rebuild, solver=solver,
                                          rtol=rtol, mobility=mobility)
        self.timers = self.marker_solve.timers
        self._U = None
        self._dF = None   # the step's force corrections (correct_defect), summed
        self.corrections = 0   # how many the last step took

    def stale(self, X, layout=None, ids=None):
        """Whether the marker-space solve's lagged inverse must be made (none yet, a
        new marker set: ``ids``, the markers' identities)."""
        return self.marker_solve.stale(X, layout=layout, ids=ids)

    def prepare(self, X, K, fluid, layout=None, ids=None):
        """The lagged inverse for markers X (in the layout, with identities ``ids``)
        and stiffness K."""
        self.marker_solve.prepare(X, K, self.dt, fluid, layout=layout, ids=ids)

    def begin(self, X, fluid, layout=None):
        """J at this step's markers (the one operator of the step's spreading, solve and
        interpolation)."""
        self._lay, self._dF, self.corrections = layout, None, 0
        bad, first, which = self.marker_solve.follow(X, STENCIL_WIDTH, layout)
        if bad:
            try:
                raise_outside(self.marker_solve.marker_positions, bad, first, which,
                              self.transfer.kernel.support)
            except ValueError as exc:
                raise self.blown_up(fluid.step_count, exc) from None

    def spread(self, X, F, ru, rv, scale, step):
        """The explicit force F0 with this step's J (X are the markers of :meth:`begin`)."""
        self.marker_solve.spread_force(F, ru, rv, scale)

    def correct(self, fluid):
        """The implicit force on the projected velocity; the markers' end-of-step
        velocity J u^{n+1}."""
        self._U = self.marker_solve.correct(fluid)

    def agree(self, flag):
        """Rank 0's ``flag`` on every rank (a decision that starts collective work)."""
        return self.marker_solve.agree(flag)

    def correct_defect(self, fluid, dF):
        """Add the force ``dF`` (n, 2) to this step's and its implicit response
        (:meth:`clot_petsc.ib.implicit.ImplicitForce.correct_defect`): the markers'
        velocity becomes J u^{n+1} of the corrected flow."""
        self._dF = np.array(dF, dtype=float) if self._dF is None else self._dF + dF
        self.corrections += 1
        g = self.grid
        self._U = self.marker_solve.correct_defect(fluid, dF * (self.dt / (g.hx * g.hy)))

    def velocity(self, X, fluid):
        return self._U

    def applied_force(self, F):
        """F0 + dF - dt K U (dF: the step's corrections): with C = dt^2 K / (hx hy),
        dt K U = C U hx hy / dt."""
        if not len(F):
            return F
        g = self.grid
        if self._dF is not None:
            F = F + self._dF
        return F - (g.hx * g.hy / self.dt) * self.marker_solve.CU.reshape(-1, 2)

    def solve_stats(self):
        """Projections of the last marker solve, the lagged inverses built so far, the
        solve's relative residual, and the step's force corrections."""
        ms = self.marker_solve
        return {"marker_projections": int(ms.iterations), "marker_rebuilds": int(ms.rebuilds),
                "marker_residual": float(ms.residual),
                "force_corrections": int(self.corrections)}

    def state(self):
        return self.marker_solve.state()

    def set_state(self, st, K, fluid, layout_at=None):
        """Rebuild the lagged inverse where it was built (a restart continues bit for
        bit); ``layout_at(X)`` gives the marker layout at positions X."""
        self.marker_solve.set_state(st, K, self.dt, fluid, layout_at)


def make_coupling(kind, grid, name, dt, kernel="peskin4", interpolation="delta",
                  solver="auto", rtol=1e-6, rebuild=0.1, mobility="kernel"):
    """The coupling scheme ``kind`` ('implicit' or 'explicit') of one body.

    ``interpolation`` applies to the explicit coupling only (the implicit one needs the
    adjoint of spreading); ``solver``, ``rtol``, ``rebuild``, ``mobility`` to the
    implicit one only.
    """
    if kind == "explicit":
        return ExplicitCoupling(grid, name, dt, kernel=kernel, interpolation=interpolation)
    if kind == "implicit":
        if interpolation != "delta":
            raise ValueError("the implicit coupling interpolates with the adjoint of "
                             "spreading: interpolation must be 'delta'")
        return ImplicitCoupling(grid, name, dt, kernel=kernel, solver=solver, rtol=rtol,
                                rebuild=rebuild, mobility=mobility)
    raise ValueError(f"unknown coupling {kind!r}; allowed: {', '.join(COUPLINGS)}")
