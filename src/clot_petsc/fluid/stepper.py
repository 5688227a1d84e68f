"""The projection time step of the channel flow (thesis section 3.1.1; docs/model.md,
'Time schemes').

Two schemes, chosen by ``time.scheme``:

``chorin`` (thesis, first order)
    (1) U* = U^n + dt (-N(U^n) + A(t^n) e_x + f^n)
    (2) (I - dt/Re Lap) U** = U*                    implicit viscosity
    (3) -Lap p~ = -div U** / dt                      projection
    (4) U^{n+1} = U** - dt grad p~
``ab2cn`` (second order)
    Adams--Bashforth 2 for N, Crank--Nicolson for viscosity, body forces at t^{n+1/2},
    incremental pressure correction: the old gradient enters (1), p^{n+1/2} = p^{n-1/2} + phi.

``f`` is the body-force slot: a callback adds dt f into the right-hand side of (2) on
the faces it touches (the immersed boundary spreads its force there: no force field over
the whole grid is formed, zeroed or read).

The step is offered whole (:meth:`Stepper.step`, what a flow-only scene calls) and in
its parts, for a coupled integrator that acts between them: :meth:`Stepper.predict`
(steps 1-2), :meth:`Stepper.project` (steps 3-4), :meth:`Stepper.project_increment` (a
further projected correction, e.g. an implicit immersed-boundary force),
:meth:`Stepper.project_probe` (the projection of a probe field, which leaves the flow's
state untouched; :meth:`Stepper.probe_pressure`, :meth:`Stepper.probe_projected` and
:meth:`Stepper.add_probes` the same for probes that are zero outside boxes of cells, where
it is read) and :meth:`Stepper.end_step`.  Every sub-step is a PETSc log stage, so
``-log_view`` shows where the time goes.  Nothing is built inside a step: matrices,
factorisations, KSPs and vectors are made in ``__init__``.
"""
from __future__ import annotations

import numpy as np

from .._advection import advection
from ..errors import SceneError
from ..grid.mac import Extent
from ..timing import phases
from . import operators as ops
from .ghosts import fill_u, fill_v
from .solvers import make_ksp, solve

SCHEMES = ("chorin", "ab2cn")


def _masked(A, row=None, col=None, value=0.0):
    """A copy of A with one row or column set to ``value`` (a boundary's own closure)."""
    A = A.copy()
    if row is not None:
        A[row] = value
    else:
        A[:, col] = value
    return A


