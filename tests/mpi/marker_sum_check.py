"""The implicit coupling's marker-space sums on 2 ranks: broadcast from the one rank that
holds all of J's columns, summed where the clot straddles the ranks; both as on one rank.

Run as ``run/mpiexec -n 2 python tests/mpi/marker_sum_check.py`` (tests/test_ib_parallel.py
does).  clot_quick with its clot on rank 1's side (cx = 3.5: J (u, v) has terms on rank 1
only, so ``ImplicitForce`` broadcasts from it) and across the subdomain boundary (cx =
2.5: both ranks hold terms, an Allreduce), 8 steps each, on the distributed grid and on a
one-rank copy (PETSc.COMM_SELF) on every rank.  The beads must agree with the one-rank
run to 1e-12 of the clot's size and be identical on both ranks; any failure makes every
rank exit with status 1.
"""
import numpy as np
from petsc4py import PETSc

from clot_petsc import scene as sc
from clot_petsc.simulation import Simulation

import two_ranks   # (tests/mpi: the scripts' common frame)

CASES = ((3.5, 1), (2.5, None))   # (clot centre, the rank expected to broadcast)


def check(cx, root, comm, log):
    scene = sc.resolve("clot_quick", [f"clot.cx={cx}", "flow.inflow=poiseuille"])
    two = Simulation(scene, comm=PETSc.COMM_WORLD)
    one = Simulation(scene, comm=PETSc.COMM_SELF)
    for _ in range(8):
        two.step()
        one.step()
    fails = 0
    got = two.integrator.coupling("clot").marker_solve._sum_root
    if got != root:
        log(f"cx={cx}: the marker sums' root is {got}, expected {root}")
        fails += 1
    X2, X1 = two.clot.net.X, one.clot.net.X
    err = np.abs(X2 - X1).max()
    if not err <= 1e-12 * np.abs(X1).max():
        log(f"cx={cx}: beads differ from one rank's by {err:.3e}")
        fails += 1
    other = comm.sendrecv(X2, dest=1 - comm.rank, source=1 - comm.rank)
    if not np.array_equal(other, X2):
        log(f"cx={cx}: the ranks' beads differ")
        fails += 1
    return fails


def checks(comm, log):
    return sum(check(cx, root, comm, log) for cx, root in CASES)


if __name__ == "__main__":
    two_ranks.run("marker_sum_check", checks)
