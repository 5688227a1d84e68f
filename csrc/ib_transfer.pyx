# cython: language_level=3
"""Immersed-boundary force spreading and velocity interpolation on the MAC grid.

Why Cython: every step visits each marker's 2 x npts^2 face neighbours twice; numpy
fancy indexing would build (n, npts, npts) temporaries and an ``np.add.at`` scatter.

Layout (clot_petsc.grid.mac): arrays are the GHOSTED local arrays of the DMDA, indexed
``[jl, il]``, where local (il, jl) is global (gxs + il, gys + jl).  The u face of global
cell (i, j) sits at ((i + 1) hx, (j + 1/2) hy), the v face at ((i + 1/2) hx, (j + 1) hy).
So, for a marker at (x, y), the u-face weight of global point (i, j) is
phi(x/hx - 1 - i) phi(y/hy - 1/2 - j), and the v-face weight phi(x/hx - 1/2 - i)
phi(y/hy - 1 - j).

Subsets of markers (those one MPI rank owns) are handled by the caller passing the subset
arrays (``X[mask]``); the kernels themselves know nothing about ranks.

The kernel ids below must equal ``Kernel.kid`` in clot_petsc.ib.kernels (a test checks).
``noexcept`` needs Cython >= 0.29.31 (accepted and ignored there, required for speed in 3).
"""
import numpy as np
from libc.math cimport sqrt, cos, fabs, floor, ceil, isfinite
from libc.stdint cimport int32_t, int64_t
from petsc4py.PETSc cimport Vec
from petsc_capi cimport (PetscInt, VecGetArray, VecGetArrayRead, VecGetLocalSize,
                         VecRestoreArray, VecRestoreArrayRead, VecSet, check)

cdef enum:
    HAT2 = 1
    ROMA3 = 2
    PESKIN4 = 3
    COSINE4 = 4
    PESKIN6 = 5
    MAXPTS = 6

KERNEL_IDS = {"hat2": HAT2, "roma3": ROMA3, "peskin4": PESKIN4, "cosine4": COSINE4,
              "peskin6": PESKIN6}

cdef double PI = 3.14159265358979323846
cdef double K6 = 59.0 / 60.0 - sqrt(29.0) / 20.0
# |s| beyond this cannot be a grid index; it also catches inf and NaN before the cast
cdef double SMAX = 1.0e9


# ---------------------------------------------------------------------------- phi
cdef inline double phi_hat2(double r) noexcept nogil:
    r = fabs(r)
    return 1.0 - r if r < 1.0 else 0.0


cdef inline double phi_roma3(double r) noexcept nogil:
    cdef double q
    r = fabs(r)
    if r <= 0.5:
        return (1.0 + sqrt(1.0 - 3.0 * r * r)) / 3.0
    if r < 1.5:
        q = 1.0 - r
        return (5.0 - 3.0 * r - sqrt(1.0 - 3.0 * q * q)) / 6.0
    return 0.0


cdef inline double phi_peskin4(double r) noexcept nogil:
    r = fabs(r)
    if r <= 1.0:
        return (3.0 - 2.0 * r + sqrt(1.0 + 4.0 * r - 4.0 * r * r)) * 0.125
    if r < 2.0:
        return (5.0 - 2.0 * r - sqrt(-7.0 + 12.0 * r - 4.0 * r * r)) * 0.125
    return 0.0


cdef inline double phi_cosine4(double r) noexcept nogil:
    r = fabs(r)
    if r < 2.0:
        return 0.25 * (1.0 + cos(0.5 * PI * r))
    return 0.0


