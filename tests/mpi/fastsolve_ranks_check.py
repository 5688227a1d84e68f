"""Run under mpiexec -n P (P >= 2): both parallel paths of the fast-transform solver.

For the u, v and p operators on grids with square and non-square cells, and for each of
the partition (spike) and the transpose path, the solve of a seeded random right-hand
side must leave a residual ||A x - b|| below 1e-11 ||b|| with the assembled matrix, equal
the other path's solution to round-off, and equal the one-rank solve of the same
right-hand side (gathered).  With 3 or more ranks a middle rank has both neighbours.
Prints OK on rank 0 and exits 0, else exits 1 on every rank.
"""
import sys

import numpy as np
from petsc4py import PETSc

from clot_petsc.fluid import operators as ops
from clot_petsc.fluid.fastsolve import FastTransformPC
from clot_petsc.grid import MACGrid


def operators(g):
    return {"u": ops.laplacian_u(g, 1.0, -0.3, weighted=True),
            "v": ops.laplacian_v(g, 1.0, -0.3, dummy_diag=1.0),
            "p": ops.neg_laplacian_p(g)}


def solve(g, op, parallel, rhs_global):
    """Solve with the fast PC on g for the global (ny, nx) right-hand side; gather x."""
    pc = FastTransformPC(g, op, parallel=parallel)
    b, x, r = g.create_vec(), g.create_vec(), g.create_vec()
    o = g.owned
    g.owned_array(b)[...] = rhs_global[o.ys:o.ye, o.xs:o.xe]
    pc.apply(None, b, x)
    A = ops.assemble(g, op)
    A.mult(x, r)
    r.axpy(-1.0, b)
    return pc.parallel, r.norm() / b.norm(), g.gather(x)


def main():
    world = PETSc.COMM_WORLD
    P, rank = world.getSize(), world.getRank()
    assert P >= 2, "run me on 2 or more ranks"
    failures = []
    for dims in ((5.0, 1.0, 40, 8), (2.0, 1.0, 12, 20), (5.0, 1.0, 250, 50)):
        g = MACGrid(*dims, comm=world)
        gs = MACGrid(*dims, comm=PETSc.COMM_SELF)
        rhs = np.random.default_rng(7).standard_normal((dims[3], dims[2]))
        for name in ("u", "v", "p"):
            if name == "v":
                rhs[-1] = 0.0   # the dummy row of v
            _, res_s, xs = solve(gs, operators(gs)[name], "auto", rhs)
            for parallel in ("partition", "transpose"):
                used, res, x = solve(g, operators(g)[name], parallel, rhs)
                diff = np.abs(x - xs).max() / np.abs(xs).max()
                if rank == 0:
                    print(f"{dims[2]:4d}x{dims[3]:<3d} {name} {used:9s} residual {res:.1e} "
                          f"vs 1 rank {diff:.1e}")
                if used != parallel or res > 1e-11 or diff > 1e-11:
                    failures.append((dims, name, parallel, used, res, diff))
    if rank == 0:
        print("OK" if not failures else f"FAILED {failures}")
    sys.exit(0 if not failures else 1)


main()
