"""Run under mpiexec -n 2: the same flow on the 2-rank grid and on one rank must agree.

Exercises the manufactured solution (advection, viscosity, projection, forcing) with each
solver family; the fast-transform solver's all-to-all transposes included.
Exits 1 (on every rank) if any field differs by more than the solver tolerance.
"""
import sys

import numpy as np
from petsc4py import PETSc

from clot_petsc.fluid.stepper import Stepper
from clot_petsc.grid import MACGrid
from clot_petsc.verification import ManufacturedFlow


def run(comm, solver, scheme):
    g = MACGrid(2.0, 1.0, 40, 14, comm=comm)
    m = ManufacturedFlow(50.0, 2.0, 1.0)
    st = Stepper(g, 50.0, 0.01, m, scheme=scheme, pressure_solver=solver,
                 velocity_solver=solver, rtol=1e-12)
    m.set_initial(g, st.u, st.v)
    f = m.forcing(g)
    for _ in range(20):
        st.step(f)
    return [g.gather(x) for x in (st.u, st.v, st.p)]


def main():
    world = PETSc.COMM_WORLD
    assert world.getSize() == 2, "run me on 2 ranks"
    worst = 0.0
    for solver in ("fft", "amg", "direct"):
        for scheme in ("chorin", "ab2cn"):
            par = run(world, solver, scheme)
            ser = run(PETSc.COMM_SELF, solver, scheme)
            diff = max(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)
                       for a, b in zip(par, ser))
            worst = max(worst, diff)
            if world.getRank() == 0:
                print(f"{solver:7s} {scheme:7s} max relative difference {diff:.2e}")
    ok = worst < 1e-9
    if world.getRank() == 0:
        print("OK" if ok else "MISMATCH")
    sys.exit(0 if ok else 1)


main()
