"""Compose the parts a scene asks for and run the time loop.

A flow-only scene builds the grid, the inflow and the stepper -- nothing else is imported
or constructed (``clot_petsc.clot`` and ``clot_petsc.ib`` stay unimported).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .errors import SimulationError
from .fluid.inflow import make_inflow
from .fluid.stepper import Stepper
from .grid import MACGrid
from .io.console import log
from .io.fields import write_fields
from .scene import to_toml


def choose_solvers(scene, grid):
    """Resolve ``auto`` solver families (see docs/benchmarks.md for the measurements).

    The fast-transform solver is exact and was the fastest at every measured size on 1
    and 2 ranks; it needs the default x-only process layout, which every grid here has.
    """
    fam = {}
    for which in ("pressure", "velocity"):
        choice = scene["solver"][which]
        fam[which] = ("fft" if grid.proc_sizes[1] == 1 else "amg") if choice == "auto" else choice
    return fam


class Simulation:
    """A run of one resolved scene.

    Parameters
    ----------
    scene : dict
        Resolved scene (see :mod:`clot_petsc.scene`).
    comm : PETSc.Comm, optional
    """

    def __init__(self, scene, comm=None):
        self.scene = scene
        d, fl, tm = scene["domain"], scene["flow"], scene["time"]
        self.grid = MACGrid(d["lx"], d["ly"], d["nx"], d["ny"], comm=comm)
        self.inflow = make_inflow(fl["inflow"], fl["Re"], d["ly"], fl["mean_speed"],
                                  fl["pulse_amplitude"], fl["pulse_frequency"])
        self.solvers = choose_solvers(scene, self.grid)
        self.stepper = Stepper(self.grid, fl["Re"], tm["dt"], self.inflow, scheme=tm["scheme"],
                               upwind=fl["upwind"], pressure_solver=self.solvers["pressure"],
                               velocity_solver=self.solvers["velocity"],
                               rtol=scene["solver"]["rtol"])
        if fl["inflow"] in ("poiseuille", "uniform"):  # steady inflow: start developed
            self.grid.set_from_function(self.stepper.u, "u", lambda X, Y: self.inflow(0.0, Y))

    # ------------------------------------------------------------------ checks
    def check_health(self):
        """Stop with a diagnostic if the flow is no longer finite or violates CFL badly."""
        g, st = self.grid, self.stepper
        comm = g.comm.tompi4py()
        local = {}
        for name, vec in (("u", st.u), ("v", st.v)):
            a = g.owned_array(vec)
            bad = ~np.isfinite(a)
            if bad.any():
                j, i = np.argwhere(bad)[0]
                local[name] = (math.inf, i + g.owned.xs, j + g.owned.ys)
            else:
                k = np.unravel_index(np.argmax(np.abs(a)), a.shape)
                local[name] = (float(abs(a[k])), k[1] + g.owned.xs, k[0] + g.owned.ys)
        for name in ("u", "v"):
            m, i, j = max(comm.allgather(local[name]))
            if not math.isfinite(m):
                raise SimulationError(f"step {st.step_count}: {name} is not finite at cell "
                                      f"(i={i}, j={j}) x={(i + 0.5) * g.hx:.4g}, "
                                      f"y={(j + 0.5) * g.hy:.4g}")
            local[name] = (m, i, j)
        umax, vmax = local["u"][0], local["v"][0]
        cfl = st.dt * (umax / g.hx + vmax / g.hy)
        if cfl > 5.0:
            m, i, j = max(local.values())
            raise SimulationError(f"step {st.step_count}: advective CFL = {cfl:.3g} (limit ~1) "
                                  f"with |vel| = {m:.3g} at cell (i={i}, j={j}); the run "
                                  f"has blown up; reduce time.dt")
        return cfl

    # ------------------------------------------------------------------ loop
    def run(self, outdir, steps=None):
        """Advance ``steps`` (default: the scene's) and write results into ``outdir``."""
        st, g = self.stepper, self.grid
        steps = self.scene["time"]["steps"] if steps is None else steps
        out = Path(outdir)
        rank = g.rank
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)
            (out / "scene.toml").write_text(to_toml(self.scene))
        g.comm.tompi4py().Barrier()
        every = self.scene["output"]["interval"]
        progress = self.scene["output"]["progress"]
        t0 = time.perf_counter()
        cfl = 0.0
        for n in range(1, steps + 1):
            st.step()
            if n % 10 == 0 or n == steps:
                cfl = self.check_health()
            if every and n % every == 0:
                self.write(out / f"fields_{st.step_count:06d}.h5")
            if progress and (n % progress == 0 or n == steps):
                el = time.perf_counter() - t0
                rate = n / el if el > 0 else float("inf")
                log.info(f"step {st.step_count:7d}  t = {st.t:.4f}  {rate:8.1f} steps/s  "
                         f"ETA {(steps - n) / rate:6.1f} s  CFL {cfl:.3f}  "
                         f"its u/v/p {st.iterations['u']}/{st.iterations['v']}/"
                         f"{st.iterations['p']}")
        wall = time.perf_counter() - t0
        self.write(out / "fields_final.h5")
        summary = {"steps": st.step_count, "t": st.t, "wall_seconds": wall,
                   "ranks": g.size, "solvers": self.solvers,
                   "max_divergence": float(g.comm.tompi4py().allreduce(
                       np.abs(st.divergence()).max(), op=MPI.MAX))}
        if rank == 0:
            (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def write(self, path):
        st = self.stepper
        write_fields(path, self.grid, {"u": st.u, "v": st.v, "p": st.p},
                     attrs={"t": st.t, "step": st.step_count, "scene": to_toml(self.scene)},
                     inflow=self.inflow, t=st.t)
