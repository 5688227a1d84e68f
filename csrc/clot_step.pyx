# cython: language_level=3
"""The clot's per-step array pass between its solvers (clot_petsc.clot.model), in one C
loop: the boundary beads' move (the equilibrium's own passes live with its residual,
csrc/bonds.pyx).

Why Cython: the move is a handful of numpy expressions on a few hundred beads -- an
update, a bounds test, a scatter -- whose call overheads (a few microseconds each inside
a time step) add up to a sizeable part of the marker work at 250x50, which is held to at
most 25 % of the fluid step (docs/benchmarks/fullrun.md).  The arithmetic is the one of
the numpy expressions it replaces, so the results are the same bit for bit.
"""
from libc.math cimport isfinite, INFINITY
from libc.stdint cimport int64_t


def move_boundary(double[:, ::1] X, const int64_t[::1] moving, const double[:, ::1] X0,
                  const double[:, ::1] U, double dt, double[:, ::1] X1, double xlo,
                  double xhi, double ylo, double yhi, double wall_lo=-INFINITY,
                  double wall_hi=INFINITY):
    """X1 = X0 + dt U, held between the walls, and X[moving] = X1 unless a bead leaves
    the box.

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
        The open box the beads must stay in (exclusive bounds), tested on X0 + dt U: a
        bead that moves past it has blown up.
    wall_lo, wall_hi : float, optional
        The walls: a y of X0 + dt U below wall_lo (above wall_hi) becomes wall_lo
        (wall_hi), the bead's wall-normal motion stopped by the wall it reached (contact
        without friction).  Default: no walls.

    Returns
    -------
    int
        -1 when every new position is finite and inside the box (X updated); else the
        index (into ``moving``) of the first bead that is not (X left as it was; X1
        holds that bead's X0 + dt U, not held by the walls).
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
            # (NaN fails every comparison: not inside)
            if not (isfinite(x) and isfinite(y) and x > xlo and x < xhi
                    and y > ylo and y < yhi):
                if bad < 0:
                    bad = k
            elif y < wall_lo:
                y = wall_lo
            elif y > wall_hi:
                y = wall_hi
            X1[k, 0] = x
            X1[k, 1] = y
        if bad < 0:
            for k in range(nb):
                X[moving[k], 0] = X1[k, 0]
                X[moving[k], 1] = X1[k, 1]
    return bad