cdef double phi_peskin6(double r) noexcept nogil:
    # see clot_petsc.ib.kernels.phi_peskin6 / _peskin6_left for the derivation
    cdef double m, t, t2, t3, beta, gamma, d, sq, a, K = K6
    cdef int mi
    if r <= -3.0 or r >= 3.0:
        return 0.0
    m = ceil(r) - 1.0
    t = r - m
    t2 = t * t
    t3 = t2 * t
    beta = 9.0 / 4.0 - 1.5 * (K + t2) + (22.0 / 3.0 - 7.0 * K) * t - (7.0 / 3.0) * t3
    gamma = (t2 * (161.0 / 288.0 - 59.0 / 48.0 * K + 5.0 / 8.0 * K * K)
             + t2 * t2 * (-109.0 / 288.0 + 5.0 / 12.0 * K) + (5.0 / 72.0) * t3 * t3)
    d = beta * beta - 112.0 * gamma
    sq = sqrt(d) if d > 0.0 else 0.0
    if beta > 0.0:
        a = -2.0 * gamma / (beta + sq)
    else:
        a = (sq - beta) / 56.0
    mi = <int>(-m)
    if mi == 3:
        return a
    if mi == 2:
        return a * -3.0 + K * t / 4.0 + K / 8.0 + t3 / 12.0 + t2 / 8.0 - t / 12.0 - 1.0 / 16.0
    if mi == 1:
        return a * 2.0 - K * t / 2.0 - t3 / 6.0 + 2.0 * t / 3.0 + 0.25
    if mi == 0:
        return a * 2.0 - K / 4.0 - t2 / 4.0 + 5.0 / 8.0
    if mi == -1:
        return a * -3.0 + K * t / 2.0 + t3 / 6.0 - 2.0 * t / 3.0 + 0.25
    return a - K * t / 4.0 + K / 8.0 - t3 / 12.0 + t2 / 8.0 + t / 12.0 - 1.0 / 16.0


cdef inline double phi_of(int kid, double r) noexcept nogil:
    if kid == PESKIN4:
        return phi_peskin4(r)
    if kid == COSINE4:
        return phi_cosine4(r)
    if kid == ROMA3:
        return phi_roma3(r)
    if kid == HAT2:
        return phi_hat2(r)
    return phi_peskin6(r)


cdef int kernel_size(int kid, double* half, Py_ssize_t* npts) except -1:
    """Support half-width and point count of a kernel; ValueError for an unknown id."""
    if kid == HAT2:
        half[0], npts[0] = 1.0, 2
    elif kid == ROMA3:
        half[0], npts[0] = 1.5, 3
    elif kid == PESKIN4 or kid == COSINE4:
        half[0], npts[0] = 2.0, 4
    elif kid == PESKIN6:
        half[0], npts[0] = 3.0, 6
    else:
        raise ValueError(f"unknown kernel id {kid}; known: {KERNEL_IDS}")
    return 0


cdef inline void _weights(int kid, double s, Py_ssize_t i0, Py_ssize_t m0,
                          Py_ssize_t m1, double* w) noexcept nogil:
    """w[m] = phi(s - (i0 + m)) for m0 <= m < m1.

    Peskin's 4-point kernel from one square root: with r = s - i0 = 1 + f (the first
    point's distance; f in [0, 1) up to round-off) the four distances are 1 + f, f,
    1 - f, 2 - f, and both branches of phi reduce to q = sqrt(1 + 4 f - 4 f^2):
    phi = (3 - 2f -+ q) / 8 at 1 + f and f, (1 + 2f +- q) / 8 at 1 - f and 2 - f
    (the same values to round-off; four square roots and eight branches fewer per
    marker and direction, the kernel's hot loop in spreading and interpolation).
    """
    cdef Py_ssize_t m
    cdef double f, q
    if kid == PESKIN4:
        f = (s - <double>i0) - 1.0
        q = sqrt(1.0 + 4.0 * f - 4.0 * f * f)
        if m0 <= 0 < m1:
            w[0] = (3.0 - 2.0 * f - q) * 0.125
        if m0 <= 1 < m1:
            w[1] = (3.0 - 2.0 * f + q) * 0.125
        if m0 <= 2 < m1:
            w[2] = (1.0 + 2.0 * f + q) * 0.125
        if m0 <= 3 < m1:
            w[3] = (1.0 + 2.0 * f - q) * 0.125
        return
    for m in range(m0, m1):
        w[m] = phi_of(kid, s - <double>(i0 + m))


cdef inline int stencil(int kid, double half, Py_ssize_t npts, double s, Py_ssize_t g0,
                        Py_ssize_t glen, double* w, Py_ssize_t* lo) noexcept nogil:
    """Weights w[m] = phi(s - (i0 + m)) and local start lo = i0 - g0; 1 if outside.

    s is the marker's continuous index on the face lattice; i0 = floor(s - half) + 1 is
    the first point with |s - i| < half, so npts points cover the support.
    """
    cdef Py_ssize_t i0, m
    if not (fabs(s) < SMAX):
        return 1
    i0 = <Py_ssize_t>floor(s - half) + 1
    lo[0] = i0 - g0
    if lo[0] < 0 or lo[0] + npts > glen:
        return 1
    _weights(kid, s, i0, 0, npts, w)
    return 0


