# cython: language_level=3
"""The clot's per-step array passes between its solvers (clot_petsc.clot.model), each
in one C loop: the boundary beads' move and the gather of their positions (the
equilibrium's own passes live with its residual, csrc/bonds.pyx).

Why Cython: each of these is a handful of numpy expressions on a few hundred beads --
gathers, scatters, an update, a bounds test -- whose call overheads (a few microseconds
each inside a time step, with the flow's arrays in the caches) added up to a sizeable
part of the marker work at 250x50 (issue 3's 25 % budget).  The arithmetic is the one
of the numpy expressions they replace, so the results are the same bit for bit.
"""
from libc.math cimport fabs, isfinite
from libc.stdint cimport int64_t


def move_boundary(double[:, ::1] X, const int64_t[::1] moving, const double[:, ::1] X0,
                  const double[:, ::1] U, double dt, double[:, ::1] X1, double xlo,
                  double xhi, double ylo, double yhi):
    """X1 = X0 + dt U, and X[moving] = X1 unless a bead leaves the box.

    Parameters
    ----------
    X : (n, 2) float64
        All bead positions; the moving beads' rows receive X1.
    moving : (nb,) int64
        Rows of X of the moving beads.
    X0, U : (nb, 2) float64
        Start-of-step positions and the velocities to move with.
    dt : float
    X1 : (nb, 2) float64, output
        The new positions.
    xlo, xhi, ylo, yhi : float
        The open box the beads must stay in (exclusive bounds).

    Returns
    -------
    int
        -1 when every new position is finite and inside the box (X updated); else the
        index (into ``moving``) of the first bead that is not (X left as it was).
    """
    cdef Py_ssize_t nb = moving.shape[0], k, n = X.shape[0], bad = -1
    cdef double x, y
    if (X0.shape[0] != nb or U.shape[0] != nb or X1.shape[0] != nb or X.shape[1] != 2
            or X0.shape[1] != 2 or U.shape[1] != 2 or X1.shape[1] != 2):
        raise ValueError("move_boundary: inconsistent shapes")
    for k in range(nb):
        if moving[k] < 0 or moving[k] >= n:
            raise ValueError("move_boundary: bead index out of range")
    with nogil:
        for k in range(nb):
            x = X0[k, 0] + dt * U[k, 0]
            y = X0[k, 1] + dt * U[k, 1]
            X1[k, 0] = x
            X1[k, 1] = y
            # (NaN fails every comparison: not inside)
            if bad < 0 and not (isfinite(x) and isfinite(y) and x > xlo and x < xhi
                                and y > ylo and y < yhi):
                bad = k
        if bad < 0:
            for k in range(nb):
                X[moving[k], 0] = X1[k, 0]
                X[moving[k], 1] = X1[k, 1]
    return bad


def gather_rows(const double[:, ::1] X, const int64_t[::1] rows, double[:, ::1] out,
                const double[:, ::1] ref=None):
    """out = X[rows], and how far the gathered rows are from ``ref``.

    The implicit coupling's step start (clot_petsc.clot.model): the moving beads'
    positions, and whether they moved far enough from where the marker-space maps were
    built to need a rebuild, in one pass.

    Parameters
    ----------
    X : (n, 2) float64
    rows : (k,) int64
    out : (k, 2) float64, output
    ref : (k, 2) float64, optional

    Returns
    -------
    float
        max |out - ref| over all entries (NaN entries are skipped, as numpy's comparison
        ``max > tol`` would read them); -1.0 without ``ref``.
    """
    cdef Py_ssize_t k = rows.shape[0], q, n = X.shape[0]
    cdef double dev = -1.0, d
    cdef bint cmp = ref is not None
    if out.shape[0] != k or out.shape[1] != 2 or X.shape[1] != 2 or (
            cmp and (ref.shape[0] != k or ref.shape[1] != 2)):
        raise ValueError("gather_rows: inconsistent shapes")
    for q in range(k):
        if rows[q] < 0 or rows[q] >= n:
            raise ValueError("gather_rows: row index out of range")
    with nogil:
        for q in range(k):
            out[q, 0] = X[rows[q], 0]
            out[q, 1] = X[rows[q], 1]
        if cmp:
            dev = 0.0
            for q in range(k):
                d = fabs(out[q, 0] - ref[q, 0])
                if d > dev:
                    dev = d
                d = fabs(out[q, 1] - ref[q, 1])
                if d > dev:
                    dev = d
    return dev
