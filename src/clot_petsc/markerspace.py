"""Linear algebra in marker space, shared by the bodies and the immersed-boundary coupling.

A body's linearised stiffness as seen by its IB markers is a symmetric positive
semi-definite operator, K_eff = S_bb - S_bi S_ii^{-1} S_ib (the Schur complement of its
material stiffness over the beads that are not markers).  :class:`CondensedStiffness`
holds it in sparse pieces with a factorisation of S_ii (:class:`SparseFactor`); the
coupling (:mod:`clot_petsc.ib.implicit`) only ever applies it, forms it densely, or reads
its sparse blocks for a preconditioner, or forms its blocks by the body's pieces
(:meth:`CondensedStiffness.bead_components`, :meth:`CondensedStiffness.block`) into a
:class:`BlockDiagonal` operator, each block held by one rank.  Neither the bodies nor
the coupling depend on each other: both depend on this module.

Interior systems of ``PETSC_FACTOR_MIN`` unknowns or more are factorised by PETSc on
COMM_SELF (CHOLMOD's supernodal Cholesky where PETSc has it, else MUMPS, else PETSc's own
LU), smaller ones by SuperLU (scipy): the crossover and the package order were chosen by
measurement (docs/benchmarks/large.md).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Interior systems with at least this many unknowns are factorised by PETSc.
PETSC_FACTOR_MIN = 2000
#: Doubles of one block of right-hand sides when K_eff is formed densely (32 MiB).
DENSE_BLOCK_DOUBLES = 2 ** 22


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

    def block(self, idx):
        """The dense K_eff[idx, idx] (symmetrised) of the unknowns ``idx``, from their
        own columns alone (2 len(idx) interior solves): equal to ``toarray()[idx, idx]``
        and, where ``idx`` is a union of :meth:`bead_components`, the whole of K_eff's
        coupling of those unknowns."""
        idx = np.asarray(idx, dtype=np.int64)
        if self._dense is not None:
            return self._dense[np.ix_(idx, idx)]
        K = self.Sbb[idx][:, idx].toarray()
        if self.has_interior:
            Sib = self.Sib[:, idx]
            Sbi = self.Sbi[idx]
            ni = self.Sii.shape[0]
            step = max(1, min(len(idx), DENSE_BLOCK_DOUBLES // max(ni, 1)))
            for lo in range(0, len(idx), step):
                K[:, lo:lo + step] -= Sbi @ self.factor.solve(Sib[:, lo:lo + step].toarray())
        return 0.5 * (K + K.T)

    def bead_components(self):
        """(count, labels): the pieces of the body that K_eff couples, as a label per
        moving bead (the unknowns 2 k, 2 k + 1 are bead k): beads joined through S_bb,
        or through the interior (S_bi, S_ii), share a label; K_eff has no entry between
        beads of different labels."""
        from scipy.sparse.csgraph import connected_components
        nb = self.shape[0] // 2
        if self.has_interior:
            ni = self.Sii.shape[0] // 2
            S = sp.bmat([[self.Sbb, self.Sbi], [self.Sib, self.Sii]]).tocoo()
        else:
            ni, S = 0, self.Sbb.tocoo()
        keep = S.data != 0.0
        beads = sp.coo_matrix((np.ones(np.count_nonzero(keep)),
                               (S.row[keep] // 2, S.col[keep] // 2)),
                              shape=(nb + ni, nb + ni))
        _, labels = connected_components(beads, directed=False)
        # (numbered afresh over the moving beads only: an interior-only piece has none)
        used, labels = np.unique(labels[:nb], return_inverse=True)
        return len(used), labels


class BlockDiagonal:
    """A block-diagonal marker-space operator: ``blocks[k]`` acts on the unknowns
    ``index[k]`` (disjoint, together all of them), nothing couples two blocks.

    The lagged mobility and the stiffness of a body made of separate pieces far apart
    (several clots in a vessel, an embolus carried away) are kept so: their products
    and factorisations cost the sum over the pieces, not the whole set's size cubed.
    Across ranks each block has one owner (``owner[k]``), the only rank that holds and
    applies it; a product is made block by block by the owners and gathered
    (:meth:`assemble`), so every rank gets the same bits, which are those of one rank.

    Parameters
    ----------
    blocks : list
        Each a dense (m_k, m_k) array or any operator with ``@`` and ``toarray()``
        (e.g. :class:`clot_petsc.ib.mobility.FaceMobility`); None where another rank
        owns it.
    index : list of (m_k,) int arrays
    owner : list of int, optional
        The rank that owns each block (default: this one owns all).
    comm : mpi4py communicator, optional
        The ranks ``owner`` names.
    """

    def __init__(self, blocks, index, owner=None, comm=None):
        self.blocks = list(blocks)
        self.index = [np.asarray(i, dtype=np.int64) for i in index]
        n = sum(len(i) for i in self.index)
        self.shape = (n, n)
        self.comm = comm if comm is not None and comm.Get_size() > 1 else None
        rank = 0 if self.comm is None else self.comm.Get_rank()
        self.owner = [rank] * len(self.index) if owner is None else list(owner)
        self.mine = [k for k, r in enumerate(self.owner) if r == rank]
        if self.comm is not None:
            # the unknowns in the order of the gathered parts: the blocks of rank 0, of
            # rank 1, ...
            size = self.comm.Get_size()
            ranks = [[k for k, r in enumerate(self.owner) if r == q] for q in range(size)]
            self._order = np.concatenate([self.index[k] for q in ranks for k in q]
                                         or [np.zeros(0, dtype=np.int64)])
            self._counts = [sum(len(self.index[k]) for k in q) for q in ranks]

    def owned(self):
        """(k, index[k], blocks[k]) of this rank's blocks."""
        return [(k, self.index[k], self.blocks[k]) for k in self.mine]

    def assemble(self, parts, tail=()):
        """The marker-space array (n,) + ``tail`` whose rows ``index[k]`` are
        ``parts[k]``, given this rank's parts (a dict over its blocks), on every rank
        (collective where the blocks are owned by several ranks)."""
        out = np.empty(self.shape[:1] + tuple(tail))
        if self.comm is None:
            for k, x in parts.items():
                out[self.index[k]] = x
            return out
        from mpi4py import MPI
        width = int(np.prod(tail)) if tail else 1
        mine = (np.concatenate([np.asarray(parts[k], dtype=np.float64).reshape(-1)
                                for k in self.mine]) if self.mine else np.zeros(0))
        full = np.empty(self.shape[0] * width)
        counts = [c * width for c in self._counts]
        displs = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int).tolist()
        self.comm.Allgatherv(mine, [full, counts, displs, MPI.DOUBLE])
        out[self._order] = full.reshape((-1,) + tuple(tail))
        return out

    def __matmul__(self, w):
        w = np.asarray(w, dtype=np.float64)
        return self.assemble({k: B @ w[i] for k, i, B in self.owned()}, w.shape[1:])

    def toarray(self):
        """The whole matrix (every block must be here: one rank)."""
        A = np.zeros(self.shape)
        for B, i in zip(self.blocks, self.index):
            A[np.ix_(i, i)] = B if isinstance(B, np.ndarray) else B.toarray()
        return A

    def gathered(self, root=0):
        """Every block, on rank ``root`` (None elsewhere; collective)."""
        if self.comm is None:
            return list(self.blocks)
        mine = {k: self.blocks[k] for k in self.mine}
        got = self.comm.gather(mine, root=root)
        if self.comm.Get_rank() != root:
            return None
        out = [None] * len(self.index)
        for part in got:
            for k, B in part.items():
                out[k] = B
        return out
