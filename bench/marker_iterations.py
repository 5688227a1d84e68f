"""Iterations of the marker solve against the number of boundary markers and the grid:
the bound the marker solve must keep as clots and grids grow.

    .venv/bin/python bench/marker_iterations.py                 # -> docs/benchmarks/marker_iterations.md
    .venv/bin/python bench/marker_iterations.py --grids 500x100 --beads 100,500   # a look

The thesis clot (Re 346, factor 1e5, developed Poiseuille inflow) with ``clot.n_boundary``
boundary beads (the markers, or markers along their edges at most half a cell apart where
the beads are sparser than a cell; the interior made coarser with the count, so that the
interior stays near 5,000 beads), dt at most 1e-3 and advective CFL 0.5, for each
``clot.implicit_solver`` of ``--solvers``: 'dense' (GMRES preconditioned with the lagged
inverse of the dense system, its N read off the projection's lattice Green's function)
and 'krylov' (GMRES preconditioned with the local overlap alpha J J^T).  Each case runs
in its own process: the first step (no earlier solutions: a zero start) and ``--steps``
more; GMRES iterations (one projection each) per step, and the wall time of a step.  A
step's first direction comes from the last steps' solutions, so the first step is
reported apart (with the dense mode's first build of N and of its inverse in it).
"""
from __future__ import annotations

import argparse
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance
from worker import run_worker

ROOT = Path(__file__).resolve().parents[1]


def overrides(grid, nb, solver="krylov"):
    nx, ny = (int(v) for v in grid.split("x"))
    h = 1.0 / ny
    dt = min(1e-3, 0.5 * h / 1.5)
    # beads sparser than a cell (the semi-ellipse's arc is about 0.785 long): markers
    # along the edges instead, at most half a cell apart
    spacing = ["clot.marker_spacing=0.5"] if 0.785 / nb > h else []
    return spacing + [f"domain.nx={nx}", f"domain.ny={ny}", f"time.dt={dt:.6g}",
            f"clot.n_boundary={nb}", f"clot.interior_spacing={max(2.0, 0.007 * nb):.4g}",
            f"clot.implicit_solver={solver}", "flow.inflow=poiseuille", "output.plots=false",
            "time.check_stability=false"]


def worker(spec):
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("thesis_re346_f1e5", spec["overrides"]))
    imp = sim.integrator.coupling("clot").marker_solve
    its, times = [], []
    for _ in range(spec["steps"] + 1):
        t = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t)
        its.append(int(imp.iterations))
    print("RESULT " + json.dumps(dict(
        markers=int(imp.n), beads=int(sim.clot.net.n_beads), its=its,
        ms=[1e3 * t for t in times], rebuilds=int(imp.rebuilds))), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="500x100,1000x200,2000x400,4000x800")
    ap.add_argument("--beads", default="100,500,2000,5000")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--solvers", default="dense,krylov")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "marker_iterations.md"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(json.loads(a.worker))
    rows = []
    for solver, grid, nb in ((s, g, int(b)) for s in a.solvers.split(",")
                             for g in a.grids.split(",") for b in a.beads.split(",")):
        spec = dict(overrides=overrides(grid, nb, solver), steps=a.steps)
        t0 = time.perf_counter()
        r = run_worker(__file__, spec, ROOT)
        r.update(grid=grid, nb=nb, solver=solver, wall=time.perf_counter() - t0)
        rows.append(r)
        print(grid, nb, {k: v for k, v in rows[-1].items() if k not in ("ms",)},
              flush=True)
    commit = provenance.commit()
    L = ["# Marker solve: iterations against markers and grid", "",
         f"Made by `bench/marker_iterations.py --grids {a.grids} --beads {a.beads} "
         f"--steps {a.steps} --solvers {a.solvers}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit "
         f"{commit}, 1 rank (a shared 2-core machine: times are indicative).", "",
         "| solver | grid | boundary beads | beads | first step: iterations | first step: s "
         "| next steps: mean | max | last half: mean | rebuilds | ms / step (next steps, "
         "median) |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            L.append(f"| {r['solver']} | {r['grid']} | {r['nb']} | error: {r['error']} "
                     "| | | | | | | |")
            continue
        nxt = r["its"][1:]
        late = nxt[len(nxt) // 2:]
        L.append(f"| {r['solver']} | {r['grid']} | {r['markers']} | {r['beads']:,} | "
                 f"{r['its'][0]} | {r['ms'][0] / 1e3:.1f} | {np.mean(nxt):.1f} | {max(nxt)} | "
                 f"{np.mean(late):.1f} | {r['rebuilds']} | {np.median(r['ms'][1:]):.0f} |")
    L.append("")
    for solver in a.solvers.split(","):
        ok = [r for r in rows if "error" not in r and r["solver"] == solver]
        if ok:
            means = [np.mean(r["its"][1 + (len(r["its"]) - 1) // 2:]) for r in ok]
            worst = max(max(r["its"][1:]) for r in ok)
            L.append(f"{solver}: mean iterations over the last half of the steps "
                     f"{min(means):.1f} to {max(means):.1f} across the table (spread "
                     f"{100 * (max(means) / min(means) - 1):.0f} %); the most in one step "
                     f"after the first: {worst}.")
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
