"""Implicit immersed-boundary force with a linear stiffness, solved in marker space.

Why (docs/model.md, the stability of the coupling): with the thesis's parameters the bond dashpot, coupled
explicitly, amplifies itself by a factor of order 100 per step.  Here the markers' force
over the step is taken at the end of the step, linearised,

    F = F0 - dt K U,      U = J u^{n+1}   (marker velocity, interpolated),

with K symmetric positive semi-definite (the network's material stiffness, see
clot_petsc.clot.stiffness).  F0 is spread as an ordinary explicit body force.  The
implicit part acts on the *projected* velocity u_p, because a dashpot applied before
the projection is undone by it (markers pinned in u** are set moving again by the
pressure).  With P the discrete projection and C = dt^2 K / (hx hy)
(``J^T / (hx hy)`` is the spreading operator, the adjoint of ``J``):

    u^{n+1} = u_p - P J^T C U,    (I + N C) U = J u_p,    N = J P J^T.

Then J u^{n+1} = U: the velocity the force used is the velocity the markers get, and
u^{n+1} = (I + P J^T C J P)^{-1} u_p is a contraction -- stable for any eta, dt, grid.
Viscous diffusion within the step is neglected in this correction (it spreads momentum
over sqrt(dt/Re), far below the grid spacing: docs/model.md), an O(dt nu / h^2)
splitting error.  N, the projected overlap of the markers' delta functions, costs one
pressure solve per marker component; it depends only on the marker positions, so it is
rebuilt only when markers have moved by more than ``refresh`` grid cells or the marker
set changed.  Each step costs one extra projection and a small dense solve.

J is the delta interpolation of clot_petsc.ib.transfer, the same operator
(``_ib_transfer.MarkerMap``, with the walls' images), so that J^T /
(hx hy) is exactly the spreading of the explicit force.  Each rank builds the columns
of its owned faces from the replicated marker positions and applies them; marker-space
vectors are summed over ranks (or broadcast from the one rank that owns every column,
where one does: the same sums).  The Krylov preconditioner's J J^T needs all columns:
every rank builds those too, in the natural numbering, at a rebuild.

Two ways to solve the marker system (``solver``)
------------------------------------------------
``'dense'``: N is built column by column (2 n projections) and the whole map
z -> C U = C (I + N C)^{-1} z is one dense matrix per rebuild.  Cheap per step, but a
rebuild costs 2 n pressure solves and O(n^3) arithmetic: fine for the thesis clot (100
boundary beads), prohibitive for thousands of boundary beads on a fine grid.

``'krylov'``: no N at all.  (I + N C) U = z is solved by right-preconditioned GMRES, each
product with N being one projection (spread, project, interpolate).  The
preconditioner is the same system with N replaced by its unprojected, local part
alpha J J^T (sparse: markers interact only within the kernel's support), alpha per
velocity component fitted to N by a Rayleigh quotient of two seeded probes (one
projection each, per rebuild).  I + alpha J J^T C is factorised once per rebuild:
densely when the condensed stiffness is formed densely anyway, else as the sparse
block system [[I + c G S_bb, c G S_bi], [S_ib, S_ii]] that carries the interior beads
along (c = dt^2 / (hx hy), G = alpha J J^T), so nothing of size n^2 is ever made.
Right preconditioning keeps the interior rows of that block system exact, so GMRES
runs on the 2 n boundary unknowns only.  Nothing is lagged beyond what the dense mode
lags (J, K and the preconditioner are rebuilt together, at the same positions), the
start is always zero, and the probes are seeded, so a restart rebuilds the same
preconditioner and continues bit for bit.  Every rank runs the same iteration on the
same replicated numbers; the stopping decision is broadcast from rank 0 all the same,
so that ranks can never disagree on the number of (collective) projections.

``'auto'`` (the default) takes the dense solve up to ``AUTO_DENSE_MAX`` markers and the
Krylov solve above (docs/benchmarks/large.md measured where the crossover is).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from mpi4py import MPI

from .. import _ib_transfer, _linalg
from ..errors import SimulationError
from ..timing import phases
from .kernels import get_kernel

#: 'auto' solves the marker system densely up to this many markers, by GMRES above
AUTO_DENSE_MAX = 1000
SOLVERS = ("auto", "dense", "krylov")
#: Krylov mode: the condensed stiffness is formed densely (2 nb interior solves) when
#: 2 nb x 2 ni is at most this; else it stays a sparse block system
DENSE_CONDENSE_MAX = 1e9
#: dense mode: below this many markers the dense marker-space map is kept packed (its
#: upper triangle, csrc/linalg.pyx) and applied on every rank; from here on its product
#: is split by rows across ranks
SPLIT_FROM = 256
#: GMRES restart length and iteration limit
RESTART, MAX_ITERATIONS = 400, 2000


class ImplicitForce:
    """The implicit marker-force correction of the projected velocity.

    Parameters
    ----------
    grid : MACGrid
    kernel : str
        Delta kernel (as in clot_petsc.ib.kernels).
    refresh : float
        Rebuild N (or the Krylov preconditioner) when a marker has moved more than this
        many grid cells since it was built.
    solver : {'auto', 'dense', 'krylov'}
        How the marker system is solved (module docstring).
    rtol : float
        Krylov mode: GMRES stops at ||z - (I + N C) U|| <= rtol ||z||.
    dense_max : int
        'auto' takes the dense solve up to this many markers.

    Attributes
    ----------
    mode : str
        'dense' or 'krylov', as chosen at the last rebuild.
    iterations, residual : int, float
        GMRES iterations and relative residual of the last correction (Krylov mode).
    """

    def __init__(self, grid, kernel="peskin4", refresh=0.05, solver="auto", rtol=1e-8,
                 dense_max=AUTO_DENSE_MAX):
        if solver not in SOLVERS:
            raise ValueError(f"implicit solver must be one of {SOLVERS}, not {solver!r}")
        self.grid, self.kernel = grid, get_kernel(kernel)
        self.refresh = float(refresh)
        self.solver, self.rtol, self.dense_max = solver, float(rtol), int(dense_max)
        self._mpi = grid.comm.tompi4py()
        self._rank, self._nranks = self._mpi.Get_rank(), self._mpi.Get_size()
        o, kid = grid.owned, self.kernel.kid
        #: J over the owned faces (the products), and over all faces (J J^T, Krylov mode)
        self._jmap = _ib_transfer.MarkerMap(kid, grid.hx, grid.hy, grid.nx, grid.ny,
                                            o.xs, o.xe, o.ys, o.ye)
        self._jall = (self._jmap if self._nranks == 1 else
                      _ib_transfer.MarkerMap(kid, grid.hx, grid.hy, grid.nx, grid.ny,
                                             0, grid.nx, 0, grid.ny))
        self._du, self._dv = grid.create_vec(), grid.create_vec()
        self._N_at = self._K_at = None
        self.n = 0
        self.rebuilds = 0
        self.mode = self.N = None
        self._rows = self._maps = None
        self._sum_root = None   # the one rank that holds all of J's columns (or None)
        self._work = None   # correct()'s marker-space arrays (z, C U, U) for this n
        self.iterations, self.residual = 0, 0.0
        #: wall seconds of the coupling's projections ('ib projection': the grid work the
        #: implicit coupling adds to the flow -- each step's projected increment, its
        #: pressure solve and its addition to u, v; the probes of N at a rebuild), apart
        #: from the marker-space arithmetic
        self.timers = {}
        self._ph = phases(self.timers, "ib projection")

    def _build_J(self, X):
        """J at markers X; the rank (if one) that holds all its terms."""
        self._jmap.update(X)
        self._sum_root = self._sole_contributor(self._jmap.nnz > 0)

    def _all_columns(self, X):
        """(Ju, Jv) over every face of the grid, as scipy CSR (n, nx ny), built at X."""
        g = self.grid
        if self._jall is not self._jmap:   # (one rank: the owned map, built at X already)
            self._jall.update(X)
        shape = (len(X), g.nx * g.ny)
        return tuple(sp.csr_matrix(self._jall.csr(f), shape=shape) for f in ("u", "v"))

    def _sole_contributor(self, mine):
        """The one rank whose owned faces the markers' supports touch, or None (none
        or several, or one rank in all).

        A marker-space sum J (u, v) over ranks then has one nonzero term: broadcast from
        that rank instead of an ``Allreduce``.  The result is the same to the bit (the
        other terms are zeros), but only the receivers wait: an ``Allreduce`` makes the
        owner wait for the slowest rank too, twice a step, where a clot lies on one side
        of a subdomain boundary.  Decided once per rebuild of J (one ``allgather`` of a
        flag).
        """
        if self._nranks == 1:
            return None
        owners = [r for r, has in enumerate(self._mpi.allgather(bool(mine))) if has]
        return owners[0] if len(owners) == 1 else None

    def stale(self, X, K=None):
        """Whether N must be rebuilt for markers X (moved more than ``refresh`` cells
        since it was built, or a new marker set), or for a new stiffness K."""
        g = self.grid
        if self._N_at is None or self._N_at.shape != X.shape:
            return True
        if K is not None and K is not self._K_at:
            return True
        return _linalg.max_deviation(X, self._N_at) > self.refresh * min(g.hx, g.hy)

    @property
    def built_at(self):
        """The marker positions N (and J) were built at, or None."""
        return self._N_at

    def choose_mode(self, n):
        """'dense' or 'krylov' for n markers under this object's ``solver`` setting."""
        if self.solver != "auto":
            return self.solver
        return "dense" if n <= self.dense_max else "krylov"

    def prepare(self, X, K, dt, fluid):
        """Set this step's markers X (n, 2) and stiffness K (2n, 2n, bead-major).

        K is a dense array or a :class:`clot_petsc.markerspace.CondensedStiffness`;
        a new object means a new stiffness (everything is rebuilt).
        """
        from ..markerspace import CondensedStiffness
        g = self.grid
        X = np.ascontiguousarray(X, dtype=float)
        self.n = n = len(X)
        if n == 0:
            return
        if not self.stale(X, K):
            return
        Ks = K if isinstance(K, CondensedStiffness) else CondensedStiffness.from_dense(K)
        self.c = dt * dt / (g.hx * g.hy)
        mode = self.choose_mode(n)
        # a new stiffness (bonds snapped) with the same markers, not moved beyond
        # `refresh`: N depends on the positions only, so the dense mode keeps it (and J,
        # and _N_at, where both were built: a restart rebuilds them there, bit for bit)
        keep_N = (mode == "dense" and self.mode == "dense" and self.N is not None
                  and not self.stale(X))
        # (likewise the Krylov mode keeps J where it was built: only the stiffness, and
        # with it the preconditioner, is new -- both modes then solve the same system)
        at = (self._N_at if mode == "krylov" and self.mode == "krylov"
              and not self.stale(X) else X)
        self.mode = mode
        if mode == "dense":
            self.C = self.c * Ks.toarray()
            if not keep_N:
                self._build_J(X)
                self._build_N(fluid)
                self._N_at = X.copy()
                self.rebuilds += 1
            # N and K (hence C) are both lagged, so the whole marker-space map
            # z -> C U = C (I + N C)^{-1} z is one dense matrix per rebuild: one product
            # per step instead of a triangular solve and a product
            self._CA = np.ascontiguousarray(
                la.solve((np.eye(2 * n) + self.N @ self.C).T, self.C.T).T)
            self._rows = None   # the row split of _apply_CA, for this n
            # few markers: CA = C (I + N C)^{-1} = (I + C N)^{-1} C is symmetric (C and
            # N are), so its upper triangle suffices: half the bytes read a step
            # (csrc/linalg.pyx; symmetrised here, CA is symmetric to round-off)
            self._maps = (_linalg.SymmetricMap(0.5 * (self._CA + self._CA.T))
                          if n < SPLIT_FROM else None)
        else:
            self.N = self._CA = self._maps = None
            self._build_J(at)
            self._build_preconditioner(Ks, *self._all_columns(at), fluid)
            self._N_at = np.array(at, dtype=float)
            self.rebuilds += 1
        self._K_at = K

    # ---------------------------------------------------------------- dense mode
    def _build_N(self, fluid):
        """N = J P J^T, one projection per marker component.

        A loop over marker components, each iteration a full distributed pressure solve:
        the Python overhead is negligible beside the solve.
        """
        n = self.n
        N = np.empty((2 * n, 2 * n))
        e = np.zeros(2 * n)
        for k in range(2 * n):
            e[k] = 1.0
            N[:, k] = self.apply_N(e, fluid)
            e[k] = 0.0
        self.N = 0.5 * (N + N.T)

    def apply_N(self, w, fluid):
        """N w = J P J^T w: spread, project (a probe: the flow's state is untouched),
        interpolate."""
        self._spread_into(w, self._du, self._dv)
        with self._ph["ib projection"]:   # (a pressure solve the coupling adds, as in correct)
            fluid.project_probe(self._du, self._dv)
        return self.interpolate(self._du, self._dv)

    # ---------------------------------------------------------------- Krylov mode
    def _build_preconditioner(self, K, Ju, Jv, fluid):
        """Factorise I + alpha J J^T C (module docstring), alpha fitted per component."""
        from ..markerspace import SparseFactor
        n2 = 2 * self.n
        Gu, Gv = (Ju @ Ju.T).tocoo(), (Jv @ Jv.T).tocoo()
        # seeded probes: the same alpha on every rank and after a restart
        rng = np.random.default_rng(20240607)
        alpha = []
        for comp, Gc in ((0, Gu), (1, Gv)):
            r = np.zeros(n2)
            r[comp::2] = rng.standard_normal(self.n)
            rGr = float(r[comp::2] @ (Gc @ r[comp::2]))
            alpha.append(float(r @ self.apply_N(r, fluid)) / rGr if rGr > 0 else 1.0)
        self.alpha = tuple(alpha)
        G = sp.csr_matrix((np.concatenate([alpha[0] * Gu.data, alpha[1] * Gv.data]),
                           (np.concatenate([2 * Gu.row, 2 * Gv.row + 1]),
                            np.concatenate([2 * Gu.col, 2 * Gv.col + 1]))), shape=(n2, n2))
        c = self.c
        ni = K.Sii.shape[0] if K.has_interior else 0
        if K.dense_known or n2 * ni <= DENSE_CONDENSE_MAX:
            self.C = c * K.toarray()
            self._pc_lu = la.lu_factor(np.eye(n2) + G @ self.C, check_finite=False)
            self._pc_block = None
        else:
            self.C = None
            A = sp.bmat([[sp.eye(n2) + c * (G @ K.Sbb), c * (G @ K.Sbi)], [K.Sib, K.Sii]])
            self._pc_block = SparseFactor(A.tocsr(), SparseFactor.GENERAL)
            self._pc_K = K
            self._rhs = np.zeros(A.shape[0])

    def _precondition(self, v):
        """(p, C p) with p = (I + alpha J J^T C)^{-1} v."""
        if self._pc_block is None:
            p = la.lu_solve(self._pc_lu, v, check_finite=False)
            return p, self.C @ p
        n2 = 2 * self.n
        self._rhs[:n2] = v
        pq = self._pc_block.solve(self._rhs)
        K = self._pc_K
        return pq[:n2], self.c * (K.Sbb @ pq[:n2] + K.Sbi @ pq[n2:])

    def _converged(self, flags):
        """Rank 0's stopping flags, on every rank."""
        if self._mpi.Get_size() > 1:
            flags = self._mpi.bcast(flags, root=0)
        return flags

    def _gmres(self, z, fluid):
        """(U, C U) with (I + N C) U = z: right-preconditioned restarted GMRES.

        The preconditioned directions p_k and their C p_k are kept, so U and C U come out
        of the iteration without a further solve; the true residual is recomputed (one
        projection) only at a restart.
        """
        n2 = len(z)
        U, CU = np.zeros(n2), np.zeros(n2)
        bnorm = float(np.linalg.norm(z))
        self.iterations, self.residual = 0, 0.0
        if bnorm == 0.0:
            return U, CU
        target = self.rtol * bnorm
        m = min(RESTART, n2)
        r, res, its = z, bnorm, 0
        while True:
            V = np.empty((m + 1, n2))
            Z, CZ = np.empty((m, n2)), np.empty((m, n2))
            H = np.zeros((m + 1, m))
            cs, sn = np.zeros(m), np.zeros(m)
            g = np.zeros(m + 1)
            g[0] = res
            V[0] = r / res
            k = 0
            while True:
                Z[k], CZ[k] = self._precondition(V[k])
                w = Z[k] + self.apply_N(CZ[k], fluid)
                for _ in range(2):          # classical Gram-Schmidt, twice (CGS2)
                    h = V[:k + 1] @ w
                    w -= h @ V[:k + 1]
                    H[:k + 1, k] += h
                H[k + 1, k] = hn = float(np.linalg.norm(w))
                for i in range(k):          # the earlier Givens rotations
                    H[i, k], H[i + 1, k] = (cs[i] * H[i, k] + sn[i] * H[i + 1, k],
                                            -sn[i] * H[i, k] + cs[i] * H[i + 1, k])
                d = float(np.hypot(H[k, k], H[k + 1, k]))
                cs[k], sn[k] = (H[k, k] / d, H[k + 1, k] / d) if d > 0 else (1.0, 0.0)
                H[k, k], H[k + 1, k] = d, 0.0
                g[k + 1], g[k] = -sn[k] * g[k], cs[k] * g[k]
                its, k = its + 1, k + 1
                converged = abs(g[k]) <= target or hn == 0.0
                # one decision for all ranks: each projection is collective
                stop = self._converged((converged, k == m or its >= MAX_ITERATIONS))
                if stop[0] or stop[1]:
                    break
                V[k] = w / hn
            y = la.solve_triangular(H[:k, :k], g[:k], check_finite=False)
            U += y @ Z[:k]
            CU += y @ CZ[:k]
            if stop[0]:
                res = abs(float(g[k]))
                break
            r = z - U - self.apply_N(CU, fluid)     # restart from the true residual
            res = float(np.linalg.norm(r))
            if its >= MAX_ITERATIONS or res <= target:
                break
        self.iterations, self.residual = its, res / bnorm
        if res > target:
            raise SimulationError(
                f"step {fluid.step_count}: implicit marker solve (GMRES) stopped after "
                f"{its} iterations at relative residual {res / bnorm:.2e} > "
                f"clot.implicit_rtol = {self.rtol:g}; try clot.implicit_solver = 'dense'")
        return U, CU

    # ---------------------------------------------------------------- transfer
    def _spread_into(self, G, du, dv, scale=1.0):
        """du, dv = scale J^T G on the owned faces (G bead-major (2n,)), zeroed first; the
        dummy v row stays zero (J has no column there).  (J^T / (hx hy) is the spreading
        operator.)"""
        self._jmap.spread(np.ascontiguousarray(G, dtype=np.float64), scale, du, dv)

    def interpolate(self, u, v, out=None):
        """J (u, v): marker-space vector (2n,), bead-major, summed over ranks (into
        ``out`` if given)."""
        z = np.empty(2 * self.n) if out is None else out
        root = self._sum_root
        if root is None:
            self._jmap.interpolate(u, v, z)
            if self._nranks > 1:
                self._mpi.Allreduce(MPI.IN_PLACE, z, op=MPI.SUM)
        else:   # one rank holds all the terms (_sole_contributor)
            if self._rank == root:
                self._jmap.interpolate(u, v, z)
            self._mpi.Bcast(z, root=root)
        return z

    def correct(self, fluid):
        """u^{n+1} = u_p - P J^T C U with (I + N C) U = J u_p, in place.

        Dense mode: N and K are lagged (the markers have moved less than ``refresh``
        cells since they were built), so the map C (I + N C)^{-1} made in
        :meth:`prepare` is reused.  Krylov mode: GMRES, one projection per iteration.
        This step's C U is kept as ``self.CU`` (the implicit force is
        -C U hx hy / dt^2).

        Returns
        -------
        U : (n, 2)
            The marker velocities J u^{n+1} after the correction.
        """
        if self.n == 0:
            return np.zeros((0, 2))
        u, v = fluid.u, fluid.v
        if self._work is None or len(self._work[0]) != 2 * self.n:
            self._work = tuple(np.empty(2 * self.n) for _ in range(3))
        zbuf, cubuf, ubuf = self._work   # (this step's: read until the step's end)
        z = self.interpolate(u, v, out=zbuf)
        #: C U of this step, U the end-of-step marker velocity the force assumed
        if self.mode == "dense" and self._maps is not None:
            self.CU = cubuf
            self._maps.apply(z, self.CU)
        elif self.mode == "dense":
            self.CU = self._apply_CA(z)
        else:
            self.U, self.CU = self._gmres(z, fluid)
        self._spread_into(self.CU, self._du, self._dv, scale=-1.0)
        with self._ph["ib projection"]:   # (the projected increment, onto the flow)
            fluid.project_increment(self._du, self._dv)
            u.axpy(1.0, self._du)
            v.axpy(1.0, self._dv)
        # J u^{n+1}: the C interpolation reads only the markers' faces (z - N C U would
        # equal it to round-off, at the price of reading the dense N C A every step)
        return self.interpolate(u, v, out=ubuf).reshape(-1, 2)

    def _apply_CA(self, z):
        """C U = CA z, the dense marker-space map of the dense mode.

        Replicated for fewer than ``SPLIT_FROM`` markers; from there each rank multiplies
        its block of rows and the blocks are gathered (the product is 4 n^2 flops that
        would otherwise be repeated on every rank).  The result does not depend on the
        number of ranks beyond round-off.
        """
        P = self._mpi.Get_size()
        if P == 1 or self.n < SPLIT_FROM:
            out = np.empty(2 * self.n)
            _linalg.matvec(self._CA, z, out)
            return out
        if self._rows is None:
            n2 = 2 * self.n
            counts = [n2 // P + (1 if q < n2 % P else 0) for q in range(P)]
            starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
            r = self._mpi.Get_rank()
            self._rows = (starts[r], starts[r + 1], counts, starts[:-1].tolist())
        a, b, counts, displs = self._rows
        out, part = np.empty(2 * self.n), np.empty(b - a)
        _linalg.matvec(self._CA[a:b], z, part)     # (a block of rows of a C array)
        self._mpi.Allgatherv(part, [out, counts, displs, MPI.DOUBLE])
        return out
