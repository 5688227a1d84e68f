"""Spread and interpolate across a subdomain boundary; compare with one rank.

Run as ``run/mpiexec -n 2 python tests/mpi/ib_transfer_check.py`` (tests/test_ib_parallel.py
does).  For the process layouts (2, 1) and (1, 2), every kernel and both interpolations,
markers straddling the rank boundary are spread and interpolated on the distributed grid
and on a one-rank copy (PETSc.COMM_SELF) on every rank; any difference at all in the
spread forces (every rank sums all markers in marker order), beyond 1e-12 relative in
the ghosted reference spreading (summation order) or in the interpolation, or any
difference between the ranks' interpolated velocities makes every rank exit with
status 1.
"""
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from clot_petsc.grid import MACGrid
from clot_petsc.ib import KERNELS, Transfer

import two_ranks   # (tests/mpi: the scripts' common frame)

LX, LY, NX, NY = 2.0, 1.0, 32, 24
RTOL = 1e-12


def ghosted_field(grid, field, func):
    """The field evaluated at every ghosted point, ghosts outside the domain included,
    so the distributed and the one-rank grid see identical values at identical points."""
    X, Y = grid.coords(field, grid.ghosted)
    return np.ascontiguousarray(func(X, Y))


def markers(grid):
    """Markers within 3.5 cells of the rank boundary, on both sides and exactly on it,
    near walls too, plus a few anywhere."""
    rng = np.random.default_rng(7)
    (rx, ry) = grid.ranges
    xb, yb = rx[0] * grid.hx, ry[0] * grid.hy  # first rank's upper edge
    n = 60
    if len(rx) > 1:
        x = xb + grid.hx * rng.uniform(-3.5, 3.5, n)
        y = rng.uniform(0.0, grid.ly, n)
        edge = [[xb, 0.3], [xb, 0.0], [np.nextafter(xb, 0.0), 0.7], [xb, grid.ly * 0.999]]
    else:
        x = rng.uniform(0.0, grid.lx, n)
        y = yb + grid.hy * rng.uniform(-3.5, 3.5, n)
        edge = [[0.9, yb], [0.0, yb], [1.3, np.nextafter(yb, 0.0)], [grid.lx * 0.999, yb]]
    return np.vstack([np.column_stack([x, y]), edge, rng.uniform(0, 1, (6, 2)) * [LX, LY]])


def relerr(a, b):
    scale = max(np.abs(b).max(), 1e-300)
    return np.abs(a - b).max() / scale


def check(layout, comm, log):
    """Return the number of failed comparisons on this rank for one process layout."""
    par = MACGrid(LX, LY, NX, NY, proc_sizes=layout)
    ser = MACGrid(LX, LY, NX, NY, comm=PETSc.COMM_SELF)
    X = markers(par)
    F = np.random.default_rng(11).standard_normal(X.shape)
    fu = lambda x, y: np.sin(2.0 * x) * np.cos(3.0 * y) + y  # noqa: E731
    fv = lambda x, y: np.cos(1.5 * x) * np.sin(2.5 * y) - x  # noqa: E731
    fails = 0
    for name in sorted(KERNELS):
        for interp in ("delta", "bilinear"):
            tp = Transfer(par, kernel=name, interpolation=interp)
            ts = Transfer(ser, kernel=name, interpolation=interp)
            owners = comm.allreduce(tp.owned_mask(X).astype(int), op=MPI.SUM)
            if not np.all(owners == 1):
                log(f"{layout} {name}: markers without exactly one owner")
                fails += 1
            # spreading: every rank sums all markers into its owned faces in marker
            # order, so the distributed result equals the one-rank result bit for bit;
            # the ghosted reference path (ADD_VALUES) up to summation order
            ref = [ser.gather(b) for b in
                   ts.spread(X, F, ser.create_vec(), ser.create_vec())]
            for a, b in zip(tp.spread(X, F, par.create_vec(), par.create_vec()), ref):
                if not np.array_equal(par.gather(a), b):
                    e = relerr(par.gather(a), b)
                    log(f"{layout} {name}: spread differs from one rank, relative {e:.3g}")
                    fails += 1
            for a, b in zip(tp.spread_ghosted(X, F, par.create_vec(), par.create_vec()),
                            ref):
                e = relerr(par.gather(a), b)
                if e > RTOL:
                    log(f"{layout} {name}: spread_ghosted differs, relative {e:.3g}")
                    fails += 1
            # interpolation: one owner per marker, so equal to round-off of one sum
            Up = tp.interpolate(ghosted_field(par, "u", fu), ghosted_field(par, "v", fv), X)
            Us = ts.interpolate(ghosted_field(ser, "u", fu), ghosted_field(ser, "v", fv), X)
            e = relerr(Up, Us)
            if e > RTOL:
                log(f"{layout} {name}/{interp}: interpolation differs, relative {e:.3g}")
                fails += 1
            U0 = comm.bcast(Up, root=0)
            if not np.array_equal(U0, Up):
                log(f"{layout} {name}/{interp}: ranks disagree on marker velocities")
                fails += 1
    return fails


def checks(comm, log):
    return sum(check(layout, comm, log) for layout in ((2, 1), (1, 2)))


if __name__ == "__main__":
    two_ranks.run("ib_transfer_check", checks)
