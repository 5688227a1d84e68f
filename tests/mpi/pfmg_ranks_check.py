"""Run under mpiexec -n 2: the pfmg family on 2 ranks equals the 1-rank run.

Start-up Poiseuille (against its exact series too) and the manufactured flow, with the
grid split along x (the default) and along y; rtol 1e-12, so the runs must agree to
about that.  Exits 1 (on every rank) if any field differs by more than 1e-9.
"""
import sys

import numpy as np
from petsc4py import PETSc

from clot_petsc.fluid.inflow import make_inflow
from clot_petsc.fluid.stepper import Stepper
from clot_petsc.grid import MACGrid
from clot_petsc.verification import ManufacturedFlow


def run(comm, problem, proc_sizes=None):
    if problem == "poiseuille":
        g = MACGrid(2.0, 1.0, 24, 16, comm=comm, proc_sizes=proc_sizes)
        flow = make_inflow("startup_poiseuille", 1.0, 1.0)
        dt, steps, Re = 1e-3, 100, 1.0
    else:
        g = MACGrid(2.0, 1.0, 40, 14, comm=comm, proc_sizes=proc_sizes)
        flow = ManufacturedFlow(50.0, 2.0, 1.0)
        dt, steps, Re = 0.01, 20, 50.0
    st = Stepper(g, Re, dt, flow, scheme="ab2cn", pressure_solver="pfmg",
                 velocity_solver="pfmg", rtol=1e-12)
    force = None
    if problem == "manufactured":
        flow.set_initial(g, st.u, st.v)
        force = flow.forcing(g)
    for _ in range(steps):
        st.step(force)
    fields = [g.gather(x) for x in (st.u, st.v, st.p)]
    err = None
    if problem == "poiseuille":
        y = (np.arange(g.ny) + 0.5) * g.hy
        err = np.abs(fields[0] - flow(st.t, y)[:, None]).max()
    return fields, err


def main():
    world = PETSc.COMM_WORLD
    assert world.getSize() == 2, "run me on 2 ranks"
    worst = 0.0
    for problem in ("poiseuille", "manufactured"):
        ser, err = run(PETSc.COMM_SELF, problem)
        for split in ((2, 1), (1, 2)):
            par, perr = run(world, problem, split)
            diff = max(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
                       for a, b in zip(par, ser))
            worst = max(worst, diff)
            if world.getRank() == 0:
                extra = f"; error against the exact series {perr:.3e}" if perr is not None else ""
                print(f"{problem:12s} split {split}: max relative difference {diff:.2e}{extra}")
            if perr is not None and abs(perr - err) > 1e-6 * err:
                worst = max(worst, 1.0)
    ok = worst < 1e-9
    if world.getRank() == 0:
        print("OK" if ok else "MISMATCH")
    sys.exit(0 if ok else 1)


main()