class Stepper:
    """Advance u, v, p~ on a :class:`~clot_petsc.grid.MACGrid` by one time step.

    Parameters
    ----------
    grid : MACGrid
    Re, dt : float
    inflow : object
        ``inflow(t, y)`` gives u at x = 0, ``inflow.driving(t)`` the imposed-gradient force.
    scheme : {'chorin', 'ab2cn'}
    upwind : float
        Donor-cell blend of the advection terms (0 = central).
    pressure_solver, velocity_solver : str
        Solver families (see :mod:`.solvers`).
    rtol : float
        Relative tolerance of iterative solvers.
    """

    def __init__(self, grid, Re, dt, inflow, scheme="chorin", upwind=0.0,
                 pressure_solver="fft", velocity_solver="fft", rtol=1e-10):
        if scheme not in SCHEMES:
            raise SceneError(f"time.scheme: unknown {scheme!r}; allowed: {', '.join(SCHEMES)}")
        self.grid, self.Re, self.dt = grid, float(Re), float(dt)
        self.inflow, self.scheme, self.upwind = inflow, scheme, float(upwind)
        self.theta = 1.0 if scheme == "chorin" else 0.5
        g = grid
        nu_dt = self.theta * self.dt / self.Re
        # --- operators (assembled once)
        self.op_u = ops.laplacian_u(g, 1.0, -nu_dt, weighted=True)
        self.op_v = ops.laplacian_v(g, 1.0, -nu_dt, dummy_diag=1.0)
        self.op_p = ops.neg_laplacian_p(g)
        self.Mu, self.Mv = ops.assemble(g, self.op_u), ops.assemble(g, self.op_v)
        self.Lp = ops.assemble(g, self.op_p)
        self.Gx, self.Gy = ops.gradient(g)
        self.Du, self.Dv = ops.divergence(g)
        if self.theta < 1.0:  # explicit half of Crank--Nicolson needs Lap on U^n
            self.Lu0 = ops.assemble(g, ops.laplacian_u(g))
            self.Lv0 = ops.assemble(g, ops.laplacian_v(g))
        self.ksp_u = make_ksp(g, self.Mu, self.op_u, "velocity_", velocity_solver, rtol)
        self.ksp_v = make_ksp(g, self.Mv, self.op_v, "velocity_", velocity_solver, rtol)
        self.ksp_p = make_ksp(g, self.Lp, self.op_p, "pressure_", pressure_solver, rtol)
        # --- state and work vectors (made once)
        self.u, self.v, self.p = g.create_vec(), g.create_vec(), g.create_vec()
        self._ru, self._rv, self._rp = g.create_vec(), g.create_vec(), g.create_vec()
        self._phi, self._phi2, self._w = g.create_vec(), g.create_vec(), g.create_vec()
        #: the pressure of probe projections: apart from _phi2, so that probes never
        #: change the start an iterative solver takes for the flow's own correction
        self._phi_probe = g.create_vec()
        self._phi_sum = g.create_vec()     # (add_probes: the probes' combined pressure)
        self._Nu_old = self._Nv_old = None
        self._uloc, self._vloc = g.da.createLocalVec(), g.da.createLocalVec()
        o = g.owned
        yu_ghost = (np.arange(g.ghosted.ys, g.ghosted.ye) + 0.5) * g.hy
        self._inflow_at = inflow.bind(yu_ghost)  # u_in at the ghosted rows
        self._owned_rows = slice(o.ys - g.ghosted.ys, o.ye - g.ghosted.ys)
        self._inflow_cache = {}
        self._vdummy = (o.ye - o.ys - 1) if o.ye == g.ny else -1
        self.t = 0.0
        self.step_count = 0
        self.iterations = {"u": 0, "v": 0, "p": 0}
        #: accumulated wall seconds per phase (same names as the PETSc log stages)
        self.timers = {}
        self._phases = phases(self.timers, "advection", "velocity solve", "pressure solve",
                              "correction")

    # ------------------------------------------------------------------ helpers
    def _inflow_ghosted(self, t):
        """u_in(t) at the ghosted rows; each step needs t^n and t^{n+1}, and the next
        step's t^n is this one's t^{n+1}, so the last two times are kept."""
        val = self._inflow_cache.get(t)
        if val is None:
            if len(self._inflow_cache) >= 2:
                self._inflow_cache.pop(min(self._inflow_cache))
            val = self._inflow_cache[t] = self._inflow_at(t)
        return val

    def _inflow_owned(self, t):
        return self._inflow_ghosted(t)[self._owned_rows]

    def local_velocity(self, t=None):
        """Ghosted local u, v arrays with every ghost filled (boundary data at ``t``)."""
        g = self.grid
        t = self.t if t is None else t
        U = g.local_array(self.u, self._uloc)
        V = g.local_array(self.v, self._vloc)
        fill_u(g, U, self._inflow_ghosted(t))
        fill_v(g, V)
        return U, V

    def _advection(self):
        g = self.grid
        U, V = self.local_velocity()
        Nu = np.empty(g.owned.shape)
        Nv = np.empty(g.owned.shape)
        o, gh = g.owned, g.ghosted
        advection(U, V, Nu, Nv, o.xs - gh.xs, o.ys - gh.ys, g.hx, g.hy, self.upwind,
                  self._vdummy)
        return Nu, Nv

    def divergence(self, u=None, v=None, t=None):
        """Discrete divergence at cell centres (owned ``[j, i]`` array) incl. inflow."""
        g = self.grid
        u = self.u if u is None else u
        v = self.v if v is None else v
        t = self.t if t is None else t
        d = self._rp
        self.Du.mult(u, d)
        self.Dv.multAdd(v, d, d)
        arr = g.owned_array(d).copy()
        if g.owned.xs == 0:  # the inflow face's prescribed u
            arr[:, 0] -= self._inflow_owned(t) / g.hx
        return arr

    # ------------------------------------------------------------------ checkpoints
    GRID_STATE = ("grid_u", "grid_v", "grid_p", "grid_phi", "grid_phi2", "grid_Nu_old",
                  "grid_Nv_old")

    def state(self):
        """Everything needed to continue exactly (see clot_petsc.io.checkpoint)."""
        g = self.grid
        return {"t": self.t, "step_count": self.step_count,
                "grid_u": g.owned_array(self.u), "grid_v": g.owned_array(self.v),
                "grid_p": g.owned_array(self.p), "grid_phi": g.owned_array(self._phi),
                "grid_phi2": g.owned_array(self._phi2),
                "grid_Nu_old": self._Nu_old, "grid_Nv_old": self._Nv_old}

    def set_state(self, st):
        g = self.grid
        self.t, self.step_count = float(st["t"]), int(st["step_count"])
        for key, vec in (("grid_u", self.u), ("grid_v", self.v), ("grid_p", self.p),
                         ("grid_phi", self._phi), ("grid_phi2", self._phi2)):
            g.owned_array(vec)[...] = st[key]
            g.modified(vec)
        self._Nu_old = st.get("grid_Nu_old")
        self._Nv_old = st.get("grid_Nv_old")

    def project_increment(self, du, dv):
        """Make a velocity increment divergence-free, in place (homogeneous BCs), and add
        its pressure to p~.

        The slot of a force applied after the main projection (the implicit
        immersed-boundary coupling); the pressure solve starts from the last such
        correction's pressure, which is part of the checkpoint.
        """
        self._project(du, dv, self._phi2, "pressure (IB correction)")
        self.p.axpy(1.0, self._phi2)

    def project_probe(self, du, dv, phi=None):
        """Make a probe increment divergence-free, in place, leaving the flow untouched.

        The whole grid's projection of any increment; the coupling's probes, zero away
        from the markers, take :meth:`probe_pressure` and :meth:`probe_projected`, which
        give the same where the markers read it (tested against this).  The pressure
        solve starts from zero and its result is not added to p~, so probes (and a
        restart that repeats them) never change the flow's state.  The pressure is
        solved into ``phi`` where given (a grid vector; zeroed first).
        """
        phi = self._phi_probe if phi is None else phi
        phi.set(0.0)
        self._project(du, dv, phi, "pressure (IB probe)")

    # ------------------------------------------------- probes local to a box of cells
    # An increment spread from markers is zero outside the markers' neighbourhood, and
    # the markers read its projection only there: its divergence, and the gradient of
    # its pressure where the markers read it, are made on boxes of cells around them
    # instead of by products over the whole grid; the pressure solve is the whole
    # grid's, and the flow gets the sum of a solve's probes at its end, one gradient for
    # all of them (add_probes).
    def probe_pressure(self, du, dv, phi, boxes):
        """The pressure phi of an increment (du, dv) that is zero outside ``boxes``: what
        :meth:`project_probe` solves for, with du and dv left as they are.

        ``boxes``: a list of :class:`~clot_petsc.grid.mac.Extent` of global cells (the
        same on every rank; collective) holding every nonzero face of du and dv, with a
        cell to spare on every side within the grid.  phi is zeroed first.
        """
        g, d = self.grid, self._rp
        rp = g.owned_array(d)
        rp[...] = 0.0
        for (U, V), box, out in self._box_regions((du, dv), boxes):
            # the divergence operators' own rows (operators.divergence): no inflow face
            # (its u is the flow's, not the increment's), no upper-wall v
            west = U[1:-1, :-2] if box.xs > 0 else _masked(U[1:-1, :-2], col=0)
            north = V[1:-1, 1:-1] if box.ye < g.ny else _masked(V[1:-1, 1:-1], row=-1)
            south = V[:-2, 1:-1] if box.ys > 0 else _masked(V[:-2, 1:-1], row=0)
            rp[out] = ((west - U[1:-1, 1:-1]) / g.hx + (south - north) / g.hy) / self.dt
        g.modified(d)
        phi.set(0.0)
        self.iterations["p"] = solve(self.ksp_p, d, phi, "pressure (IB probe)",
                                     self.step_count)

    def probe_projected(self, du, dv, phi, boxes, pu, pv):
        """(pu, pv) = (du, dv) - dt G phi on the faces of ``boxes`` and zero elsewhere:
        the projected increment where the markers of the boxes read it (collective;
        pu, pv may be du, dv)."""
        g, dt = self.grid, self.dt
        parts = []
        for (U, V, P), box, out in self._box_regions((du, dv, phi), boxes):
            # the gradient operators' own rows (operators.gradient): p~ = 0 on the
            # outflow face, half a cell from the last centre; none on the upper wall
            c = P[1:-1, 1:-1]
            east = P[1:-1, 2:] if box.xe < g.nx else _masked(P[1:-1, 2:], col=-1,
                                                               value=-c[:, -1])
            north = P[2:, 1:-1] if box.ye < g.ny else _masked(P[2:, 1:-1], row=-1,
                                                                value=c[-1])
            parts.append((out, U[1:-1, 1:-1] - (dt / g.hx) * (east - c),
                          V[1:-1, 1:-1] - (dt / g.hy) * (north - c)))
        PU, PV = g.owned_array(pu), g.owned_array(pv)   # (written once all is read)
        PU[...] = 0.0
        PV[...] = 0.0
        for out, a, b in parts:
            PU[out], PV[out] = a, b
        g.modified(pu, pv)

    def add_probes(self, coeffs, probes):
        """u += sum_k c_k (du_k - dt Gx phi_k), v likewise, p~ += sum_k c_k phi_k: the
        combination of probes solved by :meth:`probe_pressure` onto the flow, with one
        gradient of the combined pressure (``probes``: the (du, dv, phi) of each)."""
        c = [float(v) for v in coeffs]
        for field, i in ((self.u, 0), (self.v, 1)):
            field.maxpy(c, [pr[i] for pr in probes])
        s = self._phi_sum
        s.set(0.0)
        s.maxpy(c, [pr[2] for pr in probes])
        self.p.axpy(1.0, s)
        self.Gx.mult(s, self._w)
        self.u.axpy(-self.dt, self._w)
        self.Gy.mult(s, self._w)
        self.v.axpy(-self.dt, self._w)

    def _box_regions(self, vecs, boxes):
        """For each box's part on this rank: the values of ``vecs`` over it with one
        point more on every side (zero beyond the grid), the part (an Extent) and its
        place in the owned array.

        Read from the owned values where no box, with a point to spare, reaches across
        a boundary between ranks, else from ghosted copies (collective then: the boxes
        are the same on every rank, so is the choice)."""
        g, o = self.grid, self.grid.owned
        cx, cy = (np.cumsum(r)[:-1] for r in g.ranges)   # boundaries between ranks
        ghosts = any(((cx > b.xs - 1) & (cx < b.xe + 1)).any()
                     or ((cy > b.ys - 1) & (cy < b.ye + 1)).any() for b in boxes)
        if ghosts:
            e, arrays = g.ghosted, [g.local_array(v).copy() for v in vecs]
        else:
            e, arrays = o, [g.owned_array(v) for v in vecs]
        for b in boxes:
            part = Extent(max(b.xs, o.xs), min(b.xe, o.xe), max(b.ys, o.ys), min(b.ye, o.ye))
            if part.xs >= part.xe or part.ys >= part.ye:
                continue
            # the part and a point around it, in the arrays' indices, clipped to them
            j0, j1 = part.ys - 1 - e.ys, part.ye + 1 - e.ys
            i0, i1 = part.xs - 1 - e.xs, part.xe + 1 - e.xs
            cj0, cj1 = max(j0, 0), min(j1, e.ye - e.ys)
            ci0, ci1 = max(i0, 0), min(i1, e.xe - e.xs)
            regions = []
            for A in arrays:
                R = np.zeros((j1 - j0, i1 - i0))
                R[cj0 - j0:cj1 - j0, ci0 - i0:ci1 - i0] = A[cj0:cj1, ci0:ci1]
                regions.append(R)
            yield regions, part, (slice(part.ys - o.ys, part.ye - o.ys),
                                  slice(part.xs - o.xs, part.xe - o.xs))

    def _project(self, du, dv, phi, what):
        d = self._rp
        self.Du.mult(du, d)
        self.Dv.multAdd(dv, d, d)
        d.scale(-1.0 / self.dt)
        self.iterations["p"] = solve(self.ksp_p, d, phi, what, self.step_count)
        self.Gx.mult(phi, self._w)
        du.axpy(-self.dt, self._w)
        self.Gy.mult(phi, self._w)
        dv.axpy(-self.dt, self._w)

    # ------------------------------------------------------------------ the step
    def step(self, force=None):
        """Advance one step: :meth:`predict`, :meth:`project`, :meth:`end_step`."""
        self.predict(force)
        self.project()
        self.end_step()

    def end_step(self):
        """Advance the clock: the step's velocity and pressure are in place."""
        self.t += self.dt
        self.step_count += 1

    def predict(self, force=None):
        """Steps (1)-(2): explicit terms and body force, then the implicit viscosity;
        u**, v** into ``u``, ``v``.

        Parameters
        ----------
        force : callable, optional
            ``force(t, ru_vec, rv_vec, scale)`` adds ``scale`` (= dt) times the explicit
            body-force density (at t^n for ``chorin``, t^{n+1/2} for ``ab2cn``) to the
            velocity right-hand sides, global vectors of the grid layout (the dummy v
            row is zeroed after it).
        """
        g, dt = self.grid, self.dt
        t0, t1 = self.t, self.t + dt
        tf = t0 if self.theta == 1.0 else t0 + 0.5 * dt
        with self._phases["advection"]:
            Nu, Nv = self._advection()
            if self.theta < 1.0 and self._Nu_old is not None:
                NuS, NvS = 1.5 * Nu - 0.5 * self._Nu_old, 1.5 * Nv - 0.5 * self._Nv_old
            else:
                NuS, NvS = Nu, Nv
            self._Nu_old, self._Nv_old = Nu, Nv
            ru, rv = g.owned_array(self._ru), g.owned_array(self._rv)
            ru[...] = g.owned_array(self.u) + dt * (self.inflow.driving(tf) - NuS)
            rv[...] = g.owned_array(self.v) - dt * NvS
            if force is not None:   # (writes the same arrays through PETSc's C API)
                force(tf, self._ru, self._rv, dt)
            if self.theta < 1.0:
                # incremental pressure: old gradient; explicit half of the viscosity
                self.Gx.mult(self.p, self._w)
                ru -= dt * g.owned_array(self._w)
                self.Gy.mult(self.p, self._w)
                rv -= dt * g.owned_array(self._w)
                c = (1.0 - self.theta) * dt / self.Re
                self.Lu0.mult(self.u, self._w)
                ru += c * g.owned_array(self._w)
                if g.owned.xs == 0:
                    ru[:, 0] += c * self._inflow_owned(t0) / g.hx ** 2
                self.Lv0.mult(self.v, self._w)
                rv += c * g.owned_array(self._w)
            # implicit inflow value at t^{n+1}, then the symmetrising row weight
            c1 = self.theta * dt / self.Re
            if g.owned.xs == 0:
                ru[:, 0] += c1 * self._inflow_owned(t1) / g.hx ** 2
            if g.owned.xe == g.nx:  # the symmetrising weight of the outflow row
                ru[:, -1] *= 0.5
            if self._vdummy >= 0:
                rv[self._vdummy] = 0.0
            g.modified(self._ru, self._rv)
        with self._phases["velocity solve"]:
            self.iterations["u"] = solve(self.ksp_u, self._ru, self.u, "u velocity", self.step_count)
            self.iterations["v"] = solve(self.ksp_v, self._rv, self.v, "v velocity", self.step_count)

    def project(self):
        """Steps (3)-(4): the pressure Poisson solve and the projection of u**, v**."""
        g, dt = self.grid, self.dt
        t1 = self.t + dt
        with self._phases["pressure solve"]:
            rp = g.owned_array(self._rp)
            rp[...] = -self.divergence(t=t1) / dt
            g.modified(self._rp)
            self.iterations["p"] = solve(self.ksp_p, self._rp, self._phi, "pressure", self.step_count)
        with self._phases["correction"]:
            self.Gx.mult(self._phi, self._w)
            self.u.axpy(-dt, self._w)
            self.Gy.mult(self._phi, self._w)
            self.v.axpy(-dt, self._w)
            if self.theta == 1.0:
                self._phi.copy(self.p)
            else:
                self.p.axpy(1.0, self._phi)
