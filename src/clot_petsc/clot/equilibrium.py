"""Positions of the massless interior beads: sum_j F_ij = 0, solved at once with SNES.

The thesis (eq. 2.2.14, section 3.3) places the interior beads one by one with MATLAB's
fsolve.  Here all interior beads are the unknowns of one nonlinear system R(x) = 0, where
R is minus the net bond force on each interior bead (boundary beads and anchors held
where they are), solved by Newton's method with a backtracking line search and the
analytic Jacobian (2x2 blocks per bond from ``clot_petsc._bonds``).

**Sign.**  R = -F, the gradient of the network's elastic energy for conservative springs,
so dR/dx = -dF/dx is symmetric and positive definite at a stable equilibrium (it can be
indefinite on the way, where bonds are compressed).  The linear solve is a direct LU
(``preonly`` + ``lu``) for small interiors; from ``MUMPS_FROM`` unknowns CHOLMOD's
supernodal Cholesky (SuiteSparse), whose triangular solves took half the time of MUMPS's
LDL^T here, and once a Jacobian is not positive definite (CHOLMOD fails loudly) MUMPS's
symmetric-indefinite LDL^T for good (``ldlt``).

Design decisions
----------------
* **Replicated, redundant.**  The network is small (hundreds to thousands of beads) and
  is replicated on every MPI rank; every rank solves the same system on
  ``PETSc.COMM_SELF``.  No communication, and the result is bit-identical on every rank
  and for every rank count.
* **Reuse.**  The SNES, Jacobian and vectors are built once and reused while the set of
  alive bonds and the kinds do not change (checked on each solve, O(m)); they are rebuilt
  after a topology change, with the same options prefix.
* **First guess.**  Newton starts from the current positions extrapolated in time from
  the last ``EXTRAPOLATE_FROM`` = 3 solutions, quadratically (x + 2 (x_n - x_{n-1}) -
  (x_{n-1} - x_{n-2}), O(dt^3) off instead of O(dt); linearly from two, after a
  restart of the history).  The interior lags its boundary viscoelastically, so it does
  not move linearly even when the boundary does: on a steady shear the linear guess
  needed a Newton iteration every step, the quadratic one none (tested); on the thesis
  clot the quadratic guess took the chord factorisations of 10,000 steps from 49 to 1
  and the solves that needed Newton from 48 to 0 (ad hoc, 1 rank; the 1.6-3 ms
  factorisations had cost ~14 us a step).  The history is restarted after a topology
  change or a snap-through and is part of :meth:`state` (restarts stay bit-for-bit).
  The guess
  then takes one chord step x0 - S^{-1} R(x0) (``predictor``), S the interior's
  material stiffness: each bond's kappa + eta/dt along its direction, which dominates
  dR/dx because eta/dt >> T/l.  S is factorised by SuperLU (below ``CHORD_MAX``
  unknowns; symmetric mode, L D L^T) and applied by C triangular solves on L; it is
  refactorised at the current positions after a solve that still needed a Newton
  iteration (at most every ``CHORD_REFRESH_MIN`` solves), and switched off for the
  topology where a fresh one lets SNES start converged in none of its first
  ``CHORD_TRIAL`` solves.  The step is taken only if it does not raise the residual's
  2-norm (S can be far from dR/dx: nearly singular across a nearly straight chain), and
  the residual where SNES starts is handed to it (``SNESSetInitialFunction``: no second
  evaluation); the chord step is skipped where the extrapolated start passes SNES's
  test already.  Measured on the thesis clot (1,500 steps, ad hoc, with session 5's
  linear guess): the residual at the extrapolated guess was 2.7e-5 (median), after the
  chord step 5e-9, below the tolerance 2.0e-8, so SNES finds its start converged (its
  convergence test only; no Jacobian, linear solve or line search) where it took a
  Newton iteration before: on all 10,000 steps of docs/benchmarks/fullrun.md (9,952
  with the linear guess).  SNES's test decides: at a start below the tolerance SNES
  would stop at once (CONVERGED_FNORM_ABS, 0 iterations), so ``predict`` makes that
  test itself (the norm by ``VecNorm``, as SNES does) and SNESSolve is not called,
  unless the user set SNES options under the prefix (a monitor, a forced iteration,
  another type: then every solve goes through SNES); a start above the tolerance gets
  its Newton iterations as before, and a failed solve restarts from the positions,
  not from the predicted guess.  The factorisation's positions (and lysis
  scale) are part of :meth:`state`.
* **Isolated interior beads** (INTERIOR kind but no alive bond) are not unknowns: nothing
  acts on them, they would only add zero rows.  They stay where they are (the topology
  update normally turns them into BOUNDARY beads before this matters).
* **Slack beads.**  With tension-only bonds, a bead whose bonds are all slack has a zero
  Jacobian block (any nearby position balances it) and LU would meet a zero pivot.  In
  that mode the Jacobian (of -F) is shifted by SLACK_SHIFT (kappa + eta/dt) I: the slack
  bead's Newton step is then zero (its force is zero) and it stays where it is, while
  the shift's effect on the other beads is a relative 1e-10 per iteration.
* **Snap-through.**  Past a limit point of the network (a stretched, softening clot:
  the Jacobian's smallest eigenvalue goes to zero) no static equilibrium exists near the
  last one, and Newton fails with a fresh Jacobian too.  A real clot then moves
  dynamically until it finds a new equilibrium (or bonds snap).  The quasi-static model
  has no bead inertia or drag, so the rule here gives the interior beads a drag for this
  one step only: one backward-Euler step of overdamped motion, F(x) = (zeta/dt)(x - x0),
  with zeta/dt = s (kappa + eta/dt) for the smallest s in ``SNAP_THROUGH_DRAG`` that
  converges.  The drag makes the Jacobian definite, so the step exists; the next step
  solves the static problem again from where the beads got to.  Every such step is
  reported (``snap_through`` with the s used) and appears in the event log; a drag of 1
  that still fails is an error as before.
* **Options.**  Prefix ``clot_``; the defaults (newtonls + bt, rtol 1e-10, stol 1e-14,
  max_it 50, preonly + lu) are set first and ``setFromOptions`` is called after, so
  ``-clot_snes_rtol``, ``-clot_snes_monitor``, ``-clot_pc_type`` ... override them.
  ``atol`` is scaled by a typical bond force, (kappa + eta/dt) median(L0), so the test
  "residual below tolerance" means the same at every stiffness factor; and it is kept at
  least ``FLOOR_FACTOR`` times above the residual's round-off, eps (kappa + eta/dt)
  max|X| sqrt(N), below which no iteration can go (large clots otherwise spent an
  iteration a step there).
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .. import _bonds
from ..errors import SimulationError
from .network import INTERIOR

#: Default absolute residual tolerance, relative to a typical bond force ...
ATOL_SCALED = 1e-12
#: ... but at least this many times the estimated round-off of the residual (see _build)
FLOOR_FACTOR = 2.0
#: Unknowns (2 x interior beads) from which the Jacobian is factorised by CHOLMOD (or
#: MUMPS) rather than PETSc's own LU
MUMPS_FROM = 5000
#: Diagonal shift of the tension-only Jacobian, relative to kappa + eta/dt (see below).
SLACK_SHIFT = 1e-10
#: The chord predictor (see "First guess") is used below this many unknowns (SuperLU's
#: factorisation and C triangular solves) ...
CHORD_MAX = MUMPS_FROM
#: ... and refactorised, at the current positions, after a solve that still needed a
#: Newton iteration, but at most once in this many solves.  A fresh factorisation that
#: lets SNES start converged in none of its first CHORD_TRIAL solves does not suit the
#: clot (measured: the Re 100, factor-10 clot of the detachment map still needed two
#: Newton iterations a step, and refactorising every 50 steps made its equilibrium 1.6x
#: slower, ad hoc: 0.58 against 0.36 ms a step): the predictor is switched off until the topology changes.
CHORD_REFRESH_MIN = 50
CHORD_TRIAL = 5
#: The first guess extrapolates the last this many solutions in time (quadratically;
#: see the module docstring, "First guess")
EXTRAPOLATE_FROM = 3
#: Drag coefficients (zeta / dt relative to kappa + eta/dt) tried in turn when no static
#: equilibrium is found (a snap-through: see the module docstring).
SNAP_THROUGH_DRAG = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)

_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items()
            if not k.startswith("_") and isinstance(v, int)}
_FNORM_ABS = PETSc.SNES.ConvergedReason.CONVERGED_FNORM_ABS

# Block (row bead, column bead, sign) of one bond (i, j): dF_i/dX_i = -K, dF_i/dX_j = K,
# dF_j/dX_j = -K, dF_j/dX_i = K.
_ROW = np.array([0, 0, 1, 1])
_COL = np.array([0, 1, 1, 0])
_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])


def reason_name(reason):
    """Name of a SNES converged reason (e.g. ``DIVERGED_LINE_SEARCH``)."""
    return _REASONS.get(int(reason), str(int(reason)))


class Equilibrium:
    """Newton solver for the interior beads of one network.

    Parameters
    ----------
    law : BondLaw
        Bond law (and, through ``law.network``, the network; its positions are the warm
        start and receive the solution).
    prefix : str
        PETSc options prefix.

    Attributes
    ----------
    residual_norm : float
        2-norm of the net force on the interior beads after the last solve.
    iterations : int
        Newton iterations of the last solve.
    reason : str
        SNES converged reason of the last solve.
    tolerance : float
        What the last solve had to reach: max(atol, rtol * initial residual norm);
        ``residual_norm <= tolerance`` unless SNES stopped on a small step.
    atol, rtol : float
        Tolerances in use (after options).
    """

    def __init__(self, law, prefix="clot_", lag=1):
        self.law = law
        #: Newton iterations a factorised Jacobian is reused for, across time steps (a
        #: chord method: the beads move little per step).  A solve that fails with a reused
        #: Jacobian is repeated once with a fresh one.  The reuse state is part of
        #: :meth:`state`, so restarts stay bit-for-bit.
        # tension-only bonds switch on and off: their Jacobian is not smooth enough to reuse
        self.lag = 1 if law.tension_only else int(lag)
        self._age, self._jac_at = 0, None
        #: start Newton from the extrapolation in time of the last solutions
        self.extrapolate = True
        #: (free beads, their last solutions, oldest first: up to EXTRAPOLATE_FROM)
        self._xprev = None
        #: zeta/dt of the overdamped step of a snap-through (0: the static problem)
        self._drag = 0.0
        self._x0 = None
        #: s of the last solve's snap-through step (None: it found a static equilibrium)
        self.snap_through = None
        #: factorise large Jacobians by MUMPS LDL^T (set for good once CHOLMOD's Cholesky
        #: met a Jacobian that is not positive definite; part of :meth:`state`)
        self.ldlt = False
        self._cholmod = False
        self.network = law.network
        #: the positions' magnitude in the round-off floor of the tolerance: fixed at the
        #: network's construction (a restart rebuilds the same tolerance)
        self._xscale = float(np.abs(law.network.X).max()) if law.network.n_beads else 1.0
        self.prefix = prefix
        self.snes = None
        self.residual_norm = 0.0
        self.iterations = 0
        self._reason = PETSc.SNES.ConvergedReason.CONVERGED_ITS
        self.atol = self.rtol = self.tolerance = 0.0
        self._key = None
        self._given = None     # the caller's topology key at the last comparison
        self._may_skip = False
        #: take one chord step (the material stiffness) before SNES; see "First guess"
        self.predictor = True
        self._chord = self._chord_X = None   # its factorisation, where it was made
        self._chord_age = self._chord_hits = 0   # solves since, and those SNES found
        #                                          converged at the start
        self._chord_failed = False           # off for this topology (see CHORD_TRIAL)

    @property
    def reason(self):
        """SNES converged reason of the last solve, by name."""
        return reason_name(self._reason)

    # ------------------------------------------------------------ set-up

    def _topology_changed(self):
        # (bytes of the flags: a comparison of two short strings, ~1 us, where
        # np.array_equal's checks and temporaries cost ten times that every step)
        net = self.network
        return self._key != (net.alive.tobytes(), net.kind.tobytes())

    def _build(self):
        """(Re)create index maps, Jacobian pattern, Vecs and SNES for the current topology."""
        self.destroy()
        self._jac_at = None
        self._chord, self._chord_failed = None, False   # new unknowns: a new predictor
        net = self.network
        self._key = (net.alive.tobytes(), net.kind.tobytes())
        degree = np.bincount(net.bonds[net.alive].ravel(), minlength=net.n_beads)
        self.free = np.flatnonzero((net.kind == INTERIOR) & (degree > 0))
        uidx = np.full(net.n_beads, -1, dtype=np.int64)
        uidx[self.free] = np.arange(len(self.free))
        self.N = 2 * len(self.free)
        ends = uidx[net.bonds]
        self.active = np.flatnonzero(net.alive & (ends >= 0).any(axis=1))
        self._bonds = np.ascontiguousarray(net.bonds[self.active])
        self._L0 = np.ascontiguousarray(net.L0[self.active])
        self._ones = np.ones(len(self.active), dtype=np.uint8)
        #: work positions: the fixed beads' current positions, the unknowns' iterate
        #: (shared with the residual, so only ever written in place)
        self._Xw = np.array(net.X, dtype=np.float64, order="C")
        if self.N == 0:
            return
        law = self.law
        self._res = _bonds.InteriorResidual(self._Xw, self.free, self._bonds, self._L0,
                                            law.kappa, law.eta, law.dt, law.tension_only)
        #: lprev of the active bonds: a view of the residual's own array, which
        #: ``load`` fills in place every solve (the Jacobian reads it too)
        self._lprev = self._res.lprev_array
        # COO triplets of all 4 blocks x 4 entries of every active bond, shape (4, 2, 2, b)
        u = ends[self.active].T                          # (2, b) unknown index or -1
        rb, cb = u[_ROW][:, None, None, :], u[_COL][:, None, None, :]
        a = np.arange(2)[None, :, None, None]
        c = np.arange(2)[None, None, :, None]
        rows, cols = np.broadcast_arrays(2 * rb + a, 2 * cb + c)
        self._mask = np.broadcast_to((rb >= 0) & (cb >= 0), rows.shape)
        keys = (rows * self.N + cols)[self._mask]
        uniq, self._pos = np.unique(keys, return_inverse=True)
        self._nnz = len(uniq)
        self._indices = (uniq % self.N).astype(PETSc.IntType)
        self._indptr = np.searchsorted(uniq // self.N, np.arange(self.N + 1)).astype(
            PETSc.IntType)
        self._diag = np.searchsorted(uniq, np.arange(self.N) * (self.N + 1))
        comm = PETSc.COMM_SELF
        self.J = PETSc.Mat().createAIJ(
            (self.N, self.N), csr=(self._indptr, self._indices, np.zeros(self._nnz)),
            comm=comm)
        self.J.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.x = PETSc.Vec().createSeq(self.N, comm=comm)
        self.r = self.x.duplicate()
        self._r0 = self.x.duplicate()   # the start's residual, when the predictor has it
        # per-solve work arrays: the current positions and the start of the unknowns, and
        # one more than the first guess keeps for the solutions
        self._cur, self._start = np.empty(self.N), np.empty(self.N)
        self._sols = [np.empty(self.N) for _ in range(EXTRAPOLATE_FROM + 1)]
        snes = PETSc.SNES().create(comm=comm)
        snes.setOptionsPrefix(self.prefix)
        snes.setType(PETSc.SNES.Type.NEWTONLS)
        if hasattr(snes, "getLineSearch"):
            snes.getLineSearch().setType("bt")
        else:  # petsc4py < 3.20 has no SNESLineSearch API: default through the options
            opts = PETSc.Options(self.prefix)
            if not opts.hasName("snes_linesearch_type"):
                opts["snes_linesearch_type"] = "bt"
        scale = self.law.stiffness * float(np.median(net.L0[net.alive]))
        # never below a few times the residual's own round-off: a bond force is the
        # stiffness times a difference of positions of size |X|, so each carries an error
        # ~ eps stiffness |X|, and the 2-norm over the N unknowns ~ sqrt(N) of that.
        # Measured (1000x200 scene of bench/scaling.py, 3,300 unknowns): the residual
        # stalls at 7e-9 where this estimate gives 1.5e-8 and ATOL_SCALED * scale 7.5e-9,
        # so Newton spent a third iteration a step on round-off; the thesis clot (526
        # unknowns) stays at ATOL_SCALED * scale (2.0e-8 against 5e-9)
        floor = (FLOOR_FACTOR * np.finfo(float).eps * self.law.stiffness * self._xscale
                 * np.sqrt(self.N))
        snes.setTolerances(rtol=1e-10, atol=max(ATOL_SCALED * scale, floor), stol=1e-14,
                           max_it=50)
        ksp = snes.getKSP()
        ksp.setType(PETSc.KSP.Type.PREONLY)
        ksp.getPC().setType(PETSc.PC.Type.LU)
        if self.N >= MUMPS_FROM and not self.ldlt and PETSc.Sys.hasExternalPackage(
                "suitesparse"):
            # -dF/dx is symmetric positive definite at a stable equilibrium: CHOLMOD's
            # supernodal Cholesky.  On the 13,200 unknowns of the 2000x400 clot its
            # triangular solve took 1.15 ms against MUMPS LDL^T's 2.45, a time step 8.1
            # against 13.2 ms (median; docs/benchmarks/equilibrium.md).
            # A Jacobian that is not positive definite (compressed bonds on the way)
            # makes it fail loudly; solve() then switches to MUMPS LDL^T for good.
            self.J.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
            ksp.getPC().setFactorSolverType("cholmod")
            # supernodal LL^T always: CHOLMOD's simplicial LDL^T (its choice for some
            # sparsity patterns) has no pivoting and would not fail on an indefinite
            # Jacobian, only lose accuracy
            opts = PETSc.Options(self.prefix)
            if not opts.hasName("mat_cholmod_factor"):
                opts["mat_cholmod_factor"] = "SUPERNODAL"
        elif self.N >= MUMPS_FROM and PETSc.Sys.hasExternalPackage("mumps"):
            # PETSc's own LU factorised the 1.6e5-unknown interior of a 1e5-bead clot in
            # 44 s, MUMPS in 2.4 s (docs/benchmarks/large.md); on the 13,200 unknowns of
            # the 7.5k-bead clot of bench/scaling.py the solve averaged 33 ms a step with
            # the built-in LU, 19 ms with MUMPS LU.  dR/dx is symmetric, so MUMPS
            # factorises it as LDL^T (PCCHOLESKY on an AIJ matrix is MUMPS's symmetric-
            # indefinite mode, 2x2 pivots: Newton's iterates can make the matrix
            # indefinite, tested): half the factor's storage; its time per factorisation
            # and solve measured within the noise of MUMPS's LU on this machine
            # (docs/benchmarks/equilibrium.md).  Small systems (the thesis clot: 526
            # unknowns) stay with the built-in LU, which has less overhead.
            self.J.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
            ksp.getPC().setFactorSolverType("mumps")
        self._res.attach(snes, self.r)   # a C function (csrc/bonds.pyx)
        snes.setJacobian(self._jacobian, self.J, self.J)
        snes.setConvergenceHistory(reset=True)
        snes.setFromOptions()
        self.rtol, self.atol = snes.getTolerances()[:2]
        self.snes = snes
        #: whether a start that passes SNES's test (||R|| < atol) may be accepted
        #: without calling SNES: only for this module's own SNES set-up (newtonls, no
        #: -clot_snes_* option but the line search's), where SNES would stop at its
        #: start with CONVERGED_FNORM_ABS; any user SNES option (a monitor, a forced
        #: iteration, another type or tolerance) sends every solve through SNES
        ours = self.prefix + "snes_linesearch_"
        self._may_skip = snes.getType() == PETSc.SNES.Type.NEWTONLS and not any(
            k.startswith(self.prefix + "snes_") and not k.startswith(ours)
            for k in PETSc.Options().getAll())
        pc = ksp.getPC()
        self._cholmod = (pc.getType() == PETSc.PC.Type.CHOLESKY
                         and pc.getFactorSolverType() == "cholmod")

    def state(self):
        """The previous positions of the first guess; where the reused Jacobian was
        assembled and how often it has been used."""
        st = {"ldlt": int(self.ldlt)} if self.ldlt else {}
        if self._xprev is not None:
            st["xprev_free"] = self._xprev[0]
            st["xprev_past"] = np.array(self._xprev[1])
        if self._chord_failed:
            st["chord_off"] = 1
        if self._chord is not None:
            st["chord_X"], st["chord_age"] = self._chord_X, self._chord_age
            st["chord_hits"] = self._chord_hits
            if self._chord_scale is not None:
                st["chord_scale"] = self._chord_scale
        if self._jac_at is None or self.lag <= 1:
            return st
        st.update({"jac_X": self._jac_at[0], "jac_lprev": self._jac_at[1],
                   "jac_age": self._age})
        if self._jac_at[2] is not None:
            st["jac_scale"] = self._jac_at[2]
        return st

    def set_state(self, st):
        """Rebuild the solver for the current network and reassemble the saved Jacobian."""
        self.ldlt = bool(st.get("ldlt", 0))
        if "xprev_free" in st:
            past = (tuple(np.array(p) for p in np.atleast_2d(st["xprev_past"]))
                    if "xprev_past" in st   # (checkpoints of session 5 and before: two)
                    else (np.array(st["xprev_1"]), np.array(st["xprev_2"])))
            self._xprev = (np.array(st["xprev_free"], dtype=np.int64), past)
        if "jac_X" in st:
            self._build()
            if self.N:
                scale = np.array(st["jac_scale"]) if "jac_scale" in st else None
                self._assemble(np.array(st["jac_X"]), np.array(st["jac_lprev"]), self.J,
                               self.J, scale)
                self._age = int(st["jac_age"])
        if "chord_X" in st:
            if self._topology_changed():
                self._build()
            self._make_chord(np.array(st["chord_X"]),
                             np.array(st["chord_scale"]) if "chord_scale" in st else None)
            self._chord_age = int(st["chord_age"])
            self._chord_hits = int(st["chord_hits"])
        if "chord_off" in st:
            if self._topology_changed():
                self._build()
            self._chord_failed = True

    def destroy(self):
        """Free the PETSc objects (rebuilt on the next solve)."""
        for name in ("snes", "J", "x", "r", "_r0"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
            setattr(self, name, None)
        self._key = None

    # ------------------------------------------------------------ callbacks

    def _set_positions(self, x):
        self._Xw[self.free] = x.getArray(readonly=True).reshape(-1, 2)

    def _jacobian(self, snes, x, J, P):
        if self._jac_at is not None and self._age < self.lag:
            self._age += 1   # keep the factorised matrix: PETSc does not refactor it
            return
        self._set_positions(x)
        self._assemble(self._Xw, self._lprev, J, P)

    def _assemble(self, Xw, lprev, J, P, scale=None):
        law = self.law
        if scale is None and law.scale is not None:
            scale = law.scale[self.active]
        # everything the matrix depends on, so that a restart can assemble it again
        self._jac_at = (Xw.copy(), lprev.copy(), None if scale is None else scale.copy())
        self._age = 1
        K = np.empty((len(self.active), 2, 2))
        _bonds.bond_jacobian(Xw, self._bonds, self._L0, lprev, self._ones,
                             law.kappa, law.eta, law.dt, law.tension_only, K, scale)
        # minus dF/dx: the Jacobian of the residual -F (module docstring, "Sign")
        vals = -_SIGN[:, None, None, None] * K.transpose(1, 2, 0)[None]
        data = np.bincount(self._pos, weights=vals[self._mask], minlength=self._nnz)
        if law.tension_only:
            data[self._diag] += SLACK_SHIFT * law.stiffness
        if self._drag:
            data[self._diag] += self._drag
        P.setValuesCSR(self._indptr, self._indices, data)
        P.assemble()
        if J != P:
            J.assemble()

    # ------------------------------------------------------------ solve

    def solve(self, lprev, step=None, topology=None):
        """Move the interior beads of the network to equilibrium, warm-started in place.

        Parameters
        ----------
        lprev : (m,) float
            Bond lengths at the previous time step (dashpot term).
        step : int, optional
            Time step number, for the error message.
        topology : hashable, optional
            The caller's key of the network's topology, which must change whenever the
            alive flags or the kinds do (the clot model's count of relabellings): while
            it is the last solve's, the flags are not compared.

        Returns
        -------
        int
            Newton iterations taken (0 when the start already balances within atol).

        Raises
        ------
        SimulationError
            If SNES does not converge (the message names the reason and the step).
        """
        net = self.network
        self.snap_through = None
        lprev = np.asarray(lprev, dtype=np.float64)
        if lprev.shape != (len(net.bonds),):
            raise ValueError(f"equilibrium: lprev must have shape ({net.n_bonds},)")
        if topology is None or topology != self._given or self._key is None:
            if self._topology_changed():
                self._build()
            self._given = topology
        if self.N == 0:
            self.residual_norm, self.iterations = 0.0, 0
            self._reason = PETSc.SNES.ConvergedReason.CONVERGED_ITS
            self.tolerance = self.atol
            return 0
        self._lprev_full = lprev      # (for a rebuild within this solve: _run_snes)
        # In one C call (InteriorResidual.predict): lprev[active] and scale[active] into
        # the residual (_lprev views them); Xw = X (the residual holds _Xw); cur =
        # X[free]; the first guess start, extrapolated from the last solutions
        # (module docstring, "First guess") ...
        cur, start = self._cur, self._start      # (work arrays of this topology)
        extrapolate = self.extrapolate and self._same_free()
        chord = None if not self.predictor else (
            self._chord if self._chord is not None else self._chord_solver())
        try:
            # ... then, unless that start passes SNES's own test already (||R|| < atol),
            # one chord step with the material stiffness (module docstring), taken
            # unless it makes the residual larger (a material stiffness far from dR/dx:
            # slack or nearly straight chains); SNES gets the residual at its start
            # (it skips evaluating it) and the start in self.x
            res = self._res
            res.predict(net.X, lprev, self.active, self.law.scale,
                        self._xprev[1] if extrapolate else None, cur, start, chord,
                        self.snes, self.x, self._r0, self.atol, self._may_skip)
            if res.start_passed:
                # SNES's own test at its start, made in predict: SNES would stop there
                reason = _FNORM_ABS
            else:
                self._run_snes(start, preset=True)
                reason = self.snes.getConvergedReason()
            if reason < 0 and self.lag > 1:
                # the reused Jacobian was too stale: once more with full Newton
                # (from the last solution, not the extrapolated guess)
                lag, self.lag, self._jac_at = self.lag, 1, None
                self._Xw[self.free] = cur.reshape(-1, 2)
                try:
                    self._run_snes(cur)
                finally:
                    self.lag = lag
                reason = self.snes.getConvergedReason()
            if reason < 0:
                self._snap_through(cur)
        except (ValueError, PETSc.Error) as exc:
            raise SimulationError(f"clot equilibrium failed at step {step}: {exc}") from exc
        if res.start_passed:
            self.iterations, self.residual_norm = 0, res.start_norm
        else:
            reason, self.iterations, self.residual_norm = _bonds.snes_outcome(self.snes)
        self._reason = reason
        # the residual's norm at the start (with no iteration, the final one)
        f0 = self.residual_norm
        if self.iterations:
            history = self.snes.getConvergenceHistory()[0]
            f0 = float(history[0]) if len(history) else f0
        self.tolerance = max(self.atol, self.rtol * f0)
        if reason < 0:
            raise SimulationError(
                f"clot equilibrium failed at step {step}: SNES {self.reason} after "
                f"{self.iterations} Newton iterations, |F| = {self.residual_norm:.3e} "
                f"(atol {self.atol:.3e}, {len(self.free)} interior beads)")
        if chord is not None:
            self._chord_age += 1
            if self.iterations == 0:
                self._chord_hits += 1
            elif self._chord_hits == 0 and self._chord_age >= CHORD_TRIAL:
                self._chord, self._chord_failed = None, True   # no use for this clot
            elif self._chord_age >= CHORD_REFRESH_MIN:
                self._chord = None   # too stale to reach the tolerance: a new one next time
        # (free beads, their last solutions); after a snap-through the motion is no
        # smooth continuation: extrapolate again from the next solutions
        past = self._xprev[1] if self._same_free() and self.snap_through is None else ()
        past = past[-(EXTRAPOLATE_FROM - 1):]   # (the newest, to keep with this one)
        # the solution into one of the work buffers the kept solutions do not hold
        for sol in self._sols:
            if all(sol is not p for p in past):
                break
        self._res.scatter_solution(self.x, net.X, sol)   # sol = x, X[free] = x
        self._xprev = (self.free, past + (sol,))
        return self.iterations

    def _chord_solver(self):
        """The predictor's factorised S_ii (made at the current positions if there is
        none), or None (too many unknowns, or S_ii singular for this topology)."""
        if self._chord is None and not self._chord_failed and self.N < CHORD_MAX:
            self._make_chord(self.network.X, self.law.scale)
        return self._chord

    def _make_chord(self, X, scale):
        """Factorise the material stiffness S_ii of the unknowns at positions X: the
        bonds' kappa + eta/dt (times their lysis scale) along their directions, the
        dominant part of dR/dx (module docstring, "First guess").  ``scale``: the
        bonds' lysis factors (None: all 1), kept with X for a restart."""
        import scipy.sparse as sp
        from .. import _condense
        from ..markerspace import spd_splu
        law = self.law
        # the blocks kmat e e^T of the active bonds, into the Jacobian's own CSR pattern
        # (as _assemble does with the full blocks): no matrix over all beads, no slicing
        b = self._bonds
        k = (law.stiffness if scale is None
             else law.stiffness * np.asarray(scale, dtype=np.float64)[self.active])
        r = X[b[:, 1]] - X[b[:, 0]]
        with np.errstate(invalid="ignore", divide="ignore"):   # (coincident beads)
            e = r / np.sqrt(np.einsum("ij,ij->i", r, r))[:, None]
        K = k * np.einsum("bi,bj->ijb", e, e)      # (2, 2, b): dF_i/dX_j of each bond
        vals = -_SIGN[:, None, None, None] * K[None]   # minus dF/dx, as in _assemble
        data = np.bincount(self._pos, weights=vals[self._mask], minlength=self._nnz)
        # symmetric: the CSR arrays of S are the CSC arrays of S^T = S
        S = sp.csc_matrix((data, self._indices, self._indptr), shape=(self.N, self.N))
        try:
            if not np.isfinite(S.data).all():
                raise RuntimeError("coincident beads")
            lu = spd_splu(S)   # (L D L^T: see stiffness.py)
        except RuntimeError:   # singular (a bead held along one direction only) or NaN
            self._chord, self._chord_failed = None, True
            return
        self._chord = _condense.CondensedForce(lu, None, np.zeros(0, np.int64), self.free)
        self._chord_X, self._chord_age = np.array(X, dtype=np.float64), 0
        self._chord_hits = 0
        self._chord_scale = None if scale is None else np.array(scale, dtype=np.float64)

    def _same_free(self):
        """Whether the last solutions kept in ``_xprev`` are of the current unknowns.

        ``_xprev`` holds the ``free`` array object it was made with (never changed in
        place; a rebuild makes a new one), so identity answers without a comparison
        on all but the first step after a rebuild or a restart."""
        last = self._xprev
        return last is not None and (last[0] is self.free
                                     or np.array_equal(last[0], self.free))

    def _run_snes(self, x0, preset=False):
        """SNES from the flat start x0 (``preset``: already in self.x).  Where CHOLMOD
        meets a Jacobian that is not positive definite (compressed bonds; it raises),
        switch to MUMPS's symmetric-indefinite LDL^T for good (``ldlt``) and solve again
        from x0."""
        if not preset:
            self.x.setArray(x0)
        try:
            self._solve_once()
        except PETSc.Error:
            if not self._cholmod:
                raise
            self.ldlt = True
            self._build()      # same topology, a fresh SNES with the other factorisation
            # (and a fresh residual: this step's data again)
            self._res.load(self._lprev_full, self.active, self.law.scale)
            self._res.set_drag(self._drag, self._x0)
            self.x.setArray(x0)
            self._solve_once()

    def _solve_once(self):
        """snes.solve from self.x; a zero-length bond (the residual's C function makes
        SNES fail) is reported as such."""
        try:
            self.snes.solve(None, self.x)
        except PETSc.Error:
            if self._res.failed_bond >= 0:
                raise ValueError(f"interior residual: bond {self._res.failed_bond} has "
                                 "zero length (beads coincide)") from None
            raise

    def _snap_through(self, x0):
        """No static equilibrium near x0: one overdamped step, the least drag that works.

        Full Newton (fresh Jacobian) from x0 for each drag of ``SNAP_THROUGH_DRAG`` in
        turn; stops at the first that converges (``self.snap_through`` = its s).  The
        Jacobian factorised with the drag is not kept for the next (static) step.
        """
        lag, self.lag = self.lag, 1
        try:
            for s in SNAP_THROUGH_DRAG:
                self._drag, self._x0, self._jac_at = s * self.law.stiffness, x0, None
                self._res.set_drag(self._drag, x0)
                self._Xw[self.free] = x0.reshape(-1, 2)
                self._run_snes(x0)
                if self.snes.getConvergedReason() > 0:
                    self.snap_through = s
                    break
        finally:
            self.lag, self._drag, self._x0, self._jac_at = lag, 0.0, None, None
            self._res.set_drag(0.0)
