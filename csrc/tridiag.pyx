# cython: language_level=3
"""Batched tridiagonal solves along x for the fast-transform solver.

Why Cython: after a sine/cosine transform in y, each of the ny modes is a tridiagonal
system in x.  The Thomas recursion is sequential along x, so numpy cannot vectorise it
without a Python loop over the nx columns; here it is a tight C loop over modes and x.
The factorisation is computed once (the operators never change) and reused every solve.
"""


def factor(double[:, ::1] lower, double[:, ::1] diag, double[:, ::1] upper):
    """LU-factor ``m`` tridiagonal systems of size ``n`` in place (no pivoting).

    On return ``diag`` holds 1/pivot and ``upper`` holds the eliminated super-diagonal;
    ``lower`` is unchanged.  The systems must be diagonally dominant or M-matrices
    (true for the Helmholtz and Poisson operators of the scheme).
    """
    cdef Py_ssize_t m = diag.shape[0], n = diag.shape[1], k, i
    cdef double piv
    if lower.shape[0] != m or upper.shape[0] != m or lower.shape[1] != n or upper.shape[1] != n:
        raise ValueError("factor: lower/diag/upper shapes differ")
    for k in range(m):
        piv = diag[k, 0]
        if piv == 0.0:
            raise ZeroDivisionError(f"factor: zero pivot in system {k}")
        diag[k, 0] = 1.0 / piv
        for i in range(1, n):
            piv = diag[k, i] - lower[k, i] * upper[k, i - 1] * diag[k, i - 1]
            if piv == 0.0:
                raise ZeroDivisionError(f"factor: zero pivot in system {k} at {i}")
            diag[k, i] = 1.0 / piv
        # store c'_i = upper_i / pivot_i
        for i in range(n):
            upper[k, i] = upper[k, i] * diag[k, i]


def solve(const double[:, ::1] lower, const double[:, ::1] inv_piv,
          const double[:, ::1] cprime, double[:, ::1] rhs):
    """Solve the factored systems for ``rhs`` (m, n) in place."""
    cdef Py_ssize_t m = rhs.shape[0], n = rhs.shape[1], k, i
    if inv_piv.shape[0] != m or inv_piv.shape[1] != n:
        raise ValueError("solve: factor and right-hand side shapes differ")
    # The recurrence is sequential along x, but the m systems are independent: sweeping a
    # block of B systems together along x gives the CPU B independent chains to overlap
    # (one system at a time waits on each multiply-subtract), while a small B keeps the
    # number of memory streams low enough for the prefetcher on large grids.  B = 8 serves
    # both, from the thesis grid to 2000 x 400.
    cdef Py_ssize_t k0, k1, B = 8
    k0 = 0
    with nogil:
        while k0 < m:
            k1 = min(k0 + B, m)
            for k in range(k0, k1):
                rhs[k, 0] = rhs[k, 0] * inv_piv[k, 0]
            for i in range(1, n):
                for k in range(k0, k1):
                    rhs[k, i] = (rhs[k, i] - lower[k, i] * rhs[k, i - 1]) * inv_piv[k, i]
            for i in range(n - 2, -1, -1):
                for k in range(k0, k1):
                    rhs[k, i] = rhs[k, i] - cprime[k, i] * rhs[k, i + 1]
            k0 = k1


def spike_correct(double[:, ::1] y, const double[:, ::1] v, const double[:] left,
                  const double[:, ::1] w, const double[:] right):
    """``y -= v * left[:, None] + w * right[:, None]`` in one pass, in place.

    The last step of the partition solve (clot_petsc.fluid.fastsolve): each rank's
    local solution y plus its two spikes v, w times the neighbouring interface unknowns
    (a spike is zero on the side without a neighbour).  One fused pass instead of
    numpy's passes and temporaries of the field's size.
    """
    cdef Py_ssize_t m = y.shape[0], n = y.shape[1], k, i
    cdef double a, b
    if (v.shape[0] != m or v.shape[1] != n or w.shape[0] != m or w.shape[1] != n
            or left.shape[0] != m or right.shape[0] != m):
        raise ValueError("spike_correct: spikes, interface values and solution differ")
    with nogil:
        for k in range(m):
            a = left[k]
            b = right[k]
            for i in range(n):
                y[k, i] = y[k, i] - v[k, i] * a - w[k, i] * b
