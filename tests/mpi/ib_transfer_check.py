"""Spread and interpolate across a subdomain boundary; compare with one rank.

Run as ``run/mpiexec -n 2 python tests/mpi/ib_transfer_check.py`` (tests/test_ib_parallel.py
does).  For the process layouts (2, 1) and (1, 2), every kernel and both interpolations,
markers straddling the rank boundary are spread and interpolated on the distributed grid
and on a one-rank copy (PETSc.COMM_SELF) on every rank.  Any difference at all in the
spread forces (every rank sums all markers in marker order), beyond 1e-12 relative
against the numpy reference spreading (tests/reference_kernels.py), in the
interpolation (delta: the ranks' partial sums of J u) or in the adjointness of spreading
and delta interpolation on the distributed grid, any difference between the ranks'
interpolated velocities, or a marker without exactly one owner (bilinear) makes every
rank exit with status 1.
"""
import os
import sys

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from clot_petsc.grid import MACGrid
from clot_petsc.ib import KERNELS, Transfer

import two_ranks   # (tests/mpi: the scripts' common frame)

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import reference_kernels as ref  # noqa: E402  (tests/: the numpy reference)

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
    gh, o = par.ghosted, par.owned
    owned = (slice(o.ys - gh.ys, o.ye - gh.ys), slice(o.xs - gh.xs, o.xe - gh.xs))
    UP, VP = ghosted_field(par, "u", fu), ghosted_field(par, "v", fv)
    US, VS = ghosted_field(ser, "u", fu), ghosted_field(ser, "v", fv)
    for name in sorted(KERNELS):
        want = ref.spread(X, F, ser, name)
        for interp in ("delta", "bilinear"):
            tp = Transfer(par, kernel=name, interpolation=interp)
            ts = Transfer(ser, kernel=name, interpolation=interp)
            if interp == "bilinear":
                mine = tp._locate(X)
                if not np.array_equal(mine, ref.owned_mask(X, par)):
                    log(f"{layout}: owner mask differs from the reference")
                    fails += 1
                owners = comm.allreduce(mine.astype(int), op=MPI.SUM)
                if not np.all(owners == 1):
                    log(f"{layout}: markers without exactly one owner")
                    fails += 1
            # spreading: every rank sums all markers into its owned faces in marker
            # order, so the distributed result equals the one-rank result bit for bit
            ref1 = [ser.gather(b) for b in
                    ts.spread(X, F, ser.create_vec(), ser.create_vec())]
            dist = tp.spread(X, F, par.create_vec(), par.create_vec())
            for a, b, c in zip(dist, ref1, want):
                a = par.gather(a)
                if not np.array_equal(a, b):
                    log(f"{layout} {name}: spread differs from one rank, "
                        f"relative {relerr(a, b):.3g}")
                    fails += 1
                e = relerr(a, c)
                if e > RTOL:
                    log(f"{layout} {name}: spread differs from the reference, "
                        f"relative {e:.3g}")
                    fails += 1
            # interpolation: delta sums the ranks' terms (round-off of the sum order),
            # bilinear has one owner per marker
            Up = tp.interpolate(UP, VP, X)
            Us = ts.interpolate(US, VS, X)
            e = relerr(Up, Us)
            if e > RTOL:
                log(f"{layout} {name}/{interp}: interpolation differs, relative {e:.3g}")
                fails += 1
            U0 = comm.bcast(Up, root=0)
            if not np.array_equal(U0, Up):
                log(f"{layout} {name}/{interp}: ranks disagree on marker velocities")
                fails += 1
            if interp == "delta":   # <J^T F / (hx hy), u> hx hy = <F, J u>
                power = comm.allreduce(
                    sum(float((par.owned_array(a) * L[owned]).sum())
                        for a, L in zip(dist, (UP, VP))), op=MPI.SUM) * par.hx * par.hy
                e = abs(power - float((F * Up).sum())) / np.abs(F * Up).sum()
                if e > RTOL:
                    log(f"{layout} {name}: spread and interpolation not adjoint, {e:.3g}")
                    fails += 1
    return fails


def checks(comm, log):
    return sum(check(layout, comm, log) for layout in ((2, 1), (1, 2)))


if __name__ == "__main__":
    two_ranks.run("ib_transfer_check", checks)