cdef check_shapes(X, F, A, B, name):
    if X.shape[1] != 2 or F.shape[0] != X.shape[0] or F.shape[1] != 2:
        raise ValueError(f"{name}: marker arrays must be (n, 2), got X {tuple(X.shape)[:2]}"
                         f", second {tuple(F.shape)[:2]}")
    if A.shape[0] != B.shape[0] or A.shape[1] != B.shape[1]:
        raise ValueError(f"{name}: u and v local arrays differ in shape")


cdef outside_error(name, const double[:, ::1] X, Py_ssize_t k, Py_ssize_t gxs,
                   Py_ssize_t gys, A):
    raise ValueError(
        f"{name}: support of marker {k} at ({X[k, 0]!r}, {X[k, 1]!r}) leaves the local "
        f"array (global x index {gxs}..{gxs + A.shape[1] - 1}, "
        f"y index {gys}..{gys + A.shape[0] - 1})")


# ---------------------------------------------------------------------------- public
def phi(const double[::1] r, int kernel_id):
    """Evaluate kernel ``kernel_id`` at every r (the C code, for tests); returns ndarray."""
    cdef double half = 0.0
    cdef Py_ssize_t npts = 0, k, n = r.shape[0]
    kernel_size(kernel_id, &half, &npts)
    out = np.empty(n, dtype=np.float64)
    cdef double[::1] o = out
    with nogil:
        for k in range(n):
            o[k] = phi_of(kernel_id, r[k])
    return out


def spread(const double[:, ::1] X, const double[:, ::1] F, double[:, ::1] FU,
           double[:, ::1] FV, Py_ssize_t gxs, Py_ssize_t gys, double hx, double hy,
           int kernel_id):
    """Add the markers' forces, times the discrete delta, to the face force densities.

    ``FU[j, i] += sum_k F[k, 0] phi(.) phi(.) / (hx hy)`` over the u faces around each
    marker, and likewise F[k, 1] into FV on the v faces.

    Parameters
    ----------
    X, F : (n, 2) float64
        Marker positions and forces (only the markers to spread: the caller's subset).
    FU, FV : (gy, gx) float64
        Ghosted local u- and v-face arrays, added to (not zeroed here).
    gxs, gys : int
        Global indices of local point [0, 0] (the ghosted extent's start).
    hx, hy : float
        Cell sizes.
    kernel_id : int
        ``Kernel.kid`` of clot_petsc.ib.kernels.

    Raises
    ------
    ValueError
        Bad shapes, unknown kernel, or a marker whose support leaves the local arrays
        (markers before it have already been spread).
    """
    cdef double half = 0.0, sx, sy, fk, fj, inv = 1.0 / (hx * hy)
    cdef Py_ssize_t npts = 0, n = X.shape[0], gy = FU.shape[0], gx = FU.shape[1]
    cdef Py_ssize_t k, a, b, il = 0, jl = 0, bad = -1
    cdef double wx[MAXPTS]
    cdef double wy[MAXPTS]
    check_shapes(X, F, FU, FV, "spread")
    kernel_size(kernel_id, &half, &npts)
    with nogil:
        for k in range(n):
            sx = X[k, 0] / hx
            sy = X[k, 1] / hy
            # u faces: x = (i + 1) hx, y = (j + 1/2) hy
            if (stencil(kernel_id, half, npts, sx - 1.0, gxs, gx, wx, &il)
                    or stencil(kernel_id, half, npts, sy - 0.5, gys, gy, wy, &jl)):
                bad = k
                break
            fk = F[k, 0] * inv
            for b in range(npts):
                fj = fk * wy[b]
                for a in range(npts):
                    FU[jl + b, il + a] += fj * wx[a]
            # v faces: x = (i + 1/2) hx, y = (j + 1) hy
            if (stencil(kernel_id, half, npts, sx - 0.5, gxs, gx, wx, &il)
                    or stencil(kernel_id, half, npts, sy - 1.0, gys, gy, wy, &jl)):
                bad = k
                break
            fk = F[k, 1] * inv
            for b in range(npts):
                fj = fk * wy[b]
                for a in range(npts):
                    FV[jl + b, il + a] += fj * wx[a]
    if bad >= 0:
        outside_error("spread", X, bad, gxs, gys, FU)


