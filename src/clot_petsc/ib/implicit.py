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
splitting error.

What is exact and what is lagged
--------------------------------
J is built at each step's markers (:meth:`ImplicitForce.follow`: the same C builder
``_ib_transfer.MarkerMap``, with the walls' images, as the explicit force's spreading,
so that J^T / (hx hy) is exactly that spreading), and the system above is solved for
this J to the relative residual ``rtol``: the marker velocity the force assumed and the
one the markers get, J u^{n+1}, differ by at most rtol ||J u_p||.  Only an approximate
inverse of I + N C is lagged, as a preconditioner: it was built where the markers were
some steps ago.  The residual of the solve costs nothing extra: after the projected
correction, J u^{n+1} - U = J u_p - (I + N C) U, so each iteration is one projection and
one interpolation.  The lagged inverse is rebuilt when it has become a poor one, by
accuracy, not by a distance: when its first step leaves a relative residual above
``rebuild`` (dense mode; the number of iterations per step then stays near one), or when
GMRES needs twice the iterations it needed right after the last rebuild (Krylov mode).
In dense mode, where the body is one group of markers, the inverse is kept across a new
stiffness and a new marker set too (snapped bonds change C by a few ranks and the set
by a few beads; :meth:`ImplicitForce._lag_inverse`), where making it anew would cost
more than a projection: new markers then go through the identity, and a direction's
C p is made with this step's C.
A dense-mode inverse that failed within a step is made anew at the start of the next
steps, before their first direction, while a measured estimate of the replaced one's
error says lagging it would cost more directions than a rebuild
(:meth:`ImplicitForce._refresh`).  A rebuild therefore changes the cost of a step, never
its answer beyond ``rtol``.

Each rank builds the columns of its owned faces from the replicated marker positions and
applies them; marker-space vectors are summed over ranks (or broadcast from the one rank
that owns every column, where one does: the same sums).  The Krylov preconditioner's
J J^T and the dense mode's N need all columns: every rank builds those too, in the
natural numbering, at a rebuild (so every rank makes the same N).

