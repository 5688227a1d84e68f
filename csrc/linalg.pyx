# cython: language_level=3
"""A dense matrix-vector product for the small dense maps of the marker space.

Why by hand: the implicit coupling multiplies a (4 n, 2 n) dense matrix (n markers: a
few hundred rows) by a vector every time step.  This machine's numpy calls the
reference BLAS, whose dgemv keeps one dependent chain of additions per row and ran at
1.6 GFlop/s on the thesis clot's 200 x 200 map (ad hoc, session 5: 25 us against 7 for
this kernel, hot); four rows at a time, each its own
chain, keep the floating-point units busy.  Each row's sum runs in column order, like
the reference dgemv, so the result is the same to round-off (not bit for bit: the
compiler may contract a * b + c into one fused operation).
"""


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
