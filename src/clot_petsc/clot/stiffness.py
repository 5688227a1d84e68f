"""Linearised response of the bead network, as seen by its boundary beads.

The fluid moves the BOUNDARY beads; ANCHOR beads are held by the wall; INTERIOR beads are
massless and stay in equilibrium.  Over one step the boundary beads move by
Delta_b = dt U_b.  Linearising the bead forces about the current state (stiffness
``S = -dF/dX``) and letting the interior follow in equilibrium gives the force on the
boundary beads at the end of the step

    F_b(X + Delta) = F0 - K_eff Delta_b,
    F0    = F_b - S_bi S_ii^{-1} F_i,
    K_eff = S_bb - S_bi S_ii^{-1} S_ib        (Schur complement over the interior).

Only the *material* stiffness (kappa + eta/dt) e e^T of each bond is used: it is positive
semi-definite, so the implicit coupling built on it (see :mod:`clot_petsc.ib.implicit`)
can only remove energy from the fluid; the geometric (tension) part is left to the
explicit force F0.

Cost with many beads
--------------------
K_eff is held as a :class:`CondensedStiffness`: the sparse blocks of S and a sparse
factorisation of S_ii.  Applying it costs one interior solve; the dense (2 nb, 2 nb)
matrix (what the dense implicit solve needs) is formed only on request, by interior
solves in blocks of columns, so memory stays O(interior beads x block) instead of
O(interior beads x boundary beads).  Interior systems of ``PETSC_FACTOR_MIN`` unknowns
or more are factorised by PETSc on COMM_SELF (CHOLMOD's supernodal Cholesky where PETSc
has it, else MUMPS, else PETSc's own LU): on a 1e5-bead clot CHOLMOD factorises in
1.9 s and solves in 50 ms where SuperLU (scipy) takes 15 s and 165 ms; at 1e4 beads
4 ms against 8-11 ms a solve.  The thesis clot (~500 unknowns) stays with SuperLU.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import _condense
from .network import INTERIOR

#: Interior systems with at least this many unknowns are factorised by PETSc (see above).
PETSC_FACTOR_MIN = 2000
#: Doubles of one block of right-hand sides when K_eff is formed densely (32 MiB).
DENSE_BLOCK_DOUBLES = 2 ** 22


def material_stiffness(net, X, kmat, active_bonds):
    """Sparse (2n, 2n) stiffness sum over bonds of kmat e e^T (bead-major x, y ordering)."""
    b = net.bonds[active_bonds]
    k = np.broadcast_to(kmat, (len(net.bonds),))[active_bonds]
    r = X[b[:, 1]] - X[b[:, 0]]
    e = r / np.linalg.norm(r, axis=1)[:, None]
    blk = k[:, None, None] * e[:, :, None] * e[:, None, :]          # (m, 2, 2)
    i, j = b[:, 0], b[:, 1]
    rows, cols, vals = [], [], []
    for a in range(2):
        for c in range(2):
            v = blk[:, a, c]
            # +B on the diagonal blocks (i,i), (j,j); -B off the diagonal (i,j), (j,i)
            rows += [2 * i + a, 2 * j + a, 2 * i + a, 2 * j + a]
            cols += [2 * i + c, 2 * j + c, 2 * j + c, 2 * i + c]
            vals += [v, v, -v, -v]
    n2 = 2 * net.n_beads
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n2, n2))


def spd_splu(A):
    """SuperLU's factorisation of a symmetric positive definite A, as L D L^T.

    The minimum-degree ordering of A^T + A left 16 % fewer nonzeros in L and U than the
    default COLAMD on the thesis clot's interior (12,588 against 14,984), and the
    factors are read every time step; symmetric mode with diagonal pivots (no pivoting
    is needed for a positive definite matrix) keeps the permutation symmetric, so that
    U = D L^T and clot_petsc._condense keeps L alone.  Raises RuntimeError (SuperLU's)
    on an exactly singular A.
    """
    return spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                     options=dict(SymmetricMode=True))


class SparseFactor:
    """A factorised sparse matrix on one process: ``solve(b)`` for b of shape (n,) or (n, k).

    Small systems use scipy's SuperLU; from ``petsc_min`` unknowns on, PETSc on
    COMM_SELF with the first factorisation package it has, in the order of ``packages``
    (``(kind, solver)`` pairs; ``kind`` is ``'cholesky'`` or ``'lu'``).  A package that
    fails (not built in, or a zero pivot) is skipped.  Every rank factorises the same
    replicated matrix the same way, so solutions agree on every rank.
    """

    SPD = (("cholesky", "cholmod"), ("lu", "mumps"), ("lu", "petsc"))
    GENERAL = (("lu", "mumps"), ("lu", "superlu"), ("lu", "petsc"))

    def __init__(self, A, packages=GENERAL, petsc_min=PETSC_FACTOR_MIN):
        A = sp.csr_matrix(A)
        self.n = A.shape[0]
        self.ksp = None
        self.package = "superlu (scipy)"
        if self.n >= petsc_min:
            self._petsc(A, packages)
        if self.ksp is None:
            self.lu = (spd_splu(A) if packages is self.SPD
                       else spla.splu(A.tocsc(), permc_spec="COLAMD"))

    def _petsc(self, A, packages):
        from petsc4py import PETSc
        A = A.copy()
        A.sort_indices()
        for kind, solver in packages:
            M = PETSc.Mat().createAIJ(
                A.shape, csr=(A.indptr.astype(PETSc.IntType), A.indices.astype(PETSc.IntType),
                              A.data), comm=PETSc.COMM_SELF)
            ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
            ksp.setOperators(M)
            ksp.setType(PETSc.KSP.Type.PREONLY)
            pc = ksp.getPC()
            pc.setType(kind)
            if kind == "lu" and solver == "petsc":
                pc.setFactorOrdering("nd")
            try:
                pc.setFactorSolverType(solver)
                ksp.setUp()
                x, b = M.createVecs()
                b.set(1.0)
                ksp.solve(b, x)
                ok = ksp.getConvergedReason() > 0 and np.isfinite(x.norm())
            except Exception:   # package not built in, or the factorisation failed
                ok = False
            if ok:
                self.ksp, self.M, self._x, self._b = ksp, M, x, b
                self.package = f"{solver} ({kind})"
                return
            ksp.destroy()
            M.destroy()

    def solve(self, b):
        b = np.asarray(b, dtype=np.float64)
        if self.ksp is None:
            return self.lu.solve(b)
        if b.ndim == 1:
            self._b.setArray(b)
            self.ksp.solve(self._b, self._x)
            return self._x.getArray().copy()
        from petsc4py import PETSc
        B = PETSc.Mat().createDense(b.shape, array=np.asfortranarray(b), comm=PETSc.COMM_SELF)
        X = PETSc.Mat().createDense(b.shape, comm=PETSc.COMM_SELF)
        X.setUp()
        self.ksp.getPC().getFactorMatrix().matSolve(B, X)
        out = X.getDenseArray().copy()
        B.destroy()
        X.destroy()
        return out


class CondensedStiffness:
    """K_eff = S_bb - S_bi S_ii^{-1} S_ib of the moving beads, held in sparse pieces.

    ``K @ u`` costs one interior solve; :meth:`toarray` forms (and keeps) the dense matrix.
    The sparse blocks are what the Krylov mode of :class:`clot_petsc.ib.implicit.ImplicitForce`
    builds its preconditioner from.

    Parameters
    ----------
    Sbb : (2 nb, 2 nb) sparse
    Sbi : (2 nb, 2 ni) sparse, optional
    Sii : (2 ni, 2 ni) sparse, optional
        Regularised (isolated interior unknowns carry a unit diagonal).
    factor : SparseFactor, optional
        Of ``Sii``; made here if not given.
    dense : (2 nb, 2 nb) ndarray, optional
        The matrix itself, if it is already known (no interior: ``Sbb``).
    """

    def __init__(self, Sbb, Sbi=None, Sii=None, factor=None, dense=None):
        self.Sbb = sp.csr_matrix(Sbb)
        self.shape = self.Sbb.shape
        self.has_interior = Sii is not None and Sii.shape[0] > 0
        if self.has_interior:
            self.Sbi = sp.csr_matrix(Sbi)
            self.Sib = self.Sbi.T.tocsr()
            self.Sii = sp.csr_matrix(Sii)
            self.factor = factor if factor is not None else SparseFactor(Sii, SparseFactor.SPD)
        self._dense = dense

    @classmethod
    def from_dense(cls, K):
        """A stiffness given as a dense matrix (no interior), e.g. an obstacle's tethers."""
        K = np.asarray(K, dtype=np.float64)
        return cls(sp.csr_matrix(K), dense=K)

    def interior_response(self, u):
        """W = -S_ii^{-1} S_ib u: the interior's displacement for boundary displacement u."""
        return -self.factor.solve(self.Sib @ u)

    def __matmul__(self, u):
        u = np.asarray(u, dtype=np.float64)
        if self._dense is not None:
            return self._dense @ u
        out = self.Sbb @ u
        if self.has_interior:
            out = out + self.Sbi @ self.interior_response(u)
        return out

    def toarray(self):
        """The dense K_eff (symmetrised), formed on the first call by blocked solves."""
        if self._dense is None:
            K = self.Sbb.toarray()
            if self.has_interior:
                ni = self.Sii.shape[0]
                step = max(1, min(self.shape[1], DENSE_BLOCK_DOUBLES // max(ni, 1)))
                for lo in range(0, self.shape[1], step):
                    cols = self.Sib[:, lo:lo + step].toarray()
                    K[:, lo:lo + step] -= self.Sbi @ self.factor.solve(cols)
            self._dense = 0.5 * (K + K.T)
        return self._dense

    @property
    def dense_known(self):
        return self._dense is not None


class BoundaryResponse:
    """(F0, K_eff) of the moving beads, with the expensive condensation cached.

    The condensation needs a sparse factorisation of the interior stiffness.  The
    stiffness depends only on the bond directions and the set of alive bonds, which
    change slowly, so it is rebuilt only when :meth:`update` is told to (topology
    changed, or markers moved enough to rebuild the mobility as well); in between, F0
    reuses the factorisation with the current forces.  A lagged K_eff stays symmetric
    positive semi-definite, so the coupling stays stable; F0 is always the current force,
    condensed with the lagged interior response.

    ``K`` is a :class:`CondensedStiffness` (``K @ u``, ``K.toarray()``), a new object on
    every update (the implicit force tells a rebuilt K from a lagged one by identity).
    """

    def __init__(self, net, kmat):
        self.net, self.kmat = net, kmat
        self.K = None
        self._fast = None
        self.builds = 0

    def update(self, X, active_bonds, moving):
        """Rebuild S, its interior factorisation and K_eff at positions X."""
        net = self.net
        S = material_stiffness(net, X, self.kmat, active_bonds)
        interior = np.flatnonzero(net.kind == INTERIOR)
        bi = np.stack([2 * moving, 2 * moving + 1], axis=1).ravel()
        ii = np.stack([2 * interior, 2 * interior + 1], axis=1).ravel()
        Sb = S[bi]
        Sbb = Sb[:, bi]
        self.moving, self.interior = moving.copy(), interior
        self.lu = None
        if ii.size:
            Sii = S[ii][:, ii]
            # interior beads cut off from every bond have a zero row: they do not respond
            diag = Sii.diagonal()
            Sii = (Sii + sp.diags(np.where(diag > 0, 0.0, 1.0))).tocsr()
            self.K = CondensedStiffness(Sbb, Sb[:, ii], Sii)
            self.lu = self.K.factor
            self.SibT = self.K.Sbi
            # SuperLU's factors (small interiors): the whole condensation in one C pass
            self._fast = (None if self.lu.ksp is not None else
                          _condense.CondensedForce(self.lu.lu, self.SibT, moving, interior))
        else:
            self.K = CondensedStiffness(Sbb)
            self._fast = None
        self.builds += 1
        return self.K

    def force(self, F, out=None):
        """F0 = F_b - S_bi S_ii^{-1} F_i for bead forces F (n, 2); into ``out`` (nb, 2)
        if given (the small-interior C path)."""
        if self._fast is not None:
            if out is None or out.shape != (len(self.moving), 2):
                out = np.empty((len(self.moving), 2))
            self._fast.boundary_force(np.ascontiguousarray(F, dtype=np.float64), out)
            return out
        Fb = F[self.moving].ravel()
        if self.lu is not None:
            Fb -= self.SibT @ self.lu.solve(F[self.interior].ravel())
        return Fb.reshape(-1, 2)


def boundary_response(net, X, F, kmat, active_bonds, moving):
    """(F0, K_eff) for the moving beads, computed afresh (see :class:`BoundaryResponse`).

    Parameters
    ----------
    net : Network
    X, F : (n, 2)
        Current positions and bond forces on every bead.
    kmat : float or (m,) float
        Material stiffness kappa + eta/dt of each bond.
    active_bonds : (m,) bool
        Bonds that carry force.
    moving : (nb,) int
        Beads that move with the fluid.

    Returns
    -------
    F0 : (nb, 2)
    K_eff : (2 nb, 2 nb) dense, bead-major (x0, y0, x1, y1, ...)
    """
    r = BoundaryResponse(net, kmat)
    K = r.update(X, active_bonds, moving)
    return r.force(F), K.toarray()
