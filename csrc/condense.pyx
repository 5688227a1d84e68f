# cython: language_level=3
"""The condensed boundary force of the implicit coupling, F0 = F_b - S_bi S_ii^{-1} F_i,
in one C pass over the sparse LU factors of S_ii (clot_petsc.clot.stiffness).

Why Cython: the condensation runs every time step.  Done with scipy it is two fancy-
indexing gathers, SuperLU's solve (argument checks, a copy, the permutations) and a
sparse product, whose call overheads outweigh the arithmetic on a clot of a few hundred
interior unknowns (the thesis clot: 396, with 12,588 nonzeros in L and U).  Here the
factors are taken from scipy's SuperLU once per factorisation (:class:`CondensedForce`),
their diagonals split off, and each step runs the gather, both triangular solves, the
product with S_bi and the subtraction without leaving C.

SuperLU factorises Pr A Pc = L U (scipy.sparse.linalg.splu): A = Pr^T L U Pc^T, so
A x = b is  c[perm_r[i]] = b[i],  L w = c,  U y = w,  x[i] = y[perm_c[i]].
"""
import numpy as np
from libc.stdint cimport int32_t, int64_t


cdef class CondensedForce:
    """F0 = F_b - S_bi S_ii^{-1} F_i for bead forces F, with S_ii factorised by SuperLU.

    Parameters
    ----------
    lu : scipy.sparse.linalg.SuperLU
        The factorisation of S_ii (2 ni unknowns).
    Sbi : scipy.sparse matrix (2 nb, 2 ni)
    moving, interior : (nb,), (ni,) int
        The beads of the rows of S_bb and of S_ii (bead-major: bead k is rows 2k, 2k+1).

    A symmetric factorisation (diagonal pivots, perm_r = perm_c, U = D L^T to round-off:
    SuperLU's symmetric mode on a symmetric positive definite S_ii, as
    clot_petsc.clot.stiffness makes it) keeps only L and D, and the second solve runs on
    L^T: half the numbers read per solve (the factors come from memory every step: the
    flow's arrays have evicted them).  Any other factorisation keeps L and U.  Column
    indices are 32-bit.

    The interior equilibrium's chord predictor (clot_petsc.clot.equilibrium) uses the
    triangular solves alone (:meth:`subtract_solve`), with no boundary (nb = 0).
    """
    cdef int64_t[::1] Lp, Up, pr, pc, Sp, moving, interior
    cdef int32_t[::1] Li, Ui, Si
    cdef double[::1] Lx, Ux, Ld, Ud, Sx, c, y
    cdef Py_ssize_t n, nb, nbeads_min
    #: whether only L and D are kept (U = D L^T)
    cdef readonly bint symmetric

    def __init__(self, lu, Sbi, moving, interior):
        import scipy.sparse as sp
        self.n = lu.shape[0]
        mv = np.array(moving, dtype=np.int64)
        it = np.array(interior, dtype=np.int64)
        if np.any(mv < 0) or np.any(it < 0):
            raise ValueError("CondensedForce: negative bead index")
        self.moving, self.interior = mv, it
        self.nb = mv.shape[0]
        if self.n != 2 * self.interior.shape[0]:
            raise ValueError("CondensedForce: the factor must have 2 rows per interior bead")
        if Sbi is None and self.nb == 0:   # (the chord predictor: no boundary)
            S = sp.csr_matrix((0, self.n))
        else:
            S = sp.csr_matrix(Sbi)
        if S.shape != (2 * self.nb, self.n):
            raise ValueError(f"CondensedForce: S_bi must be (2 nb, 2 ni) = "
                             f"({2 * self.nb}, {self.n}), got {S.shape}")
        # (each access makes a new CSC matrix; SuperLU's have no duplicate entries; U's
        # columns are sorted for the comparison with L's rows, L's order is kept)
        L, U = lu.L, lu.U
        U.sort_indices()
        self.symmetric = _is_ldlt(lu, L, U)
        Lp, Li, Lx, Ld = _split_diagonal(L)
        Up, Ui, Ux, Ud = _split_diagonal(U)
        self.Lp, self.Li, self.Lx, self.Ld, self.Ud = Lp, Li.astype(np.int32), Lx, Ld, Ud
        self.pr = np.array(lu.perm_r, dtype=np.int64)
        self.pc = np.array(lu.perm_c, dtype=np.int64)
        if self.symmetric:
            self.Up, self.Ui, self.Ux = np.zeros(1, np.int64), np.zeros(0, np.int32), \
                np.zeros(0)
        else:
            self.Up, self.Ui, self.Ux = Up, Ui.astype(np.int32), Ux
        self.Sp = S.indptr.astype(np.int64)
        self.Si = S.indices.astype(np.int32)
        self.Sx = S.data.astype(np.float64)
        self.c = np.zeros(self.n)
        self.y = np.zeros(self.n)
        # every bead index the kernel reads: F must have more rows than the largest
        self.nbeads_min = 1 + max(int(np.max(mv, initial=-1)), int(np.max(it, initial=-1)))

    @property
    def stored(self):
        """Off-diagonal factor entries kept (read by every solve)."""
        return self.Lx.shape[0] + self.Ux.shape[0]

    def solve(self, b):
        """S_ii^{-1} b (2 ni,): the triangular solves alone."""
        cdef double[::1] bv = np.array(b, dtype=np.float64)
        if bv.shape[0] != self.n:
            raise ValueError("CondensedForce.solve: b must have 2 ni entries")
        out = np.empty(self.n)
        cdef double[::1] o = out
        cdef Py_ssize_t i
        with nogil:
            for i in range(self.n):
                self.c[self.pr[i]] = bv[i]
            self._triangular()
            for i in range(self.n):
                o[i] = self.y[self.pc[i]]
        return out

    def subtract_solve(self, const double[::1] b, double[::1] x):
        """x -= S_ii^{-1} b in place (2 ni,): the equilibrium's chord step."""
        cdef Py_ssize_t i
        if b.shape[0] != self.n or x.shape[0] != self.n:
            raise ValueError("CondensedForce.subtract_solve: b and x must have 2 ni entries")
        with nogil:
            for i in range(self.n):
                self.c[self.pr[i]] = b[i]
            self._triangular()
            for i in range(self.n):
                x[i] -= self.y[self.pc[i]]

    cdef void _triangular(self) noexcept nogil:
        """y = U^{-1} L^{-1} c (c is overwritten with w = L^{-1} c)."""
        cdef Py_ssize_t j, p, n = self.n
        cdef double wj
        for j in range(n):                      # L w = c, column by column
            wj = self.c[j] / self.Ld[j]
            self.c[j] = wj
            for p in range(self.Lp[j], self.Lp[j + 1]):
                self.c[self.Li[p]] -= self.Lx[p] * wj
        if self.symmetric:                      # D L^T y = w: column j of L is row j
            for j in range(n - 1, -1, -1):      # of L^T, its rows below j are done
                wj = self.c[j] / self.Ud[j]
                for p in range(self.Lp[j], self.Lp[j + 1]):
                    wj -= self.Lx[p] * self.y[self.Li[p]]
                self.y[j] = wj
            return
        for j in range(n):
            self.y[j] = self.c[j]
        for j in range(n - 1, -1, -1):          # U y = w, last column first
            wj = self.y[j] / self.Ud[j]
            self.y[j] = wj
            for p in range(self.Up[j], self.Up[j + 1]):
                self.y[self.Ui[p]] -= self.Ux[p] * wj

    def boundary_force(self, const double[:, ::1] F, double[:, ::1] out):
        """out (nb, 2) = F[moving] - (S_bi S_ii^{-1} F[interior]) (bead-major)."""
        cdef Py_ssize_t i, k, q, p, r
        cdef double s
        if F.shape[1] != 2 or F.shape[0] < self.nbeads_min:
            raise ValueError(f"CondensedForce: F must be (n, 2) with n >= {self.nbeads_min}")
        if out.shape[0] != self.nb or out.shape[1] != 2:
            raise ValueError(f"CondensedForce: out must be ({self.nb}, 2)")
        with nogil:
            for q in range(self.interior.shape[0]):       # c = Pr F_i
                self.c[self.pr[2 * q]] = F[self.interior[q], 0]
                self.c[self.pr[2 * q + 1]] = F[self.interior[q], 1]
            self._triangular()
            for k in range(self.nb):                      # out = F_b - S_bi x
                for r in range(2):
                    s = 0.0
                    for p in range(self.Sp[2 * k + r], self.Sp[2 * k + r + 1]):
                        s = s + self.Sx[p] * self.y[self.pc[self.Si[p]]]
                    out[k, r] = F[self.moving[k], r] - s


