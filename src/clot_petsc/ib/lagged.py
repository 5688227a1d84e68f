"""The dense marker solve's lagged inverse (I + N C)^{-1} of one group of markers.

The implicit coupling's dense mode (:mod:`.implicit`) preconditions every GMRES
direction with the inverse of I + N C made at markers of some steps before (N their
projected mobility, C = dt^2 K / (hx hy) the body's condensed stiffness).  One
:class:`LaggedInverse` holds that inverse for one group of markers -- the whole body, or
one of its pieces far enough from the others that N does not couple them -- in the form
that is cheapest for its size and for the form of N:

``maps``
    CA = C (I + N C)^{-1}, symmetric, packed with N (their upper triangles,
    ``clot_petsc._linalg.SymmetricMap``): a direction is two packed products.  Few
    markers (below ``SPLIT_FROM``).
``CA``
    The same dense CA, its product split by rows across the ranks and gathered.
``cholesky``
    The Cholesky factor of C^{-1} + N, where C is positive definite enough (a piece held
    by its anchors): C d = (C^{-1} + N)^{-1} r, d = r - N C d -- a factorisation and no
    dense product N C at a rebuild (C^{-1} is made once a C).
``lu``
    The LU factors of I + N C, where C is singular (a free piece's rigid modes).
``faces``
    N kept in its faces, N = J_S P_S J_S^T (:class:`.mobility.FaceMobility`): by
    Woodbury's identity (I + N C)^{-1} r = r - J_S P_S (I + J_S^T C J_S P_S)^{-1} J_S^T C r,
    an LU factorisation in the |S| faces; a direction is one product with C.

All forms are the same preconditioner in exact arithmetic (tests/test_mobility.py).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la
from scipy.linalg import lapack
from mpi4py import MPI

from .. import _linalg
from .mobility import FaceMobility

#: below this many markers CA and N are kept packed and applied on every rank; from here
#: on the product with CA is split by rows across ranks
SPLIT_FROM = 256
#: the Cholesky form C^{-1} + N is taken where C's condition (estimated from its
#: Cholesky factor's diagonal) is at most 1 / this
CHOLESKY_MIN_RCOND = 1e-10
FORMS = ("maps", "CA", "cholesky", "lu", "faces")


class LaggedInverse:
    """(I + N C)^{-1} of one group of markers, for one stiffness C.

    Parameters
    ----------
    C : (m, m) float64
        The group's C (symmetric positive semi-definite), kept by reference: a new
        stiffness is a new LaggedInverse.
    comm : mpi4py communicator, optional
        Whose ranks share the ``CA`` form's product (all ranks hold the same numbers).

    Attributes
    ----------
    form : str or None
        One of ``FORMS``, once :meth:`make` was called.
    """

    def __init__(self, C, comm=None):
        self.C = C
        self.m = C.shape[0]
        self._comm = comm
        self._Cinv = None
        self._Cinv_made = False
        self.form = None
        self._parts = None

    def make(self, N, factored):
        """The inverse for the lagged mobility N ((m, m) array or FaceMobility): as
        factors (``cholesky`` or ``lu``) where ``factored``, else as CA; always in the
        faces where N is kept in its faces."""
        if isinstance(N, FaceMobility):
            self._faces(N)
        elif factored:
            self._factorise(N)
        else:
            self._ca(N)
        self.N = N

    # ------------------------------------------------------------------ the forms
    def _ca(self, N):
        A = np.eye(self.m) + N @ self.C
        CA = np.ascontiguousarray(la.solve(A.T, self.C.T).T)
        if self.m // 2 < SPLIT_FROM:    # (m = 2 n: the markers' components)
            # CA = C (I + N C)^{-1} = (I + C N)^{-1} C is symmetric (C and N are), so its
            # upper triangle suffices: half the bytes read a step (symmetrised here, CA
            # is symmetric to round-off); N likewise
            self.form = "maps"
            self._parts = (_linalg.SymmetricMap(0.5 * (CA + CA.T)), _linalg.SymmetricMap(N))
        else:
            self.form = "CA"
            self._parts = (CA, self._row_split())

    def _row_split(self):
        """(first row, end row, counts, displacements) of this rank's rows of CA."""
        comm = self._comm
        P = 1 if comm is None else comm.Get_size()
        if P == 1:
            return None
        counts = [self.m // P + (1 if q < self.m % P else 0) for q in range(P)]
        starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
        r = comm.Get_rank()
        return starts[r], starts[r + 1], counts, starts[:-1].tolist()

    def _cinv(self):
        """C^{-1} from C's Cholesky factor (LAPACK potrf, potri: m^3 flops in all), or
        None where C is not positive definite enough: a C near singular -- free pieces'
        rigid modes -- would swamp N in C^{-1} + N.  Made once a C."""
        if not self._Cinv_made:
            self._Cinv_made = True
            L, info = lapack.dpotrf(self.C, lower=1)
            dg = np.abs(np.diag(L))
            if info == 0 and (dg.min() / dg.max()) ** 2 >= CHOLESKY_MIN_RCOND:
                Ci, info = lapack.dpotri(L, lower=1)
                if info == 0:
                    Ci = np.tril(Ci)
                    self._Cinv = Ci + np.tril(Ci, -1).T
        return self._Cinv

    def _factorise(self, N):
        Cinv = self._cinv()
        if Cinv is not None:
            try:
                self._parts = la.cho_factor(Cinv + N, check_finite=False)
                self.form = "cholesky"
                return
            except la.LinAlgError:
                pass
        self._parts = la.lu_factor(np.eye(self.m) + N @ self.C, overwrite_a=True,
                                   check_finite=False)
        self.form = "lu"

    def _faces(self, N):
        JS, PS = N.JS, N.PS
        JtC = np.ascontiguousarray(JS.T @ self.C)          # (C symmetric: (C J_S)^T)
        G = np.asarray(JS.T @ JtC.T)
        A = np.eye(len(PS)) + G @ PS
        self._parts = (JtC, la.lu_factor(A, overwrite_a=True, check_finite=False))
        self.form = "faces"

    # ------------------------------------------------------------------ a direction
    def step(self, r):
        """(d, C d) with d = (I + N C)^{-1} r."""
        form, parts, N = self.form, self._parts, self.N
        if form == "faces":
            JtC, lu = parts
            Cr = np.empty(self.m)
            _linalg.matvec(self.C, r, Cr)
            Py = N.PS @ la.lu_solve(lu, N.JS.T @ Cr, check_finite=False)
            return r - N.JS @ Py, Cr - JtC.T @ Py
        if form == "cholesky":
            Cd = la.cho_solve(parts, r, check_finite=False)
            return r - N @ Cd, Cd
        if form == "lu":
            d = la.lu_solve(parts, r, check_finite=False)
            return d, self.C @ d
        Cd, Nd = np.empty(self.m), np.empty(self.m)
        if form == "maps":
            parts[0].apply(r, Cd)
            parts[1].apply(Cd, Nd)
        else:
            self._apply_CA(r, Cd)
            _linalg.matvec(N, Cd, Nd)
        return r - Nd, Cd

    def solve(self, r):
        """d = (I + N C)^{-1} r alone, for a caller that multiplies by another C (the
        inverse lagged in its stiffness as well: :mod:`.implicit`)."""
        if self.form == "lu":      # (the one form whose C d is not a by-product)
            return la.lu_solve(self._parts, r, check_finite=False)
        return self.step(r)[0]

    def _apply_CA(self, z, out):
        """out = CA z: on one rank the whole product; on several each rank multiplies
        its block of rows and the blocks are gathered (the product is m^2 flops that
        would otherwise be repeated on every rank; the result does not depend on the
        number of ranks beyond round-off)."""
        CA, split = self._parts
        if split is None:
            _linalg.matvec(CA, z, out)
            return
        a, b, counts, displs = split
        part = np.empty(b - a)
        _linalg.matvec(CA[a:b], z, part)     # (a block of rows of a C array)
        self._comm.Allgatherv(part, [out, counts, displs, MPI.DOUBLE])
