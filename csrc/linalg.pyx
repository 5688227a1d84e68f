# cython: language_level=3
"""Dense matrix-vector products for the small dense maps of the marker space.

Why by hand: the implicit coupling multiplies a (4 n, 2 n) dense matrix (n markers: a
few hundred rows) by a vector every time step.  Where numpy calls the reference BLAS,
its dgemv keeps one dependent chain of additions per row, which leaves the
floating-point units mostly idle on a map this small; four rows at a time, each its own
chain, keep them busy.  Each row's sum runs in column order, like the reference dgemv,
so the result is the same to round-off (not bit for bit: the compiler may contract
a * b + c into one fused operation).
"""
from libc.math cimport fabs

import numpy as np


def matvec(const double[:, ::1] A, const double[::1] x, double[::1] y):
    """y = A x for a C-ordered A (m, n), x (n,), y (m,)."""
    cdef Py_ssize_t m = A.shape[0], n = A.shape[1], i, j
    cdef double s0, s1, s2, s3, xj
    if x.shape[0] != n or y.shape[0] != m:
        raise ValueError(f"matvec: A is ({m}, {n}), x has {x.shape[0]} and y "
                         f"{y.shape[0]} entries")
    with nogil:
        i = 0
        while i + 4 <= m:
            s0 = s1 = s2 = s3 = 0.0
            for j in range(n):
                xj = x[j]
                s0 = s0 + A[i, j] * xj
                s1 = s1 + A[i + 1, j] * xj
                s2 = s2 + A[i + 2, j] * xj
                s3 = s3 + A[i + 3, j] * xj
            y[i], y[i + 1], y[i + 2], y[i + 3] = s0, s1, s2, s3
            i += 4
        while i < m:
            s0 = 0.0
            for j in range(n):
                s0 = s0 + A[i, j] * x[j]
            y[i] = s0
            i += 1


# ------------------------------------------------------------ symmetric, packed
cdef class SymmetricMap:
    """y = A x for a symmetric (n, n) A stored as its upper triangle, packed in panels.

    Why: the implicit coupling's marker-space map is read from memory every step (the
    flow's arrays have evicted it from the caches), and the product's time is the time
    to read it; by symmetry half the numbers suffice.

    Layout: rows in panels of four (n padded to a multiple of 4 with zeros); panel p
    stores, for each column j from 4p on, the four entries A[4p:4p+4, j] one after the
    other (its 4 x 4 diagonal block in full): about n^2 / 2 + 2 n numbers.  The product
    sums each panel's four rows along its columns (four independent chains, as
    :func:`matvec`) and, by symmetry, adds the same entries to y[j] for the columns
    right of the diagonal block: every stored entry is read once and used twice.

    Parameters
    ----------
    A : (n, n) float64
        Only its upper triangle is read.
    """
    cdef double[::1] P, xp, yp
    cdef readonly Py_ssize_t n
    cdef Py_ssize_t npad

    def __init__(self, const double[:, ::1] A):
        cdef Py_ssize_t n = A.shape[0], p, j, k, r0, q = 0
        if A.shape[1] != n:
            raise ValueError(f"SymmetricMap: A must be square, got ({n}, {A.shape[1]})")
        self.n, self.npad = n, 4 * ((n + 3) // 4)
        self.P = np.zeros(sum(4 * (self.npad - 4 * p) for p in range(self.npad // 4)))
        for p in range(self.npad // 4):
            r0 = 4 * p
            for j in range(r0, self.npad):
                for k in range(4):
                    if r0 + k < n and j < n:   # (lower part of the diagonal block: A[j, i])
                        self.P[q] = A[r0 + k, j] if r0 + k <= j else A[j, r0 + k]
                    q += 1
        self.xp, self.yp = np.zeros(self.npad), np.zeros(self.npad)

    @property
    def stored(self):
        """How many numbers the packed matrix holds."""
        return self.P.shape[0]

    def apply(self, const double[::1] x, double[::1] y):
        """y = A x (n,)."""
        cdef Py_ssize_t n = self.n, p, j, r0, base = 0
        cdef double s0, s1, s2, s3, x0, x1, x2, x3, xj, a0, a1, a2, a3
        cdef double[::1] xv = self.xp, yv = self.yp
        cdef const double[::1] P = self.P
        if x.shape[0] != n or y.shape[0] != n:
            raise ValueError(f"SymmetricMap.apply: x and y must have {n} entries")
        with nogil:
            xv[:n] = x
            yv[:] = 0.0
            for p in range(self.npad // 4):
                r0 = 4 * p
                x0, x1, x2, x3 = xv[r0], xv[r0 + 1], xv[r0 + 2], xv[r0 + 3]
                s0 = s1 = s2 = s3 = 0.0
                for j in range(r0, r0 + 4):            # the diagonal block, in full
                    xj = xv[j]
                    s0 = s0 + P[base] * xj
                    s1 = s1 + P[base + 1] * xj
                    s2 = s2 + P[base + 2] * xj
                    s3 = s3 + P[base + 3] * xj
                    base += 4
                for j in range(r0 + 4, self.npad):
                    a0, a1, a2, a3 = P[base], P[base + 1], P[base + 2], P[base + 3]
                    xj = xv[j]
                    s0 = s0 + a0 * xj
                    s1 = s1 + a1 * xj
                    s2 = s2 + a2 * xj
                    s3 = s3 + a3 * xj
                    yv[j] = yv[j] + (a0 * x0 + a1 * x1 + a2 * x2 + a3 * x3)
                    base += 4
                yv[r0] += s0
                yv[r0 + 1] += s1
                yv[r0 + 2] += s2
                yv[r0 + 3] += s3
            y[:] = yv[:n]


def max_deviation(const double[:, ::1] X, const double[:, ::1] ref):
    """max |X - ref| over all entries of two (n, 2) arrays (NaN entries are skipped, as
    numpy's ``max > tol`` reads them): how far markers moved from where the implicit
    coupling's maps were built, asked once a step (one pass, no temporaries)."""
    cdef Py_ssize_t n = X.shape[0], q
    cdef double dev = 0.0, d
    if ref.shape[0] != n or X.shape[1] != 2 or ref.shape[1] != 2:
        raise ValueError("max_deviation: X and ref must both have shape (n, 2)")
    with nogil:
        for q in range(n):
            d = fabs(X[q, 0] - ref[q, 0])
            if d > dev:
                dev = d
            d = fabs(X[q, 1] - ref[q, 1])
            if d > dev:
                dev = d
    return dev