def _is_ldlt(lu, L, U):
    """Whether SuperLU's factors (CSC L, U; U's indices sorted) are a symmetric L D L^T: the same
    row and column permutation, unit L, and U = D L^T to round-off, entry by entry on
    the same pattern: column j of U is row j of L times D (on the arrays: this runs at
    every refactorisation of the chord predictor)."""
    if not (np.array_equal(lu.perm_r, lu.perm_c) and L.nnz == U.nnz):
        return False
    D = U.diagonal()
    if not (np.all(L.diagonal() == 1.0) and np.all(D != 0.0)):
        return False
    Lr = L.tocsr()                    # (its rows, sorted: as U's columns)
    if not (np.array_equal(Lr.indptr, U.indptr) and np.array_equal(Lr.indices, U.indices)):
        return False
    scale = float(np.abs(U.data).max()) if U.nnz else 0.0
    return bool(np.abs(U.data - D[U.indices] * Lr.data).max() <= 1e-12 * scale) \
        if U.nnz else True


def _split_diagonal(M):
    """CSC arrays of M (CSC, no duplicates) without its diagonal, and the diagonal;
    ValueError if a diagonal entry is missing or zero (a triangular factor always has
    it).  (On the arrays directly: the columns keep their order, which is all the
    triangular solves need.)"""
    n = M.shape[0]
    col = np.repeat(np.arange(n), np.diff(M.indptr))
    on = M.indices == col
    d = np.zeros(n)
    d[col[on]] = M.data[on]
    if np.count_nonzero(on) != n or not np.all(d != 0.0):
        raise ValueError("CondensedForce: a triangular factor lacks a nonzero diagonal entry")
    off = ~on
    indptr = np.concatenate([[0], np.cumsum(np.bincount(col[off], minlength=n))])
    return (indptr.astype(np.int64), M.indices[off].astype(np.int64),
            M.data[off].astype(np.float64), d)