cdef interp(const double[:, ::1] UL, const double[:, ::1] VL, const double[:, ::1] X,
            double[:, ::1] out, Py_ssize_t gxs, Py_ssize_t gys, double hx, double hy,
            int kernel_id, name):
    cdef double half = 0.0, sx, sy, acc, row
    cdef Py_ssize_t npts = 0, n = X.shape[0], gy = UL.shape[0], gx = UL.shape[1]
    cdef Py_ssize_t k, a, b, il = 0, jl = 0, bad = -1
    cdef double wx[MAXPTS]
    cdef double wy[MAXPTS]
    check_shapes(X, out, UL, VL, name)
    kernel_size(kernel_id, &half, &npts)
    with nogil:
        for k in range(n):
            sx = X[k, 0] / hx
            sy = X[k, 1] / hy
            if (stencil(kernel_id, half, npts, sx - 1.0, gxs, gx, wx, &il)
                    or stencil(kernel_id, half, npts, sy - 0.5, gys, gy, wy, &jl)):
                bad = k
                break
            acc = 0.0
            for b in range(npts):
                row = 0.0
                for a in range(npts):
                    row = row + UL[jl + b, il + a] * wx[a]
                acc = acc + row * wy[b]
            out[k, 0] = acc
            if (stencil(kernel_id, half, npts, sx - 0.5, gxs, gx, wx, &il)
                    or stencil(kernel_id, half, npts, sy - 1.0, gys, gy, wy, &jl)):
                bad = k
                break
            acc = 0.0
            for b in range(npts):
                row = 0.0
                for a in range(npts):
                    row = row + VL[jl + b, il + a] * wx[a]
                acc = acc + row * wy[b]
            out[k, 1] = acc
    if bad >= 0:
        outside_error(name, X, bad, gxs, gys, UL)


def interpolate(const double[:, ::1] UL, const double[:, ::1] VL, const double[:, ::1] X,
                double[:, ::1] out, Py_ssize_t gxs, Py_ssize_t gys, double hx, double hy,
                int kernel_id):
    """Interpolate face velocities to markers with the delta kernel (adjoint of spread).

    ``out[k, 0] = sum UL[j, i] phi(.) phi(.)`` over the u faces around marker k (no
    1/(hx hy): the weights sum to one), ``out[k, 1]`` likewise from VL on the v faces.
    With the same kernel, sum(FU * UL + FV * VL) hx hy == sum_k F_k . out_k.

    Parameters
    ----------
    UL, VL : (gy, gx) float64
        Ghosted local u and v, ghost values (MPI and boundary) already filled.
    X : (n, 2) float64
        Marker positions (the caller's subset).
    out : (n, 2) float64
        Overwritten with the marker velocities.
    gxs, gys, hx, hy, kernel_id
        As for :func:`spread`.

    Raises
    ------
    ValueError
        Bad shapes, unknown kernel, or a marker whose support leaves the local arrays.
    """
    interp(UL, VL, X, out, gxs, gys, hx, hy, kernel_id, "interpolate")


def interpolate_bilinear(const double[:, ::1] UL, const double[:, ::1] VL,
                         const double[:, ::1] X, double[:, ::1] out, Py_ssize_t gxs,
                         Py_ssize_t gys, double hx, double hy):
    """The thesis's interpolation: bilinear from the 4 surrounding u (v) faces.

    The tensor product of hat functions (1 - |r|) is exactly the bilinear interpolant of
    the four faces around the marker, so this is :func:`interpolate` with the hat kernel
    (whatever kernel spreads the force).  Arguments as for :func:`interpolate`.
    """
    interp(UL, VL, X, out, gxs, gys, hx, hy, HAT2, "interpolate_bilinear")


