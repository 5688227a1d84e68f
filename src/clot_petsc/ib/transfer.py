"""Force spreading and velocity interpolation between markers and the distributed grid.

Parallel design
---------------
Marker arrays are *replicated*: every rank holds identical copies of all positions and
forces.  Each marker has exactly one owner, the rank whose owned cell range contains the
cell of the marker (x in [xs hx, xe hx) and y in [ys hy, ye hy); markers left of / below
the domain belong to the first rank in that direction, right of / above it to the last).
A rank interpolates only its owned markers; spreading needs no owners:

* spreading: each rank adds every marker whose support reaches its owned faces to those
  faces, directly in the global vector (the markers are replicated, so no exchange is
  needed); each face sums its markers in marker order, so the result is the same on
  every rank count.  The first design, owned markers into the ghosted local arrays and
  ``localToGlobal`` with ``ADD_VALUES``, stays as :meth:`Transfer.spread_ghosted` (the
  reference in the tests): it cost two full-grid passes and a neighbour exchange a
  call, half of the clot's spreading time at 250x50 (measured ad hoc in session 5: 78
  against 43 us a step on one rank);
* interpolation reads the ghosted local velocities and an ``Allreduce(SUM)`` gives every
  rank every marker's velocity; with one owner per marker it adds zeros only, so the
  result is identical for every rank count.

The stencil width 3 of the DMDA covers the support of every kernel for owned markers, so
no marker needs more than one rank.

Default interpolation is ``'delta'``, the same kernel as spreading: interpolation is
then the adjoint of spreading, so the power the markers put into the fluid equals the
power the fluid does on them (Peskin 2002, section 6); the thesis's ``'bilinear'`` is
offered for comparison with its results.
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .. import _ib_transfer
from ..errors import SceneError
from ..grid.mac import STENCIL_WIDTH
from .kernels import MAX_SUPPORT, get_kernel

INTERPOLATIONS = ("delta", "bilinear")

if MAX_SUPPORT > STENCIL_WIDTH:  # pragma: no cover - guards a future wider kernel
    raise ImportError(f"kernel support {MAX_SUPPORT} exceeds the DMDA stencil width "
                      f"{STENCIL_WIDTH}; owned markers would not fit a rank's ghosts")


class Transfer:
    """Spread marker forces to, and interpolate velocities from, a :class:`MACGrid`.

    Parameters
    ----------
    grid : clot_petsc.grid.MACGrid
    kernel : str, optional
        Delta kernel for spreading (and for interpolation when ``interpolation`` is
        ``'delta'``); see :data:`clot_petsc.ib.kernels.KERNELS`.  Default ``'peskin4'``.
    interpolation : {'delta', 'bilinear'}, optional
        ``'delta'`` (default): the adjoint of spreading.  ``'bilinear'``: the thesis's
        interpolation from the four surrounding faces.

    Raises
    ------
    SceneError
        Unknown kernel or interpolation.

    Notes
    -----
    Force spread onto face points outside the physical domain (beyond a wall, the inflow
    face x = 0, or past the outflow) is dropped by PETSc, and force on the upper-wall
    dummy v row is zeroed: a marker within ``support`` cells of a wall loses that part
    of its force.  This is the usual near-wall behaviour of the IB method (the wall
    takes the load); total force is conserved only for markers farther from the walls.
    """

    def __init__(self, grid, kernel="peskin4", interpolation="delta"):
        self.grid = grid
        self.kernel = get_kernel(kernel)
        if interpolation not in INTERPOLATIONS:
            raise SceneError(f"unknown interpolation {interpolation!r}; allowed: "
                             + ", ".join(INTERPOLATIONS))
        self.interpolation = interpolation
        self._fu_loc = self._fv_loc = None   # ghosted work arrays of spread_ghosted
        self._mpi = grid.comm.tompi4py()
        self._spread_args = None   # spread's grid arguments (made at its first call)

    def __repr__(self):
        return (f"Transfer(kernel={self.kernel.name!r}, "
                f"interpolation={self.interpolation!r}, grid={self.grid!r})")

    # ------------------------------------------------------------------ ownership
    def owned_mask(self, X):
        """Boolean mask of the markers this rank owns.

        Parameters
        ----------
        X : (n, 2) array_like
            Marker positions (the replicated array, identical on every rank).

        Returns
        -------
        (n,) bool ndarray
            Every marker is owned by exactly one rank of ``grid.comm``.
        """
        X = _markers(X)
        g, o = self.grid, self.grid.owned
        # the cell index, clipped so that markers outside the channel have an owner too;
        # every rank evaluates the same expression, so there is one owner even at ties
        with np.errstate(invalid="ignore"):
            ix = np.clip(np.floor(X[:, 0] / g.hx), 0, g.nx - 1)
            iy = np.clip(np.floor(X[:, 1] / g.hy), 0, g.ny - 1)
        return (ix >= o.xs) & (ix < o.xe) & (iy >= o.ys) & (iy < o.ye)

    # ------------------------------------------------------------------ spreading
    def spread(self, X, F, fu_vec, fv_vec, add=False, scale=1.0):
        """Spread marker forces into face force densities (global vectors).

        Parameters
        ----------
        X, F : (n, 2) array_like
            Replicated marker positions and forces.
        fu_vec, fv_vec : PETSc.Vec
            Global vectors of the grid layout; overwritten with the force density on the
            u faces and on the v faces (dummy v row zero) ...
        add : bool
            ... or, if True, ``scale`` times the force density is added to them (the
            stepper's right-hand side: only the markers' supports are touched).
        scale : float

        Returns
        -------
        fu_vec, fv_vec : PETSc.Vec

        Raises
        ------
        ValueError
            A marker's support leaves the ghosted grid (raised on every rank alike,
            before any communication, because the check uses the replicated X).
        """
        X = _markers(X, check=False)
        F = _markers(F, "F", check=False)
        if F.shape != X.shape:
            raise ValueError(f"spread: F has shape {F.shape}, X has {X.shape}")
        if self._spread_args is None:   # (the grid's, fixed: made once)
            g, o = self.grid, self.grid.owned
            self._spread_args = (o.xs, o.xe - o.xs, o.ys, o.ye - o.ys, g.ny - 1, g.hx, g.hy,
                                 g.nx, g.ny, STENCIL_WIDTH)
        # the checks of _locate (and finite forces), then every rank adds all
        # (replicated) markers to the faces it owns: no ghosted arrays, no
        # localToGlobal, the same sums on every rank count (see the kernel)
        bad, k, which = _ib_transfer.spread_vecs(X, F, fu_vec, fv_vec, *self._spread_args,
                                                 self.kernel.kid, scale, add)
        if bad:
            if which == 3:
                raise ValueError("F has non-finite values (markers blew up?)")
            self._outside(X, bad, k, which, self.kernel.support)
        return fu_vec, fv_vec

    def spread_ghosted(self, X, F, fu_vec, fv_vec):
        """:meth:`spread` the way the issue first described it: each rank spreads the
        markers it owns into its ghosted local arrays, and ``localToGlobal`` with
        ``ADD_VALUES`` adds the parts that fall into neighbours' ghost layers.

        Kept as the reference for :meth:`spread` (tests: both agree to round-off on 1
        and 2 ranks); :meth:`spread` does without the ghosted arrays, which cost two
        full-grid passes and a neighbour exchange per call.
        """
        X = _markers(X, check=False)
        F = _markers(F, "F")
        if F.shape != X.shape:
            raise ValueError(f"spread: F has shape {F.shape}, X has {X.shape}")
        m = self._locate(X, self.kernel.support, self.kernel.npoints)
        g, gh = self.grid, self.grid.ghosted
        if self._fu_loc is None:
            self._fu_loc, self._fv_loc = g.da.createLocalVec(), g.da.createLocalVec()
        self._fu_loc.set(0.0)
        self._fv_loc.set(0.0)
        FU = self._fu_loc.getArray().reshape(gh.shape)
        FV = self._fv_loc.getArray().reshape(gh.shape)
        _ib_transfer.spread(X[m], F[m], FU, FV, gh.xs, gh.ys, g.hx, g.hy, self.kernel.kid)
        add = PETSc.InsertMode.ADD_VALUES
        for loc, vec in ((self._fu_loc, fu_vec), (self._fv_loc, fv_vec)):
            vec.set(0.0)
            g.da.localToGlobal(loc, vec, addv=add)  # drops points outside the domain
        g.zero_dummy_v(fv_vec)
        return fu_vec, fv_vec

    # ------------------------------------------------------------------ interpolation
    def interpolate(self, UL, VL, X):
        """Velocities at all markers, on every rank.

        Parameters
        ----------
        UL, VL : (gy, gx) array_like
            Ghosted local ``[j, i]`` arrays of u and v (shape ``grid.ghosted.shape``)
            with all ghost values (neighbour ranks and boundary conditions) filled.
            They must be two distinct buffers (``grid.local_array`` reuses one buffer
            unless given ``out``).
        X : (n, 2) array_like
            Replicated marker positions.

        Returns
        -------
        (n, 2) ndarray
            Marker velocities, identical on every rank (collective over ``grid.comm``).
        """
        X = _markers(X, check=False)
        shape = self.grid.ghosted.shape
        UL = np.ascontiguousarray(UL, dtype=np.float64)
        VL = np.ascontiguousarray(VL, dtype=np.float64)
        if UL.shape != shape or VL.shape != shape:
            raise ValueError(f"interpolate: UL {UL.shape} and VL {VL.shape} must both be "
                             f"the ghosted shape {shape}")
        if self.interpolation == "delta":
            m = self._locate(X, self.kernel.support, self.kernel.npoints)
        else:
            m = self._locate(X, 1.0, 2)
        g, gh = self.grid, self.grid.ghosted
        Xm = X[m]
        om = np.empty_like(Xm)
        if self.interpolation == "delta":
            _ib_transfer.interpolate(UL, VL, Xm, om, gh.xs, gh.ys, g.hx, g.hy,
                                     self.kernel.kid)
        else:
            _ib_transfer.interpolate_bilinear(UL, VL, Xm, om, gh.xs, gh.ys, g.hx, g.hy)
        out = np.zeros_like(X)
        out[m] = om
        if self._mpi.Get_size() > 1:
            self._mpi.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    # ------------------------------------------------------------------ checks
    def _locate(self, X, half, npts):
        """The owned-marker mask, after checking every support (one C pass).

        Same arithmetic as :meth:`_check_inside` and :meth:`owned_mask` (the reference
        versions, kept for the tests), done by ``_ib_transfer.locate``.
        """
        g, o = self.grid, self.grid.owned
        m = np.empty(len(X), dtype=np.uint8)
        bad, k, which = _ib_transfer.locate(X, g.hx, g.hy, g.nx, g.ny, STENCIL_WIDTH, half,
                                            npts, o.xs, o.xe, o.ys, o.ye, m)
        if bad:
            self._outside(X, bad, k, which, half)
        return m.view(bool)

    @staticmethod
    def _outside(X, bad, k, which, half):
        """Raise the ValueError for ``bad`` markers failing the check, the first k."""
        if which == 2:
            raise ValueError("X has non-finite values (markers blew up?)")
        raise ValueError(
            f"{bad} marker(s) too close to or beyond the grid edge in "
            f"{'xy'[which]} for a support of {half} cells, first: marker {k} at "
            f"({X[k, 0]!r}, {X[k, 1]!r})")

    def _check_inside(self, X, half, npts):
        """Raise ValueError if a marker's support leaves the ghosted global index range.

        Uses the same index arithmetic as the C kernels, on the replicated X, so every
        rank raises together (a raise on one rank alone would hang the others in the
        next collective).  Owned markers inside this range fit their owner's ghosts.
        """
        g, w = self.grid, STENCIL_WIDTH
        for col, h, n, name in ((0, g.hx, g.nx, "x"), (1, g.hy, g.ny, "y")):
            for shift in (1.0, 0.5):  # u and v faces are shifted by 1 or 1/2 cells
                lo = np.floor(X[:, col] / h - shift - half) + 1
                bad = np.flatnonzero((lo < -w) | (lo + (npts - 1) > n - 1 + w))
                if bad.size:
                    k = bad[0]
                    raise ValueError(
                        f"{bad.size} marker(s) too close to or beyond the grid edge in "
                        f"{name} for a support of {half} cells, first: marker {k} at "
                        f"({X[k, 0]!r}, {X[k, 1]!r})")


def _markers(A, name="X", check=True):
    """A C-contiguous float64 (n, 2) copy-if-needed of a marker array; finite values.

    ``check=False`` leaves the finiteness test to :meth:`Transfer._locate`.
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {A.shape}")
    if check and not np.isfinite(A).all():
        raise ValueError(f"{name} has non-finite values (markers blew up?)")
    return A