Two ways to solve the marker system (``solver``)
------------------------------------------------
``'dense'``: the lagged inverse is dense: N is read off the projection's lattice
Green's function at a rebuild (:mod:`.mobility`: no projection; ``mobility = 'probe'``
builds it column by column instead, 2 n projections) -- kept in the markers' faces
where those are fewer than the markers' components (``FACE_FORM_MAX``) --, and the
inverse of I + N C is made from it in the form its size calls for (:mod:`.lagged`: CA,
factors, or Woodbury's in the faces; remade when only K changed).  Pieces of the body
that no bond joins and that lie more than ``GROUP_GAP`` channel heights apart (clots
along a vessel) are separate groups, each with its own N, C and inverse: the
preconditioner is block-diagonal over them.  Each step is GMRES right-preconditioned with the
lagged inverse, one projection per direction, each direction's projected increment kept
so that the flow receives the solution without a further solve.  The first direction of
a step comes from the last steps' solutions (``_first_direction``): the lagged inverse
then acts only on the part of the right-hand side the extrapolation did not foresee, and
a few directions a step suffice however stale the inverse has become, on any grid and
for any number of markers (docs/benchmarks/marker_iterations.md).  Cheap per step, but
N and the inverse take (2 n)^2 memory and a rebuild O(n^3) arithmetic.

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
runs on the 2 n boundary unknowns only.  Its first direction comes from the last steps'
solutions as in the dense mode (docs/benchmarks/marker_solve.md).  The probes are
seeded and the solutions kept are checkpointed, so a restart rebuilds the same
preconditioner and continues bit for bit.

Every rank runs the same iteration on the same replicated numbers; the stopping
decisions are broadcast from rank 0 all the same, so that ranks can never disagree on
the number of (collective) projections.

``'auto'`` (the default) takes the dense solve up to ``AUTO_DENSE_MAX`` markers and the
Krylov solve above (docs/benchmarks/large.md measured where the crossover is); a body in
dense mode whose boundary grows as it breaks up stays in dense mode, its inverse kept,
up to ``AUTO_DENSE_GROWTH`` times that many markers.
"""
from __future__ import annotations

from collections import namedtuple

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from mpi4py import MPI

from .. import _ib_transfer
from ..errors import SimulationError
from ..grid.mac import Extent
from ..markerspace import BlockDiagonal, CondensedStiffness, SparseFactor
from ..timing import phases
from .kernels import get_kernel
from .lagged import LaggedInverse
from .mobility import BoxMobility, FaceMobility

#: 'auto' solves the marker system densely up to this many markers (in its largest
#: group), by GMRES above: the dense solve needs a few projections a step where GMRES
#: needs tens, but its matrices grow as (2 n)^2 -- 0.8 GB each with 5000 markers -- and
#: a rebuild on a fine grid as (2 n)^3 (docs/benchmarks/marker_iterations.md,
#: marker_iterations_krylov.md)
AUTO_DENSE_MAX = 2500
#: ... and keeps it, with its inverse kept across the snaps (ImplicitForce._lag_inverse),
#: for a body whose boundary grows as it breaks up, up to this many times that
AUTO_DENSE_GROWTH = 2
SOLVERS = ("auto", "dense", "krylov")
#: how the dense mode's N is made: read off the lattice Green's function of the
#: projection (:mod:`.mobility`, no pressure solve) or probed, one projection per column
MOBILITIES = ("kernel", "probe")
#: a kernel-made N's rebuild in projections, for the payback rule (fit to
#: docs/benchmarks/mobility.md): the look-ups in the tables cost about
#: KERNEL_REBUILD_TABLES projections on every grid (both grow with the grid's area for
#: a given clot), assembling the dense N (2 n)^2 / (KERNEL_REBUILD_ASSEMBLY nx ny), and
#: the inverse (2 n)^3 / (SCALE nx ny), SCALE = KERNEL_REBUILD_SCALE for CA (the product
#: N C, its factorisation and CA's 2 n right-hand sides) and FACTOR_REBUILD_SCALE for the
#: factored form (one Cholesky factorisation)
KERNEL_REBUILD_TABLES, KERNEL_REBUILD_ASSEMBLY = 3.0, 1.1
KERNEL_REBUILD_SCALE, FACTOR_REBUILD_SCALE = 240.0, 2500.0
#: an N kept in its faces S: J_S^T C costs nnz(J_S) 2 n / (FACE_PRODUCT_SCALE nx ny)
#: projections, the Woodbury factorisation |S|^3 / (FACE_REBUILD_SCALE nx ny)
#: (docs/benchmarks/mobility.md)
FACE_PRODUCT_SCALE, FACE_REBUILD_SCALE = 30.0, 300.0
#: Krylov mode: the condensed stiffness is formed densely (2 nb interior solves) when
#: 2 nb x 2 ni is at most this; else it stays a sparse block system
DENSE_CONDENSE_MAX = 1e9
#: dense mode: from this many markers (in a group) the lagged inverse is kept as factors
#: (the Cholesky factor of C^{-1} + N, or the LU factors of I + N C: .lagged) instead of
#: the dense CA, whose forming costs a further 2 (2 n)^3 at every rebuild -- more, where
#: N is rebuilt every dozen steps or so (a stiff clot on a fine grid), than the
#: factors' triangular solves cost over those steps
FACTOR_FROM = 256
#: dense mode, kernel mobility: N is kept in the markers' faces S (J_S P_S J_S^T, and
#: its inverse by Woodbury's identity in |S| unknowns) where |S| is at most this
#: fraction of the 2 n marker components -- markers closer together than the grid's
#: faces; a direction's marker-space work is then one product with the dense C and
#: |S|-sized ones instead of the factors' two triangular solves and N's product, and a
#: rebuild has |S|^3 arithmetic instead of (2 n)^3 (below this fraction the face form is
#: the cheaper both to make and to apply: docs/benchmarks/mobility.md)
FACE_FORM_MAX = 0.6
#: dense mode, the refresh test (ImplicitForce._refresh): power steps that estimate the
#: largest gain of the lagged inverse's error, and their start's seed (the same on
#: every rank and after a restart)
REFRESH_POWER_STEPS, REFRESH_SEED = 8, 20261218
#: dense mode: pieces of a body that no bond joins (separate clots, an embolus carried
#: away) are separate groups of the lagged inverse where their markers lie more than
#: this many channel heights apart: the projection's coupling between them decays like
#: exp(-pi x / ly) (about 2e-3 here), so dropping it from the preconditioner costs a
#: direction at most, and each group's inverse costs its own size cubed
GROUP_GAP = 2.0
#: GMRES restart length and iteration limit
RESTART, MAX_ITERATIONS = 400, 2000
#: weights of the kept solutions (oldest first) in the extrapolation that gives a step's
#: first direction (ImplicitForce._first_direction), by the number of solutions used:
#: constant, linear, quadratic in time.  Linear is the default: a quadratic one
#: amplifies the kept solutions' own errors (rtol each) 4.4-fold against 2.2-fold
#: (docs/benchmarks/marker_solve.md).
EXTRAPOLATION = {1: (1.0,), 2: (-1.0, 2.0), 3: (1.0, -3.0, 3.0)}
#: dense mode, one group of markers: the lagged inverse is kept across a new stiffness
#: and across a new marker set (beads joining or leaving the boundary where bonds snap)
#: where at least this share of the new set's markers are in the inverse's; below, N and
#: the inverse are made anew
LAG_KEEP_MIN = 0.5
#: ... and only where making N and the inverse anew (the inverse alone, for the same
#: set) would cost at least this many projections (_rebuild_cost); below, they are
#: made anew at once
LAG_MIN_COST = 1.0
#: dense mode: GMRES directions allowed in one step (a fresh inverse needs one or two)
MAX_DENSE_ITERATIONS = 50
#: dense mode: GMRES directions per cycle, and the bytes a rank may keep for their
#: projected increments (three grid vectors each); a cycle ends by applying its sum
CYCLE, STORE_BYTES = 10, 256 * 2**20


#: a solved step of the marker system, kept for the next steps' first direction: its
#: solution U of (I + N C) U = z, z, C U and the version of the C it was made with
_Solved = namedtuple("_Solved", "step U z CU C")


def _directions_to_go(est, target, ratio):
    """Directions a solve still needs to bring its residual ``est`` to ``target`` if each
    keeps reducing it by ``ratio`` (infinite for a ratio of 1 or more)."""
    if ratio >= 1.0:
        return np.inf
    return np.log(target / est) / np.log(ratio)


def _condensed(K):
    """K as a CondensedStiffness (a dense array: one without interior)."""
    return K if isinstance(K, CondensedStiffness) else CondensedStiffness.from_dense(K)


def _support_boxes(Xm, grid, support):
    """Boxes of cells (:class:`~clot_petsc.grid.mac.Extent`) that hold every face the
    stencils of the points Xm reach, with two cells to spare on every side: one box per
    cluster of points along x (points whose boxes would not overlap make separate ones,
    so clots far apart are not one box over the vessel)."""
    if not len(Xm):
        return []
    m = int(np.ceil(support)) + 2
    ci = np.floor(Xm[:, 0] / grid.hx).astype(np.int64)
    cj = np.floor(Xm[:, 1] / grid.hy).astype(np.int64)
    order = np.argsort(ci, kind="stable")
    parts = np.split(order, np.flatnonzero(np.diff(ci[order]) > 2 * m) + 1)
    return [Extent(max(int(ci[k].min()) - m, 0), min(int(ci[k].max()) + m + 1, grid.nx),
                   max(int(cj[k].min()) - m, 0), min(int(cj[k].max()) + m + 1, grid.ny))
            for k in parts]


def _group_index(labels):
    """The marker components (2 k, 2 k + 1 for marker k) of each group of ``labels`` (a
    group per marker), or None for one group."""
    if labels is None:
        return None
    out = []
    for k in range(int(labels.max()) + 1):
        m = np.flatnonzero(labels == k)
        out.append(np.stack([2 * m, 2 * m + 1], axis=1).ravel())
    return out


def _same_labels(a, b):
    return (a is None and b is None) or (a is not None and b is not None
                                         and np.array_equal(a, b))


def _matching(old, ids):
    """(rows of ``ids`` found in ``old``, their rows in ``old``): markers by identity."""
    order = np.argsort(old)
    at = np.minimum(np.searchsorted(old, ids, sorter=order), len(old) - 1)
    found = old[order[at]] == ids
    return np.flatnonzero(found), order[at[found]]


def _components(rows):
    """Marker rows -> their (x, y) components in a bead-major marker-space vector."""
    return (2 * np.asarray(rows, dtype=np.int64)[:, None] + np.arange(2)).ravel()


def _owners(sizes, ranks):
    """The rank of each group (sizes in order along the channel): contiguous runs of
    groups with about equal sums of sizes."""
    edges = np.cumsum(sizes) - 0.5 * np.asarray(sizes)     # (each group's middle)
    return [min(ranks - 1, int(e * ranks // sum(sizes))) for e in edges]


def _mobility_state(N, prefix="N"):
    """{name: array} of a lagged N: dense, kept in its faces, or by groups (gathered
    from their owners onto rank 0, whose state is the checkpoint's: collective)."""
    if isinstance(N, BlockDiagonal):
        out = {}
        for k, B in enumerate(N.gathered() or ()):
            out.update(_mobility_state(B, f"{prefix}{k}"))
        return out
    if isinstance(N, FaceMobility):
        return N.state(prefix + "_face_")
    return {prefix: N}


def _mobility_from_state(st, groups, prefix="N"):
    """The lagged N of :func:`_mobility_state` (``groups``: the index of each group)."""
    if groups is not None:
        return BlockDiagonal([_mobility_from_state(st, None, f"{prefix}{k}")
                              for k in range(len(groups))], groups)
    if prefix + "_face_PS" in st:
        return FaceMobility.from_state(st, prefix + "_face_")
    return np.array(st[prefix], dtype=float)


class FlexibleArnoldi:
    """One cycle of flexible GMRES (Saad 1993) in marker space.

    Directions p_k are arbitrary (a preconditioner's M v_k, or any trial vector); the
    caller supplies each with C p_k and its image w_k = (I + N C) p_k (one projection),
    and the cycle keeps the Arnoldi basis V, the Hessenberg matrix in Givens-rotated form
    and the estimate of the residual norm, min_y ||r0 - W y||, which is exact up to
    round-off.

    A cycle's arrays take (3 m + 1) 2n numbers (in Krylov mode m = min(400, 2n)):
    :meth:`restart` begins the next cycle, of this step or a later one, in them.

    Parameters
    ----------
    r0 : (2n,) array
        The residual the cycle starts from (nonzero).
    m : int
        Directions at most.
    """

    def __init__(self, r0, m):
        n2 = len(r0)
        self.V = np.empty((m + 1, n2))
        self.P, self.CP = np.empty((m, n2)), np.empty((m, n2))
        self.H = np.zeros((m + 1, m))
        self.cs, self.sn = np.zeros(m), np.zeros(m)
        self.g = np.zeros(m + 1)
        self.m, self.k = m, 0
        self._begin(r0)

    def _begin(self, r0):
        self.res0 = float(np.linalg.norm(r0))
        self.V[0] = r0 / self.res0
        self.g[0] = self.res0

    def fits(self, n2, m):
        """Whether a cycle of ``m`` directions in 2n = ``n2`` unknowns fits these arrays."""
        return self.m == m and self.V.shape[1] == n2

    def restart(self, r0):
        """Begin a new cycle from ``r0`` (nonzero, of this cycle's size) in this cycle's
        arrays, with the same numbers as a new cycle: H, the rotations and g accumulate
        from zero, so the parts the last cycle wrote are zeroed again; the rows of V, P
        and CP are written before they are read.

        Returns
        -------
        FlexibleArnoldi
            This cycle.
        """
        k = self.k
        self.H[:k + 1, :k] = 0.0
        self.cs[:k] = 0.0
        self.sn[:k] = 0.0
        self.g[:k + 1] = 0.0
        self.k = 0
        self._begin(r0)
        return self

    @property
    def basis(self):
        """The basis vector the next preconditioned direction is made from."""
        return self.V[self.k]

    def add(self, p, Cp, w):
        """Take direction p (with C p and w = (I + N C) p); returns (the residual
        estimate, the norm of w's new component: 0 at a lucky breakdown)."""
        k, V, H, cs, sn, g = self.k, self.V, self.H, self.cs, self.sn, self.g
        self.P[k], self.CP[k] = p, Cp
        w = np.array(w, dtype=float)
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
        if hn > 0.0:
            V[k + 1] = w / hn
        self.k = k + 1
        return abs(float(g[k + 1])), hn

    @property
    def full(self):
        """Whether the cycle holds its ``m`` directions."""
        return self.k == self.m

    def solution(self):
        """(y, sum y_k p_k, sum y_k C p_k): the residual-minimising combination."""
        k = self.k
        y = la.solve_triangular(self.H[:k, :k], self.g[:k], check_finite=False)
        return y, y @ self.P[:k], y @ self.CP[:k]


class ImplicitForce:
    """The implicit marker-force correction of the projected velocity.

    Parameters
    ----------
    grid : MACGrid
    kernel : str
        Delta kernel (as in clot_petsc.ib.kernels).
    rebuild : float
        Dense mode: rebuild the lagged inverse (I + N C)^{-1} when its first step leaves a
        relative residual above this (module docstring).  It sets the cost, not the
        answer.
    solver : {'auto', 'dense', 'krylov'}
        How the marker system is solved (module docstring).
    rtol : float
        The solve stops at ||z - (I + N C) U|| <= rtol ||z||, z = J u_p (both modes).
    dense_max : int
        'auto' takes the dense solve up to this many markers.

    Attributes
    ----------
    mode : str
        'dense' or 'krylov', as chosen at the last rebuild.
    iterations, residual : int, float
        Projections (GMRES directions) and relative residual of the last
        correction.
    lag_residual : float
        Dense mode: the fraction of its residual the lagged inverse's first step left
        in the last correction (0 where the solve took no such step: a measure of its
        staleness).
    rebuilds : int
        Lagged inverses built so far (N in dense mode, the preconditioner in Krylov mode).
    """

    def __init__(self, grid, kernel="peskin4", rebuild=0.1, solver="auto", rtol=1e-6,
                 dense_max=AUTO_DENSE_MAX, mobility="kernel"):
        if solver not in SOLVERS:
            raise ValueError(f"implicit solver must be one of {SOLVERS}, not {solver!r}")
        if mobility not in MOBILITIES:
            raise ValueError(f"implicit mobility must be one of {MOBILITIES}, "
                             f"not {mobility!r}")
        self.mobility = mobility
        self.grid, self.kernel = grid, get_kernel(kernel)
        #: kernel mobility: N from the projection's lattice tables (made at first use)
        self._box = BoxMobility(grid.nx, grid.ny, grid.hx, grid.hy)
        self.rebuild = float(rebuild)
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
        self._du, self._dv, self._phi = grid.create_vec(), grid.create_vec(), grid.create_vec()
        self._store = []        # dense mode: the GMRES directions' grid vectors
        self._history = []      # _Solved of the last steps (_remember)
        #: the stiffness C's version (one more at each new C): a kept C U is this C's
        #: only where it has this version
        self._C_version = 0
        #: dense mode: the identities of N's markers, the step N was wholly built in
        #: (None where it was extended from a lagged one: then never fresh)
        self._N_ids = self._N_step = None
        #: probe projections of N (rebuilds and extensions), and the extensions
        self.probes = self.extensions = 0
        #: dense mode: directions spent beyond one a step since N was last built
        self._spent = 0
        #: dense mode: a poor lagged inverse is rebuilt once those directions reach this
        #: fraction of a rebuild's cost (_rebuild_cost; 0: as soon as it is poor)
        self.payback = 1.0
        #: how many of the last steps' solutions the first direction of a step is
        #: extrapolated from (0: a zero start; keys of EXTRAPOLATION)
        self.extrapolation = 2
        self._X = None          # the markers J is built at (this step's)
        self._boxes = []        # boxes of cells around them (_support_boxes)
        self._step = None       # the flow's step of the last correction
        self._N_at = self._K_at = None
        #: this step's layout; Krylov mode: the edges its preconditioner was built with
        self._lay = self._N_lay = None
        self.marker_positions = None     # the points J is built at (this step's)
        self.n = 0
        self.rebuilds = 0
        self.mode = self.N = None
        self._its_ref = None    # Krylov mode: iterations of the first solve after a rebuild
        self._cycle = None      # the last FlexibleArnoldi, whose arrays the next reuses
        #: dense mode: the lagged inverse of each group of markers (.lagged), made for
        #: each new stiffness C; the groups (index arrays into the 2 n marker
        #: components, None: one group) and their labels per marker
        self._inverses = None
        self._groups = self._group_labels = None
        self._owner = None      # (the rank of each group)
        self._N_stats = ()      # (each group's sizes: _stats)
        #: dense mode: CA (or the factors) not yet made for the current N and C (made
        #: at first use, so that a new stiffness and a new N in one step cost one)
        self._inverse_stale = False
        self._factored = False  # (whether it is kept as factors: _make_inverses)
        #: dense mode, one group: the lagged inverse kept across a new stiffness or
        #: marker set (``lag_stiffness``, on by default; ``_lagging``: the inverse is not
        #: this C's, so a direction's C d is made with this C, and where the set changed
        #: ``_embed`` maps this set's components to the inverse's); this set's marker
        #: identities
        self.lag_stiffness = True
        self._lagging, self._embed, self._ids = False, None, None
        #: dense mode: make N anew at the start of each step (_refresh: the lagged one
        #: proved too poor within a step)
        self._eager = False
        self._sum_root = None   # the one rank that holds all of J's columns (or None)
        self.iterations, self.residual = 0, 0.0
        #: dense mode: the relative residual the lagged inverse left after its first
        #: step, in the last correction (how stale it is)
        self.lag_residual = 0.0
        #: wall seconds of the coupling's projections ('ib projection': the grid work the
        #: implicit coupling adds to the flow -- each step's projected increments, their
        #: pressure solves and their addition to u, v; the probes of N at a rebuild),
        #: apart from the marker-space arithmetic
        self.timers = {}
        #: ('ib marker space': the dense mode's own arithmetic -- N, C's blocks, the
        #: lagged inverse made and applied -- this rank's share of it where groups of
        #: markers are dealt to ranks)
        self._ph = phases(self.timers, "ib projection", "ib marker space")

    # ---------------------------------------------------------------- J
    def follow(self, X, width=None, layout=None):
        """Build J at this step's markers X (n, 2).

        Parameters
        ----------
        X : (n, 2) float64, C-contiguous
            The body's markers (the unknowns of the marker system).
        width : int, optional
            Check that every marker's support stays within this many ghost cells of the
            grid (``MarkerMap.update``'s check).
        layout : clot_petsc.clot.surface.MarkerLayout, optional
            The points the fluid sees, tied to X linearly (E, W): J is then W^T J_m, J_m
            the delta weights at the layout's points ``marker_positions``.

        Returns
        -------
        (bad, first, which)
            ``MarkerMap.update``'s verdict (bad = 0: all markers fine; ``first`` indexes
            ``marker_positions``), the same on every rank (it reads the replicated X).
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        Xm = X if layout is None else layout.positions(X)
        out = (self._jmap.update(Xm) if width is None
               else self._jmap.update(Xm, None, width))
        self._X, self._lay, self.marker_positions = X, layout, Xm
        self._sum_root = self._sole_contributor(self._jmap.nnz > 0)
        self._boxes = _support_boxes(Xm, self.grid, self.kernel.support)
        return out

    def spread_force(self, F, ru, rv, scale):
        """Add ``scale`` J^T F / (hx hy) to ru, rv: the explicit force, spread with this
        step's J (:meth:`follow`)."""
        g = self.grid
        Fm = F if self._lay is None else self._lay.forces(F)
        self._jmap.spread(np.ascontiguousarray(Fm, dtype=np.float64).reshape(-1),
                          scale / (g.hx * g.hy), ru, rv, True)

    def _all_columns(self, X):
        """(Ju, Jv) over every face of the grid, as scipy CSR (n, nx ny), built at X
        (after :meth:`follow` at X: its layout)."""
        g = self.grid
        Xm = self.marker_positions
        if self._jall is not self._jmap:   # (one rank: the owned map, built at X already)
            self._jall.update(Xm)
        shape = (len(Xm), g.nx * g.ny)
        J = [sp.csr_matrix(self._jall.csr(f), shape=shape) for f in ("u", "v")]
        if self._lay is not None:
            J = [sp.csr_matrix(self._lay.W.T @ Jc) for Jc in J]
        return tuple(J)

    def _sole_contributor(self, mine):
        """The one rank whose owned faces the markers' supports touch, or None (none
        or several, or one rank in all).

        A marker-space sum J (u, v) over ranks then has one nonzero term: broadcast from
        that rank instead of an ``Allreduce``.  The result is the same to the bit (the
        other terms are zeros), but only the receivers wait: an ``Allreduce`` makes the
        owner wait for the slowest rank too, several times a step, where a clot lies on
        one side of a subdomain boundary.  Decided at each build of J (one
        ``allgather`` of a flag).
        """
        if self._nranks == 1:
            return None
        owners = [r for r, has in enumerate(self._mpi.allgather(bool(mine))) if has]
        return owners[0] if len(owners) == 1 else None

    # ---------------------------------------------------------------- the lagged inverse
    def stale(self, X, K=None, layout=None, ids=None):
        """Whether :meth:`prepare` has work for markers X: none made yet, a new marker
        set (other identities ``ids``, or another number), or a new stiffness K.
        (Markers that moved, or a layout whose edges changed where bonds snapped, only
        make the lagged inverse a worse preconditioner: :meth:`correct` rebuilds it when
        it is too poor.)"""
        if self._N_at is None or len(X) != self.n:
            return True
        if ids is not None and self._ids is not None and not np.array_equal(ids, self._ids):
            return True
        return K is not None and K is not self._K_at

    def choose_mode(self, n):
        """'dense' or 'krylov' for n markers (in the largest group of the dense solve)
        under this object's ``solver`` setting."""
        if self.solver != "auto":
            return self.solver
        return "dense" if n <= self.dense_max else "krylov"

    def prepare(self, X, K, dt, fluid, its_ref=None, layout=None, ids=None):
        """Make the lagged inverse for markers X (n, 2) and stiffness K (2n, 2n,
        bead-major), and build J at X.

        K is a dense array or a :class:`clot_petsc.markerspace.CondensedStiffness`;
        a new object means a new stiffness.  Dense mode, where the body is one group of
        markers and its lagged inverse was made: a new stiffness, or a new marker set
        with identities ``ids`` that keeps at least ``LAG_KEEP_MIN`` of the inverse's
        markers (beads that joined or left the boundary where bonds snapped), keeps the
        inverse as it is (:meth:`_lag_inverse`; the solve's accuracy test rebuilds it
        where it has become poor).  Otherwise a new stiffness for the same number of
        markers keeps N (a preconditioner, kept however the markers moved or the
        layout's edges changed) and remakes the inverse from it; a new marker set with
        ``ids`` keeps N's entries of the markers that stay and probes only the new
        markers' columns (probe mobility, :meth:`_extend_N`); else N is made anew.
        ``its_ref`` restores the Krylov mode's reference iteration count (a restart);
        ``layout`` is the step's marker layout (:meth:`follow`).
        """
        X = np.ascontiguousarray(X, dtype=float)
        n = len(X)
        stale = n > 0 and self.stale(X, K, layout, ids)
        self.n = n
        if not stale:
            return
        self.follow(X, layout=layout)
        # (the dense solve's matrices are its groups': the largest group decides)
        Ks = _condensed(K)
        labels = None if self.solver == "krylov" else self._pieces_apart(Ks, self._X)
        mode = self.choose_mode(n if labels is None else int(np.bincount(labels).max()))
        # N is a preconditioner: kept for the same beads however they moved or their
        # edges changed (CA is remade from it with the new stiffness, and N rebuilt by
        # the solve's accuracy test where it has become poor); extended by identity to
        # a new set of beads; rebuilt where neither is known
        # (a body that breaks up in dense mode stays dense, its inverse kept, while its
        # markers are at most AUTO_DENSE_GROWTH times dense_max: 'auto' would otherwise
        # switch to GMRES and its tens of projections a step, with a new preconditioner
        # at each new stiffness, in the middle of the break-up)
        grown = (mode == "krylov" and self.solver == "auto" and labels is None
                 and n <= AUTO_DENSE_GROWTH * self.dense_max)
        had_N = (mode == "dense" or grown) and self.mode == "dense" and self.N is not None
        by_id = had_N and ids is not None and self._N_ids is not None
        same = (np.array_equal(ids, self._N_ids) if by_id
                else had_N and self._N_at.shape == X.shape)
        N_groups = self._group_labels
        if had_N and labels is None and N_groups is None and self._lag_inverse(
                K, dt, Ks, ids, same):
            return
        self._take_stiffness(K, dt, mode, labels, Ks)
        if mode == "dense":
            self._ids = None if ids is None else np.array(ids, dtype=np.int64)
            # (N is kept in the groups' blocks: a new grouping makes it anew)
            regrouped = not _same_labels(N_groups, self._group_labels)
            if (by_id and not same and self.mobility == "probe"
                    and self._group_labels is None and N_groups is None):
                self._extend_N(fluid, X, ids)
            elif not same or regrouped:
                self._build_N(fluid, X, ids)
            self._inverse_stale = True     # (made at its first use: _lagged_step)
        else:
            self.N = self._inverses = None
            self._build_preconditioner(self._Ks, *self._all_columns(X), fluid, X)
            self._its_ref = its_ref

    # ---------------------------------------------------------------- dense mode
    def _lag_inverse(self, K, dt, Ks, ids, same):
        """Take the stiffness K and the marker set of identities ``ids`` (``same``: the
        lagged inverse's own set) while keeping the lagged inverse as it is; False where
        it cannot be kept (none made, ``lag_stiffness`` off, another set whose markers
        are not known by identity, or too few of them the inverse's).

        Why: a bond that snaps changes the condensed stiffness C by a few ranks and the
        marker set by a few beads, yet making the inverse anew costs (2 n)^3 -- seconds
        for a few thousand markers, every step of a clot that is breaking up.  The
        inverse is a preconditioner: kept, it leaves GMRES a low-rank error to remove in
        a few more directions, and the solve's accuracy test rebuilds it (N, C and the
        inverse at this step's markers) once those have paid for a rebuild.  The dense
        C is then not formed: a direction's C d is one product with the sparse
        condensed stiffness (an interior solve).  Markers the inverse does not know get
        the identity; the answer does not change beyond ``rtol``.
        """
        inv = (self._inverses or {}).get(0)
        if (not self.lag_stiffness or self._inverse_stale or self._groups is not None
                or inv is None or inv.form is None):
            return False
        # (kept only where making it anew -- N too, for another set -- would cost more
        # than the direction or so a step that keeping it may add)
        if (self._inverse_cost() if same else self._rebuild_cost()) < LAG_MIN_COST:
            return False
        embed = None
        if not same:
            if ids is None or self._N_ids is None:
                return False
            embed = self._embedding(ids)
            if len(embed[0]) < LAG_KEEP_MIN * 2 * len(ids):
                return False
        if ids is not None:
            self._ids = np.array(ids, dtype=np.int64)
        self._take_stiffness(K, dt, "dense", dense=False, Ks=Ks)
        self._lagging, self._embed = True, embed
        self._N_step = None          # (not fresh: the inverse is not this C's)
        return True

    def _embedding(self, ids):
        """(components of this set's markers that N's set has, their components in N's
        set, N's size) for the marker set of identities ``ids``."""
        now, lag = _matching(self._N_ids, ids)
        return _components(now), _components(lag), 2 * len(self._N_ids)

    def _lagged_solve(self, r):
        """d = M r for the inverse M lagged in C and the marker set (:meth:`_lag_inverse`):
        the components of markers M knows go through it, those of new markers through the
        identity."""
        inv = self._inverses[0]
        if self._embed is None:
            return inv.solve(r)
        now, lag, m = self._embed
        rl = np.zeros(m)
        rl[lag] = r[now]
        d = np.array(r, dtype=float)
        d[now] = inv.solve(rl)[lag]
        return d

    def _build_N(self, fluid, X, ids=None, step=None):
        """N = J P J^T at markers X (J built there): read off the projection's tables
        (``mobility = 'kernel'``), or one projection per marker component (``'probe'``:
        a loop over the components, each a full distributed pressure solve, beside which
        the Python overhead is negligible); ``ids``: the markers' identities (kept with
        N); ``step``: the flow's step these markers are of (default: its step count
        now)."""
        if self.mobility == "kernel":
            with self._ph["ib marker space"]:
                self.N = self._kernel_N(X)
        else:
            N = self._probe_columns(np.arange(2 * self.n), fluid)
            N = 0.5 * (N + N.T)
            self.N = N if self._groups is None else self._by_groups(
                lambda k, i: N[np.ix_(i, i)])
        self._N_stats = self._stats(self.N)
        self._N_at = X.copy()
        self._N_step = fluid.step_count if step is None else step
        self._spent = 0
        if ids is not None:
            self._N_ids = np.array(ids, dtype=np.int64)
        self.rebuilds += 1

    def _kernel_N(self, X):
        """N at markers X read off the projection's lattice Green's function
        (:class:`.mobility.BoxMobility`): no projection; every rank reads its share of
        the tables at the same replicated J, and every rank gets the sum.  Kept in the
        markers' faces (a :class:`.mobility.FaceMobility`) where they are fewer than
        ``FACE_FORM_MAX`` of the marker components, else as the dense (2 n)^2 N."""
        Ju, Jv = self._all_columns(X)
        if self._groups is None:
            return self._group_N(Ju, Jv, self._mpi)
        # (each group's own N, in its own box, made by its owner alone: a group's J is
        # its markers' rows)
        return self._by_groups(lambda k, i: self._group_N(Ju[i[::2] // 2], Jv[i[::2] // 2],
                                                          None))

    def _group_N(self, Ju, Jv, comm):
        """N of the markers whose J over all faces is (Ju, Jv): in their faces where
        those are at most ``FACE_FORM_MAX`` of the marker components, else dense;
        the look-ups shared by the ranks of ``comm`` (None: all here)."""
        faces = len(np.unique(Ju.indices)) + len(np.unique(Jv.indices))
        if faces <= FACE_FORM_MAX * 2 * Ju.shape[0]:
            return self._box.faces(Ju, Jv, comm=comm)
        return self._box.matrix(Ju, Jv, comm=comm)

    def _by_groups(self, make):
        """The block-diagonal operator over the groups whose block k, with the marker
        components i, is ``make(k, i)`` -- made by the group's owner only."""
        rank = self._rank
        return BlockDiagonal([make(k, i) if self._owner[k] == rank else None
                              for k, i in enumerate(self._groups)], self._groups,
                             self._owner, self._mpi)

    def _blocks(self, A):
        """[(k, block)] of a marker-space operator's groups on this rank ((0, A) for one
        group)."""
        return [(0, A)] if self._groups is None else [(k, B) for k, _, B in A.owned()]

    def _stats(self, N):
        """Each group's (marker components, faces or 0, nonzeros of J_S) of the lagged N,
        on every rank (what the rebuild's cost depends on)."""
        def one(B):
            if isinstance(B, FaceMobility):
                return (B.shape[0], B.PS.shape[0], B.JS.nnz)
            return (B.shape[0], 0, 0)
        mine = {k: one(B) for k, B in self._blocks(N)}
        if self._groups is not None and self._nranks > 1:
            for part in self._mpi.allgather(mine):
                mine.update(part)
        return [mine[k] for k in sorted(mine)]

    def _pieces_apart(self, K, X):
        """Labels (a group per marker) of the pieces of the body that neither the
        stiffness nor the projection couples to within ``GROUP_GAP`` channel heights, or
        None where the body is one group.  Pieces of K_eff (no bond, not even through the
        interior, joins them) whose markers' x extents, widened by the kernel's support,
        come closer than that share a group."""
        count, labels = K.bead_components()
        if count == 1 or len(X) != len(labels):
            return None
        lo = np.full(count, np.inf)
        hi = np.full(count, -np.inf)
        np.minimum.at(lo, labels, X[:, 0])
        np.maximum.at(hi, labels, X[:, 0])
        g = self.grid
        gap = GROUP_GAP * g.ly + 2.0 * self.kernel.support * g.hx
        group = np.empty(count, dtype=np.int64)
        k, reach = -1, None
        for c in np.argsort(lo, kind="stable"):
            if reach is None or lo[c] - reach > gap:
                k += 1
                reach = hi[c]
            else:
                reach = max(reach, hi[c])
            group[c] = k
        return None if k == 0 else group[labels]

    def _rebuild_cost(self):
        """A rebuild of the dense mode's N and its inverse, in projections (the payback
        rule): 2 n probes, or the look-ups in the kernel's tables, N's assembly and the
        dense arithmetic of the form :meth:`_make_inverses` will take
        (``KERNEL_REBUILD_TABLES``, ``KERNEL_REBUILD_ASSEMBLY``, ``KERNEL_REBUILD_SCALE``,
        ``FACTOR_REBUILD_SCALE``; for an N kept in its faces the |S|^2 look-ups, the
        sparse product J_S^T C and the |S|^3 factorisation, ``FACE_PRODUCT_SCALE``,
        ``FACE_REBUILD_SCALE``)."""
        if self.mobility == "probe":
            return 2 * self.n
        cells = self.grid.nx * self.grid.ny
        cost = KERNEL_REBUILD_TABLES + self._inverse_cost()
        for m, faces, _ in self._N_stats:
            cost += (faces or m) ** 2 / (KERNEL_REBUILD_ASSEMBLY * cells)
        return cost

    def _inverse_cost(self):
        """The dense arithmetic of making the lagged inverses from N, in projections
        (part of :meth:`_rebuild_cost`)."""
        cells = self.grid.nx * self.grid.ny
        cost = 0.0
        # (each group's N in the form it has now: the form its rebuild will likely take)
        for m, faces, nnz in self._N_stats:
            if faces:
                cost += (nnz * m / (FACE_PRODUCT_SCALE * cells)
                         + faces ** 3 / (FACE_REBUILD_SCALE * cells))
            else:
                scale = (FACTOR_REBUILD_SCALE if m // 2 >= FACTOR_FROM or self._eager
                         else KERNEL_REBUILD_SCALE)
                cost += m ** 3 / (scale * cells)
        return cost

    def _probe_columns(self, cols, fluid):
        """(2 n, len(cols)): the columns J P J^T e_k of the marker components ``cols``,
        one projection each, at this step's J."""
        out = np.empty((2 * self.n, len(cols)))
        e = np.zeros(2 * self.n)
        for j, k in enumerate(cols):
            e[k] = 1.0
            out[:, j] = self.apply_N(e, fluid)
            e[k] = 0.0
        self.probes += len(cols)
        return out

    def _extend_N(self, fluid, X, ids):
        """N for a new marker set ``ids`` from the lagged one: the entries between
        markers that stay are kept (a preconditioner, like the rest of the lagged N),
        the new markers' rows and columns are probed here (2 projections a new marker),
        those of markers that left are dropped.  Where beads join the boundary as bonds
        snap, a step then costs a few probes, not the 2 n of a rebuild."""
        ids = np.array(ids, dtype=np.int64)
        stay, src = _matching(self._N_ids, ids)   # (rows now, rows in N)
        comp = _components
        new = np.setdiff1d(np.arange(2 * self.n), comp(stay))
        N = np.zeros((2 * self.n, 2 * self.n))
        N[np.ix_(comp(stay), comp(stay))] = self.N[np.ix_(comp(src), comp(src))]
        if len(new):
            cols = self._probe_columns(new, fluid)
            N[:, new] = cols
            N[new, :] = cols.T
            # (the new block itself: symmetric to round-off, made exactly so)
            N[np.ix_(new, new)] = 0.5 * (cols[new] + cols[new].T)
        self.N = N
        self._N_stats = self._stats(N)
        self._N_ids = ids
        self._N_at = X.copy()      # (the shape of the set: N is not fresh at X)
        self._N_step = None
        self.extensions += 1

    def _make_inverses(self, factored=None):
        """The lagged inverse of each group (:class:`.lagged.LaggedInverse`) from its
        lagged N and this stiffness's C: as CA, or from ``FACTOR_FROM`` markers or where
        N is made on every step (``_eager``) as factors, or in its faces where N is kept
        so.  ``factored`` overrides the choice (a restart makes the form it was made
        in)."""
        self._inverse_stale = False
        self._factored = self._eager if factored is None else bool(factored)
        if self._lagging:
            # (the inverse was kept across new stiffnesses: this C, and N, made now at
            # this step's markers by the caller, replace it)
            if self.N.shape[0] != 2 * self.n:
                raise RuntimeError("implicit: the lagged N is not this marker set's")
            with self._ph["ib marker space"]:
                self._dense_stiffness(None)
            self._lagging, self._embed = False, None
        with self._ph["ib marker space"]:
            for k, N in self._blocks(self.N):
                # (the size of the group decides, each group's inverse being its own)
                self._inverses[k].make(N, self._factored or N.shape[0] // 2 >= FACTOR_FROM)

    @property
    def inverse_forms(self):
        """The form of the lagged inverse of each group this rank holds (all of them on
        one rank; :data:`.lagged.FORMS`), dense mode."""
        return [self._inverses[k].form for k in sorted(self._inverses or ())]

    def apply_N(self, w, fluid):
        """N w = J P J^T w: spread, project (a probe, on the boxes around the markers:
        the flow's state is untouched), interpolate."""
        self._spread_into(w, self._du, self._dv)
        with self._ph["ib projection"]:   # (a pressure solve the coupling adds, as in correct)
            fluid.probe_pressure(self._du, self._dv, self._phi, self._boxes)
            fluid.probe_projected(self._du, self._dv, self._phi, self._boxes, self._du,
                                  self._dv)
        return self.interpolate(self._du, self._dv)

    def _lagged_step(self, r):
        """(d, C d) with d = (I + N_lag C)^{-1} r, group by group."""
        if self._inverse_stale:
            self._make_inverses()
        with self._ph["ib marker space"]:
            if self._lagging:     # (this C's product: the inverse is an older one's)
                d = self._lagged_solve(r)
                return d, self.c * (self._Ks @ d)
            if self._groups is None:
                return self._inverses[0].step(r)
            # (each group's step by its owner, gathered: every rank gets the same bits)
            out = self.C.assemble({k: np.stack(self._inverses[k].step(r[i]), axis=1)
                                   for k, i, _ in self.C.owned()}, (2,))
            return np.ascontiguousarray(out[:, 0]), np.ascontiguousarray(out[:, 1])

    def _cycle_length(self):
        """Directions kept per cycle of the dense mode's GMRES: each keeps three grid
        vectors (its projected increment and pressure), at most ``STORE_BYTES`` a rank."""
        per = 3 * 8 * max(1, self._du.getLocalSize())
        return int(min(CYCLE, max(2, STORE_BYTES // per)))

    def _arnoldi(self, r, m):
        """A GMRES cycle of ``m`` directions from the residual ``r``: in the arrays of the
        last cycle where they fit (so that a step does not allocate, fault in and zero
        (3 m + 1) 2n numbers again), else in new ones."""
        cyc = self._cycle
        if cyc is not None and cyc.fits(len(r), m):
            return cyc.restart(r)
        self._cycle = FlexibleArnoldi(r, m)
        return self._cycle

    def _probe_store(self, k):
        """The k-th direction's grid vectors (du, dv, phi), made once and reused."""
        while len(self._store) <= k:
            g = self.grid
            self._store.append((g.create_vec(), g.create_vec(), g.create_vec()))
        return self._store[k]

    def _commit(self, y, fluid):
        """u^{n+1} -= sum_k y_k P J^T C p_k (and its pressure), from the stored
        increments and pressures of the cycle's directions; returns J u^{n+1}."""
        with self._ph["ib projection"]:
            fluid.add_probes([-float(c) for c in y], self._store[:len(y)])
        return self.interpolate(fluid.u, fluid.v)

    def _remember(self, U, z, CU, step):
        """Keep this step's solution U of (I + N C) U = z, and its C U, for the next
        steps' first direction (the last ``extrapolation`` steps in a row, this marker
        set)."""
        hist = self._history
        if hist and (hist[-1].step != step - 1 or len(hist[-1].U) != len(U)):
            hist.clear()
        hist.append(_Solved(int(step), np.array(U, dtype=float), np.array(z, dtype=float),
                            np.array(CU, dtype=float), self._C_version))
        del hist[:-max(1, self.extrapolation)]

    def _first_direction(self, z):
        """(p, C p): the step's first direction, from the last steps' solutions, or None
        where there are none.

        With U_e and z_e the last steps' solutions and right-hand sides extrapolated in
        time by the same weights (so that (I + N C) U_e = z_e held for a constant
        operator), p = U_e + M (z - z_e), M the lagged inverse: its residual is M's
        error on the small unforeseen part z - z_e of this step's right-hand side, plus
        the extrapolation error of the operator's drift as the markers move -- both far
        below M's error on z itself, so that one direction often suffices.
        """
        hist = self._history[-self.extrapolation:] if self.extrapolation else []
        if not hist or len(hist[-1].U) != 2 * self.n:
            return None
        w = EXTRAPOLATION[len(hist)]
        Ue = sum(c * h.U for c, h in zip(w, hist))
        ze = sum(c * h.z for c, h in zip(w, hist))
        # C U_e from the kept C U (a dense product saved) where they are this C's
        if all(h.C == self._C_version for h in hist):
            CUe = sum(c * h.CU for c, h in zip(w, hist))
        else:
            CUe = self.C @ Ue if self.C is not None else self.c * (self._Ks @ Ue)
        d, Cd = (self._lagged_step if self.mode == "dense" else self._precondition)(z - ze)
        return Ue + d, CUe + Cd

    def _refresh(self, fluid, step):
        """Make N anew at this step's markers before the step's first direction, where
        the lagged inverse failed within a recent step (``_eager``) and is not this
        step's.

        A stale inverse that fails within a step is rebuilt there anyway, after its
        first directions were spent for little; made first, the step needs the one or
        two directions of a fresh inverse.  Whether the next step should do the same is
        measured here, in marker space: preconditioned by the inverse just replaced,
        this step's operator would be I + E, E = (N - N_lag) C (I + N C)^{-1} (to first
        order), and GMRES stalls on the modes E amplifies (a projection per direction
        for little), so its largest gain ``rho`` (a few seeded power steps, dense
        products only) rates the lagged inverse.  The next steps refresh while a solve
        reducing its residual by ``rho`` a direction would need more directions than a
        rebuild and the two or three of a fresh inverse cost (the stall rule of
        :meth:`_dense_solve`), and lag N again once it would not.
        """
        if not self._eager or self._N_step == step:
            return
        N_lag = self.N
        self._build_N(fluid, self._X, ids=self._ids, step=step)
        self._make_inverses()
        if N_lag.shape != self.N.shape:
            return      # (no estimate across a new marker set: as it was for the next)
        if isinstance(self.N, np.ndarray) and isinstance(N_lag, np.ndarray):
            dN = (self.N - N_lag).__matmul__
        else:   # (either kept in its faces: two sparse-and-small products)
            dN = lambda w: self.N @ w - N_lag @ w       # noqa: E731
        v = np.random.default_rng(REFRESH_SEED).standard_normal(2 * self.n)
        rho = 0.0
        for _ in range(REFRESH_POWER_STEPS):
            v /= np.linalg.norm(v)
            v = dN(self._lagged_step(v)[1])
            rho = float(np.linalg.norm(v))
            if rho == 0.0:
                break
        self._eager = self.agree(rho > 0.0 and _directions_to_go(
            1.0, self.rtol, rho) > self._rebuild_cost() + 3)

    def _dense_solve(self, z, fluid, step, base=None):
        """(I + N C) U = z for this step's J: GMRES right-preconditioned with the lagged
        inverse (I + N_lag C)^{-1}; (U, C U, J u^{n+1}).  ``step``: the flow's step this
        solve belongs to.  ``base``: None for the step's solve (which starts from the
        last steps' solutions and is kept for the next steps'), else the solution the
        flow already received, for a further correction U of it within the step
        (:meth:`correct_defect`: then J u^{n+1} - base - U is the residual).

        Each direction p_k costs one projection, a probe P J^T C p_k that is kept, so
        that the flow gets the solution's correction at the end of a cycle as a sum of
        stored increments, without a further pressure solve; the residual of the flow
        then is J u^{n+1} - U, read by one interpolation.  GMRES minimises the residual
        over the directions that preconditioned Richardson iteration would take, so it
        never needs more projections, and fewer where the lagged inverse is poor in a
        few directions (markers that moved).

        Where the lagged inverse's first direction leaves more than ``rebuild`` of the
        residual it was given and the directions it wasted since the last rebuild have
        paid for one (``payback``), or where a direction fails to halve the residual
        before the solve is done and the directions still to go at that rate would cost
        more than a rebuild, the cycle ends and N is rebuilt here, at this step's
        markers; a solve not yet done goes on in a new cycle from the residual, with the
        fresh inverse (with which a residual that no longer halves is the system's
        round-off floor).
        """
        n2 = len(z)
        bnorm = float(np.linalg.norm(z))
        U, CU = np.zeros(n2), np.zeros(n2)
        if bnorm == 0.0:                # markers at rest in u_p: no force, no correction
            self.iterations, self.residual, self.lag_residual = 0, 0.0, 0.0
            if base is None:
                self._remember(U, z, CU, step)
                return U, CU, z.copy()
            return U, CU, base + z
        # (a correction within the step: to the step's accuracy, not its own, which may
        # lie below the round-off of the flow it corrects)
        target = self.rtol * (bnorm if base is None
                              else max(bnorm, float(np.linalg.norm(base))))
        if base is not None and self.agree(bnorm <= target):
            self.iterations, self.lag_residual = 0, 0.0
            self.residual = bnorm / target * self.rtol
            return U, CU, base + z
        r, res, its, last = z, bnorm, 0, np.inf
        floor, lag_seen = False, False
        self.lag_residual = 0.0
        if base is None:
            self._refresh(fluid, step)
        guess = self._first_direction(z) if base is None else None
        while True:
            cyc = self._arnoldi(r, self._cycle_length())
            rebuild = stall = False
            while True:
                # the first direction of a step from the last steps' solutions
                # (flexible GMRES: a direction need not be M v_k); the others are the
                # lagged inverse's
                trial = guess is not None and its == 0
                p, Cp = guess if trial else self._lagged_step(cyc.basis)
                du, dv, phi = self._probe_store(cyc.k)
                self._spread_into(Cp, du, dv)
                with self._ph["ib projection"]:
                    # (the projection where the markers read it: the flow gets the
                    # cycle's sum at its end, _commit)
                    fluid.probe_pressure(du, dv, phi, self._boxes)
                    fluid.probe_projected(du, dv, phi, self._boxes, self._du, self._dv)
                est, hn = cyc.add(p, Cp, p + self.interpolate(self._du, self._dv))
                its += 1
                before, last = last, est
                done = est <= target or hn == 0.0
                floor = rebuild = stall = False
                if not trial:
                    fresh = self._N_step == step
                    ratio = est / min(before, bnorm)
                    first = not lag_seen
                    if first:           # how much the lagged inverse's first step left
                        self.lag_residual, lag_seen = ratio, True
                    # with an inverse made at these very markers, a residual that no
                    # longer halves is the round-off floor of the system, not a poor
                    # preconditioner
                    floor = not done and fresh and ratio > 0.5
                    # a poor lagged inverse: its first step left more than `rebuild` of
                    # the residual it was given (remade even where the solve is done:
                    # for the next steps), or the iteration stalls; rebuilt below, at
                    # these markers
                    # -- the first only once the directions spent beyond one a step
                    # since the last rebuild have paid for a rebuild (_rebuild_cost, in
                    # projections: so rebuilds never cost more than twice what a poor
                    # inverse wastes; a fast-deforming clot would otherwise rebuild
                    # every few steps); the stall once the directions still to go at
                    # this rate would cost more than a rebuild and the two or three a
                    # fresh inverse then needs
                    cost = self._rebuild_cost()
                    stall = not fresh and not done and ratio > 0.5 and (
                        _directions_to_go(est, target, ratio) > cost + 3
                        or its >= MAX_DENSE_ITERATIONS // 2)
                    rebuild = stall or (not fresh and first and ratio > self.rebuild
                                        and self._spent >= self.payback * cost)
                # one decision for all ranks: each projection is collective
                done, floor, rebuild, stall = self.agree((done, floor, rebuild, stall))
                if done or floor or rebuild or cyc.full or its >= MAX_DENSE_ITERATIONS:
                    break
            y, dU, dCU = cyc.solution()
            U += dU
            CU += dCU
            Ue = self._commit(y, fluid)
            r = Ue - U if base is None else Ue - base - U
            res = float(np.linalg.norm(r))
            if rebuild:
                self._build_N(fluid, self._X, ids=self._ids, step=step)
                self._make_inverses()
                # (an inverse that failed within one step -- the solve stalled, not only
                # a poor one that paid for its rebuild: the next steps make theirs
                # before their first direction, while that pays: _refresh; a probed N,
                # 2 n projections, never pays)
                self._eager = stall and self.mobility == "kernel"
            # the flow's own residual decides (it carries the round-off of the sums)
            done = self.agree(res <= target)
            if done or floor or its >= MAX_DENSE_ITERATIONS or res == 0.0:
                break
        self.iterations, self.residual = its, res / target * self.rtol
        self._spent += max(its - 1, 0)
        if base is None:
            self._remember(U, z, CU, step)
        if res > target and not floor:
            raise SimulationError(
                f"step {step}: implicit marker solve stopped after {its} "
                f"iterations at relative residual {self.residual:.2e} > "
                f"clot.implicit_rtol = {self.rtol:g}")
        return U, CU, Ue

    # ---------------------------------------------------------------- Krylov mode
    def _build_preconditioner(self, K, Ju, Jv, fluid, at):
        """Factorise I + alpha J J^T C (module docstring), alpha fitted per component,
        with J (Ju, Jv) built at the markers ``at``."""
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
        self._N_at = np.array(at, dtype=float)
        self._N_lay = None if self._lay is None else self._lay.edges.copy()
        self.rebuilds += 1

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

    def agree(self, flags):
        """Rank 0's flags on every rank (the stopping decisions of the solves, and any
        decision that starts collective work: each projection is collective)."""
        if self._mpi.Get_size() > 1:
            flags = self._mpi.bcast(flags, root=0)
        return flags

    def _gmres(self, z, fluid, step, base=None):
        """(U, C U) with (I + N C) U = z: right-preconditioned restarted GMRES
        (``step``, ``base``: as in :meth:`_dense_solve`).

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
        # (a correction within the step: to the step's accuracy, as in the dense mode)
        target = self.rtol * (bnorm if base is None
                              else max(bnorm, float(np.linalg.norm(base))))
        if base is not None and self.agree(bnorm <= target):
            self.residual = bnorm / target * self.rtol
            return U, CU
        m = min(RESTART, n2)
        r, res, its = z, bnorm, 0
        guess = self._first_direction(z) if base is None else None
        while True:
            cyc = self._arnoldi(r, m)
            while True:
                # the first direction from the last steps' solutions (as in the dense
                # mode: flexible GMRES), the others the preconditioner's
                p, Cp = (guess if guess is not None and its == 0
                         else self._precondition(cyc.basis))
                est, hn = cyc.add(p, Cp, p + self.apply_N(Cp, fluid))
                its += 1
                converged = est <= target or hn == 0.0
                # one decision for all ranks: each projection is collective
                stop = self.agree((converged, cyc.full or its >= MAX_ITERATIONS))
                if stop[0] or stop[1]:
                    break
            _, dU, dCU = cyc.solution()
            U += dU
            CU += dCU
            if stop[0]:
                res = est
                break
            r = z - U - self.apply_N(CU, fluid)     # restart from the true residual
            res = float(np.linalg.norm(r))
            if its >= MAX_ITERATIONS or res <= target:
                break
        self.iterations, self.residual = its, res / target * self.rtol
        if base is None:
            self._remember(U, z, CU, step)
        if res > target:
            raise SimulationError(
                f"step {step}: implicit marker solve (GMRES) stopped after "
                f"{its} iterations at relative residual {self.residual:.2e} > "
                f"clot.implicit_rtol = {self.rtol:g}; try clot.implicit_solver = 'dense'")
        return U, CU

    # ---------------------------------------------------------------- transfer
    def _spread_into(self, G, du, dv, scale=1.0):
        """du, dv = scale J^T G on the owned faces (G bead-major (2n,)), zeroed first; the
        dummy v row stays zero (J has no column there).  (J^T / (hx hy) is the spreading
        operator.)"""
        if self._lay is not None:
            G = self._lay.forces(G).reshape(-1)
        self._jmap.spread(np.ascontiguousarray(G, dtype=np.float64), scale, du, dv)

    def interpolate(self, u, v, out=None):
        """J (u, v): marker-space vector (2n,), bead-major, summed over ranks (into
        ``out`` if given)."""
        lay = self._lay
        z = (np.empty(2 * self.n) if out is None else out) if lay is None else \
            np.empty(2 * lay.n)
        root = self._sum_root
        if root is None:
            self._jmap.interpolate(u, v, z)
            if self._nranks > 1:
                self._mpi.Allreduce(MPI.IN_PLACE, z, op=MPI.SUM)
        else:   # one rank holds all the terms (_sole_contributor)
            if self._rank == root:
                self._jmap.interpolate(u, v, z)
            self._mpi.Bcast(z, root=root)
        if lay is not None:   # (the layout's points to the markers: W^T)
            zb = lay.velocities(z).reshape(-1)
            if out is None:
                return zb
            out[...] = zb
            return out
        return z

    def _apply_correction(self, CU, fluid):
        """u^{n+1} -= P J^T CU (in place, a projected increment); returns J u^{n+1}."""
        self._spread_into(CU, self._du, self._dv, scale=-1.0)
        with self._ph["ib projection"]:   # (the projected increment, onto the flow)
            fluid.project_increment(self._du, self._dv)
            fluid.u.axpy(1.0, self._du)
            fluid.v.axpy(1.0, self._dv)
        # J u^{n+1}: the C interpolation reads only the markers' faces
        return self.interpolate(fluid.u, fluid.v)

    def correct(self, fluid):
        """u^{n+1} = u_p - P J^T C U with (I + N C) U = J u_p, in place, for this step's J.

        This step's C U is kept as ``self.CU`` (the implicit force is -C U hx hy / dt^2)
        and U as ``self.U``.

        Returns
        -------
        U : (n, 2)
            The marker velocities J u^{n+1} after the correction (within ``rtol`` of the
            U the force assumed).
        """
        if self.n == 0:
            return np.zeros((0, 2))
        z = self.interpolate(fluid.u, fluid.v)
        self._step = step = fluid.step_count
        if self.mode == "dense":
            self.U, self.CU, Ue = self._dense_solve(z, fluid, step)
            return Ue.reshape(-1, 2)
        self.U, self.CU = self._gmres(z, fluid, step)
        Ue = self._apply_correction(self.CU, fluid)
        if self._its_ref is None:
            self._its_ref = self.iterations
        elif self.agree(self.iterations > 2 * self._its_ref + 2):
            # a poor preconditioner now: rebuilt at this step's markers for the next
            self._build_preconditioner(self._Ks, *self._all_columns(self._X), fluid,
                                       self._X)
            self._its_ref = None
        return Ue.reshape(-1, 2)

    def correct_defect(self, fluid, G):
        """One more correction of this step's force: the force increment ``G`` (bead
        space, (2n,), scaled as C U is: a force dF enters as dF dt / (hx hy)) and its
        implicit response, so that the step's force becomes F0 + dF - dt K (U + dU).

        For the chord iteration of a nonlinear end-of-step force (ClotModel's
        ``force_defect``): G, made divergence-free, is added to u^{n+1}; then
        (I + N C) dU = J u^{n+1} - U, the markers' velocity the last force did not
        assume, is solved with this step's J and lagged inverse and -P J^T C dU added, as
        in :meth:`correct`.  ``U``, ``CU`` and the step's kept solution become the
        totals, so that the next step's first direction extrapolates from them ((I + N C)
        U = z holds for the sums).

        Returns
        -------
        U : (n, 2)
            J u^{n+1} after the correction.
        """
        if self.n == 0:
            return np.zeros((0, 2))
        # u^{n+1} += P J^T G: the correction's own operation with -G
        z = self._apply_correction(-np.asarray(G, dtype=float).reshape(-1), fluid) - self.U
        step, its = self._step, self.iterations
        if self.mode == "dense":
            dU, dCU, Ue = self._dense_solve(z, fluid, step, base=self.U)
        else:
            dU, dCU = self._gmres(z, fluid, step, base=self.U)
            Ue = self._apply_correction(dCU, fluid)
        self.U, self.CU = self.U + dU, self.CU + dCU
        self.iterations += its   # (the step's projections, all its solves)
        hist = self._history
        if hist and hist[-1].step == step:
            last = hist[-1]
            hist[-1] = _Solved(step, self.U.copy(), last.z + z, self.CU.copy(), last.C)
        return Ue.reshape(-1, 2)

    def state(self):
        """Where the lagged inverse was built (and the Krylov mode's reference count),
        and the last solutions the next step's first direction is extrapolated from."""
        if self._N_at is None:
            return {}
        st = {"N_at": self._N_at, "rebuilds": int(self.rebuilds),
              "extensions": int(self.extensions), "probes": int(self.probes),
              "spent": int(self._spent), "eager": bool(self._eager),
              "factored": bool(self._factored)}
        if self.mode == "krylov" and self._N_lay is not None:
            st["N_edges"] = self._N_lay
        if self.mode == "dense":
            # N itself: after extensions it was made at several steps' markers, which
            # no single rebuild repeats (and loading it costs no probes)
            st.update(_mobility_state(self.N))
            if self._group_labels is not None:
                st["N_groups"] = self._group_labels
            if self._N_ids is not None:
                st["N_ids"] = self._N_ids
            if self._lagging:
                # the inverse kept across new stiffnesses: the C it was made with (a
                # restart makes the same), and this marker set
                st["lag_C"], st["lag_n"] = self._inverses[0].C, int(self.n)
                if self._ids is not None:
                    st["ids"] = self._ids
        if self.mode == "krylov" and self._its_ref is not None:
            st["its_ref"] = int(self._its_ref)
        if self._history:   # (the next steps' first direction: a restart repeats it)
            hist = self._history
            st["U_steps"] = np.array([h.step for h in hist], dtype=np.int64)
            st["U_history"] = np.array([h.U for h in hist])
            st["z_history"] = np.array([h.z for h in hist])
            st["CU_history"] = np.array([h.CU for h in hist])
            st["CU_current"] = np.array([h.C == self._C_version for h in hist])
        return st

    def set_state(self, st, K, dt, fluid, layout_at=None):
        """Rebuild the lagged inverse where :meth:`state` says it was built (a restart
        continues bit for bit); ``layout_at(X, edges)``: the marker layout at positions
        X with the given edges."""
        if "N" in st or "N_face_PS" in st or "N_groups" in st:
            self._restore_dense(st, K, dt)
        elif "N_at" in st:
            at = np.array(st["N_at"])
            lay = None
            if layout_at is not None and "N_edges" in st:
                lay = layout_at(at, np.array(st["N_edges"], dtype=np.int64).reshape(-1, 2))
            self.prepare(at, K, dt, fluid, its_ref=st.get("its_ref"), layout=lay)
            self.rebuilds = int(st.get("rebuilds", self.rebuilds))
        # (a checkpoint without the kept C U: C U_e is made anew from C)
        steps = st.get("U_steps", ())
        CU = st.get("CU_history", [np.zeros(0)] * len(steps))
        current = st.get("CU_current", [False] * len(steps))
        self._history = [_Solved(int(k), np.array(U, dtype=float), np.array(zk, dtype=float),
                                 np.array(cu, dtype=float),
                                 self._C_version if ok else -1)
                         for k, U, zk, cu, ok in zip(steps, st.get("U_history", ()),
                                                     st.get("z_history", ()), CU, current)]

    def _restore_dense(self, st, K, dt):
        """The dense mode's lagged N as checkpointed, and CA made from it with K."""
        labels = (np.array(st["N_groups"], dtype=np.int64) if "N_groups" in st
                  else None)
        groups = _group_index(labels)
        if groups is not None:
            self._groups, self._owner = groups, _owners([len(i) for i in groups],
                                                        self._nranks)
            blocks = _mobility_from_state(st, groups).blocks
            self.N = self._by_groups(lambda k, i: blocks[k])
        else:
            self.N = _mobility_from_state(st, None)
        self._N_stats = self._stats(self.N)
        lagging = "lag_C" in st
        self.n = int(st["lag_n"]) if lagging else self.N.shape[0] // 2
        self._N_at = np.array(st["N_at"], dtype=float)
        self._N_ids = np.array(st["N_ids"], dtype=np.int64) if "N_ids" in st else None
        self._ids = np.array(st["ids"], dtype=np.int64) if "ids" in st else self._N_ids
        self._N_step = None
        self.rebuilds = int(st.get("rebuilds", 0))
        self.extensions = int(st.get("extensions", 0))
        self.probes = int(st.get("probes", 0))
        self._spent = int(st.get("spent", 0))
        self._eager = bool(st.get("eager", False))
        if not lagging:
            self._take_stiffness(K, dt, "dense", labels)
            self._make_inverses(factored=st.get("factored"))
            return
        # the inverse kept across new stiffnesses (_lag_inverse): made again from N and
        # the C it was made with, the same numbers (then marked kept, not before:
        # _make_inverses would replace it with this C's)
        self._take_stiffness(K, dt, "dense", dense=False)
        self._inverses = {0: LaggedInverse(np.array(st["lag_C"], dtype=np.float64),
                                           self._mpi if self._nranks > 1 else None)}
        self._lagging = False
        self._make_inverses(factored=st.get("factored"))
        same = self._ids is None or np.array_equal(self._ids, self._N_ids)
        self._lagging, self._embed = True, None if same else self._embedding(self._ids)

    def _take_stiffness(self, K, dt, mode, labels="apart", Ks=None, dense=True):
        """K (a dense array or a CondensedStiffness; the object identifies it, see
        :meth:`stale`) as this object's stiffness in ``mode``: c = dt^2 / (hx hy), and the
        dense mode's C = c K, block-diagonal over the groups of markers ``labels`` (a
        group per marker, None: one; default: :meth:`_pieces_apart` at this step's
        markers), with a lagged inverse per group (made from N at first use).  ``Ks``: K
        as a CondensedStiffness where the caller made it already.  ``dense`` False: one
        group, C not formed (the inverse kept: :meth:`_lag_inverse`)."""
        g = self.grid
        self._Ks = _condensed(K) if Ks is None else Ks
        self.c = dt * dt / (g.hx * g.hy)
        self.mode, self._K_at = mode, K
        self._C_version += 1
        if dense:
            self._lagging, self._embed = False, None
        if mode != "dense" or not dense:
            self._groups = self._group_labels = None
            self.C = None
            return
        if isinstance(labels, str):
            labels = self._pieces_apart(self._Ks, self._X)
        with self._ph["ib marker space"]:
            self._dense_stiffness(labels)

    def _dense_stiffness(self, labels):
        """The dense C, by groups of markers ``labels``, and each group's (empty) lagged
        inverse."""
        self._group_labels, self._groups = labels, _group_index(labels)
        if self._groups is None:
            self.C = self.c * self._Ks.toarray()
            comm = self._mpi if self._nranks > 1 else None
            self._inverses = {0: LaggedInverse(self.C, comm)}
            return
        # each group's C, N and inverse held by one rank (its owner): contiguous runs
        # of groups along the channel, about as many markers a rank
        self._owner = _owners([len(i) for i in self._groups], self._nranks)
        self.C = self._by_groups(lambda k, i: self.c * self._Ks.block(i))
        self._inverses = {k: LaggedInverse(C) for k, C in self._blocks(self.C)}