cdef inline int _support_fails(double x, double y, double hx, double hy, Py_ssize_t nx,
                               Py_ssize_t ny, Py_ssize_t width, double half,
                               Py_ssize_t npts) noexcept nogil:
    """-1 if a marker at (x, y) has its support within ``width`` ghost points of the
    grid for the u and v faces; else 0 (fails in x), 1 (in y) or 2 (not finite)."""
    cdef int c, m, dim = -1
    cdef Py_ssize_t nn
    cdef double h, lo, shift, xc
    if not (fabs(x) < SMAX * hx and fabs(y) < SMAX * hy):
        return 2
    for c in range(2):
        h = hx if c == 0 else hy
        nn = nx if c == 0 else ny
        xc = x if c == 0 else y
        for m in range(2):  # u and v faces: shifted by 1 and 1/2 cells
            shift = 1.0 if m == 0 else 0.5
            lo = floor(xc / h - shift - half) + 1.0
            if lo < -width or lo + (npts - 1) > nn - 1 + width:
                dim = c
    return dim


def locate(const double[:, ::1] X, double hx, double hy, Py_ssize_t nx, Py_ssize_t ny,
           Py_ssize_t width, double half, Py_ssize_t npts, Py_ssize_t xs, Py_ssize_t xe,
           Py_ssize_t ys, Py_ssize_t ye, unsigned char[::1] owned):
    """Check every marker's support and mark the markers this rank owns, in one pass.

    The support test is the one of ``Transfer._check_inside``: for the u and v faces
    (shifted by 1 and 1/2 cells) the first stencil index ``floor(s - half) + 1`` and the
    last must lie within ``width`` ghost points of the global index range.  The owner
    is the rank whose owned cells contain ``clip(floor(x / h), 0, n - 1)``.  Why here:
    the numpy version is a dozen array expressions per call, each with its own
    temporaries, which cost more than the spreading itself for a few hundred markers.

    Parameters
    ----------
    X : (n, 2) float64
    hx, hy : float
    nx, ny : int
        Global cells.
    width : int
        Ghost width of the local arrays.
    half : float
        Half-width of the kernel support in cells.
    npts : int
        Stencil points per direction.
    xs, xe, ys, ye : int
        This rank's owned cell range.
    owned : (n,) uint8, output
        1 where this rank owns the marker.

    Returns
    -------
    (int, int, int)
        (number of markers whose support leaves the grid or whose position is not
        finite, the first such marker or -1, 0 for x / 1 for y: the direction of the
        first failure, or 2 when a position is not finite).
    """
    cdef Py_ssize_t k, n = X.shape[0], bad = 0, first = -1
    cdef int which = -1, dim
    cdef double ix, iy
    if X.shape[1] != 2 or owned.shape[0] != n:
        raise ValueError("locate: X must be (n, 2) and owned (n,)")
    for k in range(n):
        dim = _support_fails(X[k, 0], X[k, 1], hx, hy, nx, ny, width, half, npts)
        if dim >= 0:
            bad += 1
            if first < 0:
                first, which = k, dim
        if dim == 2:
            owned[k] = 0
            continue
        ix = floor(X[k, 0] / hx)
        iy = floor(X[k, 1] / hy)
        ix = 0.0 if ix < 0.0 else (nx - 1.0 if ix > nx - 1.0 else ix)
        iy = 0.0 if iy < 0.0 else (ny - 1.0 if iy > ny - 1.0 else iy)
        owned[k] = 1 if (ix >= xs and ix < xe and iy >= ys and iy < ye) else 0
    return bad, first, which


# ------------------------------------------------------------ sparse J of the implicit force
cdef class MarkerMap:
    """The implicit force's sparse J = (Ju, Jv) (markers x this rank's owned faces) and
    its two products, on PETSc vectors:  z = J (u, v)  and  (du, dv) = s J^T G.

    Why here and not scipy: the implicit force applies J and J^T every step to vectors of
    a few hundred markers; scipy's per-product dispatch, the strided copies of the
    bead-major vector and petsc4py's array views cost more than the products themselves
    (clot_petsc.ib.implicit).  The CSR arrays are copied in once per rebuild (32-bit
    column indices: fewer bytes read a step); the products read the vectors' arrays
    through PETSc's C API.

    Parameters
    ----------
    Ju, Jv : scipy.sparse matrices (n, nlocal)
        Interpolation weights to the n markers from the owned u and v faces (local
        numbering of the owned block), as ``delta_matrix`` restricted to owned columns.
    nlocal : int
        Owned entries of each velocity vector.
    """
    cdef int64_t[::1] up, vp
    cdef int32_t[::1] ui, vi
    cdef double[::1] ud, vd
    cdef readonly Py_ssize_t n, nlocal

    def __init__(self, Ju, Jv, Py_ssize_t nlocal):
        import scipy.sparse as sp
        Ju, Jv = sp.csr_matrix(Ju), sp.csr_matrix(Jv)
        if Ju.shape != Jv.shape or Ju.shape[1] != nlocal:
            raise ValueError(f"MarkerMap: Ju {Ju.shape} and Jv {Jv.shape} must both be "
                             f"(n, {nlocal})")
        self.n, self.nlocal = Ju.shape[0], nlocal
        for M in (Ju, Jv):
            if M.nnz and (M.indices.min() < 0 or M.indices.max() >= nlocal):
                raise ValueError("MarkerMap: column index out of range")
        self.up, self.ui = Ju.indptr.astype(np.int64), Ju.indices.astype(np.int32)
        self.vp, self.vi = Jv.indptr.astype(np.int64), Jv.indices.astype(np.int32)
        self.ud = np.array(Ju.data, dtype=np.float64)
        self.vd = np.array(Jv.data, dtype=np.float64)

    cdef int _check_vec(self, Vec w, name) except -1:
        cdef PetscInt m = 0
        check(VecGetLocalSize(w.vec, &m))
        if m != self.nlocal:
            raise ValueError(f"MarkerMap: {name} has {m} owned entries, the map "
                             f"{self.nlocal}")
        return 0

    def interpolate(self, Vec u, Vec v, double[::1] z):
        """z[2k] = (Ju u)[k], z[2k + 1] = (Jv v)[k]: both components, bead-major (this
        rank's part of the sum over ranks)."""
        cdef Py_ssize_t k, p
        cdef double s
        cdef const double* pu = NULL
        cdef const double* pv = NULL
        if z.shape[0] != 2 * self.n:
            raise ValueError(f"MarkerMap.interpolate: z must have {2 * self.n} entries")
        self._check_vec(u, "u")
        self._check_vec(v, "v")
        check(VecGetArrayRead(u.vec, &pu))
        check(VecGetArrayRead(v.vec, &pv))
        with nogil:
            for k in range(self.n):
                s = 0.0
                for p in range(self.up[k], self.up[k + 1]):
                    s = s + self.ud[p] * pu[self.ui[p]]
                z[2 * k] = s
                s = 0.0
                for p in range(self.vp[k], self.vp[k + 1]):
                    s = s + self.vd[p] * pv[self.vi[p]]
                z[2 * k + 1] = s
        check(VecRestoreArrayRead(v.vec, &pv))
        check(VecRestoreArrayRead(u.vec, &pu))

    def spread(self, const double[::1] G, double scale, Vec du, Vec dv):
        """du = scale Ju^T G[0::2], dv = scale Jv^T G[1::2] (zeroed first).

        A scatter over the markers' few nonzeros, not a pass over every owned face (on a
        2000 x 400 grid the transposes' rows, one per face, cost a millisecond a
        product); each face sums its markers in increasing order, as ``Ju.T @ G[0::2]``.
        """
        cdef Py_ssize_t k, p
        cdef double gu, gv
        cdef double* pu = NULL
        cdef double* pv = NULL
        if G.shape[0] != 2 * self.n:
            raise ValueError(f"MarkerMap.spread: G must have {2 * self.n} entries")
        self._check_vec(du, "du")
        self._check_vec(dv, "dv")
        check(VecSet(du.vec, 0.0))
        check(VecSet(dv.vec, 0.0))
        check(VecGetArray(du.vec, &pu))
        check(VecGetArray(dv.vec, &pv))
        with nogil:
            for k in range(self.n):
                gu = scale * G[2 * k]
                gv = scale * G[2 * k + 1]
                for p in range(self.up[k], self.up[k + 1]):
                    pu[self.ui[p]] = pu[self.ui[p]] + self.ud[p] * gu
                for p in range(self.vp[k], self.vp[k + 1]):
                    pv[self.vi[p]] = pv[self.vi[p]] + self.vd[p] * gv
        # (VecRestoreArray marks the vectors modified)
        check(VecRestoreArray(dv.vec, &pv))
        check(VecRestoreArray(du.vec, &pu))


# ------------------------------------------------------------ spreading into owned faces
cdef inline int owned_stencil(int kid, double half, Py_ssize_t npts, double s,
                              Py_ssize_t o0, Py_ssize_t o1, double* w, Py_ssize_t* lo,
                              Py_ssize_t* a0, Py_ssize_t* a1) noexcept nogil:
    """Weights of the npts points from i0 = floor(s - half) + 1, and the range [a0, a1)
    of them inside the owned index range [o0, o1); lo = i0 - o0.  0 if none is inside
    (or s is not finite: the callers check markers first, this keeps the cast defined)."""
    cdef Py_ssize_t i0, m
    if not (fabs(s) < SMAX):
        return 0
    i0 = <Py_ssize_t>floor(s - half) + 1
    lo[0] = i0 - o0
    a0[0] = 0 if i0 >= o0 else o0 - i0
    a1[0] = npts if i0 + npts <= o1 else o1 - i0
    if a0[0] >= a1[0]:
        return 0
    _weights(kid, s, i0, a0[0], a1[0], w)
    return 1


def spread_owned(const double[:, ::1] X, const double[:, ::1] F, double[:, ::1] FU,
                 double[:, ::1] FV, Py_ssize_t xs, Py_ssize_t ys, Py_ssize_t nyv,
                 double hx, double hy, int kernel_id):
    """Add every marker's force, times the discrete delta, to this rank's OWNED faces.

    The markers are replicated, so each rank can add every marker's contribution to the
    faces it owns itself: no ghosted arrays, no ``localToGlobal`` (two full-grid passes
    and a neighbour exchange a step) and no ownership of markers.  Each face sums its
    markers in marker order on every rank count, so the result does not depend on the
    decomposition at all.  Faces outside the channel belong to no rank and are skipped
    (the force a marker near a wall spreads beyond it is dropped, as before).

    Parameters
    ----------
    X, F : (n, 2) float64
        All markers' positions and forces; their supports must lie within the ghosted
        grid (the caller checks that, with ``locate``, before calling).
    FU, FV : (ym, xm) float64
        The owned ``[j, i]`` blocks of the global u- and v-face arrays (global (i, j) at
        [j - ys, i - xs]), added to (not zeroed here).
    xs, ys : int
        Global indices of the owned block's first point.
    nyv : int
        v rows below this global index take force: ``ny - 1`` (the last v row is the
        dummy upper-wall row, which stays untouched).
    hx, hy, kernel_id
        As for :func:`spread`.
    """
    check_shapes(X, F, FU, FV, "spread_owned")
    if FU.shape[0] and FU.shape[1]:
        _spread_owned(X, F, &FU[0, 0], &FV[0, 0], FU.shape[1], FU.shape[0], xs, ys, nyv,
                      hx, hy, kernel_id, 1.0)


cdef int _spread_owned(const double[:, ::1] X, const double[:, ::1] F, double* FU,
                       double* FV, Py_ssize_t xm, Py_ssize_t ym, Py_ssize_t xs,
                       Py_ssize_t ys, Py_ssize_t nyv, double hx, double hy,
                       int kernel_id, double scale) except -1:
    """:func:`spread_owned` on the raw (ym, xm) C-ordered blocks FU, FV, the forces times
    ``scale``."""
    cdef double half = 0.0, sx, sy, inv = scale / (hx * hy)
    cdef Py_ssize_t npts = 0, n = X.shape[0], k
    cdef Py_ssize_t vye = ys + ym if ys + ym < nyv else nyv
    cdef double wx[MAXPTS]
    cdef double wy[MAXPTS]
    kernel_size(kernel_id, &half, &npts)
    with nogil:
        for k in range(n):
            sx = X[k, 0] / hx
            sy = X[k, 1] / hy
            # u faces: x = (i + 1) hx, y = (j + 1/2) hy
            _add_owned(kernel_id, half, npts, sx - 1.0, sy - 0.5, F[k, 0] * inv, xs, xm,
                       ys, ys + ym, FU, wx, wy)
            # v faces: x = (i + 1/2) hx, y = (j + 1) hy
            _add_owned(kernel_id, half, npts, sx - 0.5, sy - 1.0, F[k, 1] * inv, xs, xm,
                       ys, vye, FV, wx, wy)
    return 0


cdef inline void _add_owned(int kid, double half, Py_ssize_t npts, double s, double t,
                            double fk, Py_ssize_t xs, Py_ssize_t xm, Py_ssize_t ys,
                            Py_ssize_t ye, double* FA, double* wx, double* wy) noexcept nogil:
    """FA[j - ys, i - xs] += fk phi(s - i) phi(t - j) for the owned points (i, j) of one
    marker's stencil on one face family (rows ys <= j < ye); FA is (ym, xm) C-ordered."""
    cdef Py_ssize_t a, b, il = 0, jl = 0, ax0 = 0, ax1 = 0, by0 = 0, by1 = 0
    cdef double fj
    if (owned_stencil(kid, half, npts, s, xs, xs + xm, wx, &il, &ax0, &ax1)
            and owned_stencil(kid, half, npts, t, ys, ye, wy, &jl, &by0, &by1)):
        for b in range(by0, by1):
            fj = fk * wy[b]
            for a in range(ax0, ax1):
                FA[(jl + b) * xm + il + a] += fj * wx[a]


def spread_vecs(const double[:, ::1] X, const double[:, ::1] F, Vec fu_vec, Vec fv_vec,
                Py_ssize_t xs, Py_ssize_t xm, Py_ssize_t ys, Py_ssize_t ym, Py_ssize_t nyv,
                double hx, double hy, Py_ssize_t nx, Py_ssize_t ny, Py_ssize_t width,
                int kernel_id, double scale=1.0, bint add=False):
    """``Transfer.spread`` in one call: check every marker, then :func:`spread_owned`
    into two PETSc global vectors, zeroed first -- or, with ``add``, ``scale`` times the
    force density added to what they hold (a right-hand side: no pass over the grid).

    The checks are those of :func:`locate` (every support within ``width`` ghost points
    of the nx x ny grid, positions finite) and finite forces; the vectors are only
    touched when all pass.  One call instead of the Python glue around the kernel, which
    cost more than the kernel for the thesis clot's 100 markers.

    Returns
    -------
    (int, int, int)
        (markers that fail, the first of them or -1, what failed: 0 / 1 the support in
        x / y, 2 a position, 3 a force not finite); (0, -1, -1): spread.
    """
    cdef double half = 0.0
    cdef Py_ssize_t npts = 0, k, n = X.shape[0], bad = 0, first = -1
    cdef int which = -1, dim
    kernel_size(kernel_id, &half, &npts)
    if F.shape[0] != n or X.shape[1] != 2 or F.shape[1] != 2:
        raise ValueError("spread_vecs: X and F must both be (n, 2)")
    for k in range(n):
        dim = _support_fails(X[k, 0], X[k, 1], hx, hy, nx, ny, width, half, npts)
        if dim < 0 and not (isfinite(F[k, 0]) and isfinite(F[k, 1])):
            dim = 3
        if dim >= 0:
            bad += 1
            if first < 0:
                first, which = k, dim
    if bad:
        return bad, first, which
    cdef PetscInt nu = 0, nv = 0
    check(VecGetLocalSize(fu_vec.vec, &nu))
    check(VecGetLocalSize(fv_vec.vec, &nv))
    if nu != xm * ym or nv != xm * ym:
        raise ValueError(f"spread_vecs: the vectors hold {nu} and {nv} owned entries, "
                         f"the owned block is {ym} x {xm}")
    cdef double* pu = NULL
    cdef double* pv = NULL
    # (PETSc's C API on the petsc4py handles, csrc/petsc_capi.pxd; VecRestoreArray
    # marks the vectors modified)
    if not add:
        check(VecSet(fu_vec.vec, 0.0))
        check(VecSet(fv_vec.vec, 0.0))
    check(VecGetArray(fu_vec.vec, &pu))
    try:
        check(VecGetArray(fv_vec.vec, &pv))
        try:
            _spread_owned(X, F, pu, pv, xm, ym, xs, ys, nyv, hx, hy, kernel_id, scale)
        finally:
            check(VecRestoreArray(fv_vec.vec, &pv))
    finally:
        check(VecRestoreArray(fu_vec.vec, &pu))
    return 0, -1, -1
