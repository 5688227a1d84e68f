"""Marker-work benchmarks: delta spreading/interpolation of many markers, and the
per-phase profile of the thesis clot step (marker work against the fluid step).

    .venv/bin/python bench/markers.py                    # -> docs/benchmarks/markers_1rank.json
    run/mpiexec -n 2 .venv/bin/python bench/markers.py --clot-only --ranks-label 2
    .venv/bin/python bench/markers.py --report           # the JSONs -> markers.md

Spreading and interpolation: N random markers in the 250 x 50 channel (away from the
walls), Peskin 4-point, one rank; median of repeated calls, each of which builds J at the
markers and applies it (J^T F, or J u from the owned block of the ghosted arrays).  Clot step: the default
scene (thesis Re 346, factor 1e5, implicit coupling) for 300 steps after 20 warm-up
steps; the fluid phases are the stepper's timers, the marker phases the clot model's.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def bench_transfer(n, reps=5):
    from clot_petsc.grid import MACGrid
    from clot_petsc.ib.transfer import Transfer
    g = MACGrid(5.0, 1.0, 250, 50)
    tr = Transfer(g, "peskin4")
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0.2, 4.8, n), rng.uniform(0.1, 0.9, n)])
    F = rng.standard_normal((n, 2))
    fu, fv = g.create_vec(), g.create_vec()
    UL = np.ascontiguousarray(rng.standard_normal(g.ghosted.shape))
    VL = np.ascontiguousarray(rng.standard_normal(g.ghosted.shape))
    ts, ti = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        tr.spread(X, F, fu, fv)
        t1 = time.perf_counter()
        tr.interpolate(UL, VL, X)
        t2 = time.perf_counter()
        ts.append(t1 - t0)
        ti.append(t2 - t1)
    return statistics.median(ts) * 1e3, statistics.median(ti) * 1e3


def bench_clot(steps=300, warm=20):
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("thesis_re346_f1e5"))
    for _ in range(warm):
        sim.step()
    sim.stepper.timers.clear()
    sim.integrator.timers.clear()
    sim.integrator.coupling("clot").marker_solve.timers.clear()
    sim.grid.comm.tompi4py().Barrier()
    t0 = time.perf_counter()
    for _ in range(steps):
        sim.step()
    wall = (time.perf_counter() - t0) / steps * 1e3
    fluid = {k: v / steps * 1e3 for k, v in sim.stepper.timers.items()}
    clot = {k: v / steps * 1e3 for k, v in sim.integrator.timers.items()}
    # 'clot spread' runs inside the stepper's 'advection' phase, and the implicit
    # coupling's extra projection (a pressure solve) inside 'clot implicit': both are
    # reported on their own and the report moves them to where they belong
    ib = {k: v / steps * 1e3 for k, v in sim.integrator.coupling("clot").marker_solve.timers.items()}
    return dict(ms_per_step=wall, fluid=fluid, clot=clot, ib=ib, ranks=sim.grid.size,
                beads=int(sim.clot.net.n_beads), boundary=int(len(sim.clot.moving())),
                rebuilds=int(sim.integrator.coupling("clot").marker_solve.rebuilds))


def report():
    """docs/benchmarks/markers.md from the 1- and 2-rank JSON results."""
    B = ROOT / "docs" / "benchmarks"
    d1 = json.loads((B / "markers_1rank.json").read_text())
    d2 = json.loads((B / "markers_2rank.json").read_text())
    L = ["# Marker work: spreading, interpolation, and the clot step", "",
         f"Made by `bench/markers.py` (see its docstring for the commands) on "
         f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, 2-core Xeon, PETSc 3.18.  Raw "
         "numbers: `markers_1rank.json`, `markers_2rank.json`.", "",
         "## Spreading and interpolating N markers (Peskin 4-point, 250 x 50 grid, 1 rank)",
         "", "| markers | spread ms | interpolate ms |", "|---|---|---|"]
    for n, (sp_ms, in_ms) in d1["transfer"].items():
        L.append(f"| {int(n):,} | {sp_ms:.3g} | {in_ms:.3g} |")
    L += ["", "## The thesis clot step (Re 346, factor 1e5, implicit coupling; "
          "ms per step, mean over 300 steps)", "", "| phase | 1 rank | 2 ranks |",
          "|---|---|---|"]
    c1, c2 = d1["clot"], d2["clot"]
    for group in ("fluid", "clot", "ib"):
        for k in c1[group]:
            L.append(f"| {k} | {c1[group][k]:.3f} | {c2[group][k]:.3f} |")

    def split(c):
        """(fluid step proper, marker work, extra projection) in ms per step."""
        spread, proj = c["clot"].get("clot spread", 0.0), c["ib"].get("ib projection", 0.0)
        fluid = sum(c["fluid"].values()) - spread
        marker = (sum(v for k, v in c["clot"].items()) - proj
                  - c["clot"].get("clot diagnostics", 0.0))
        return fluid, marker, proj
    (f1, m1, p1), (f2, m2, p2) = split(c1), split(c2)
    L += [f"| **fluid step proper** (fluid phases less 'clot spread') | {f1:.3f} | {f2:.3f} |",
          f"| **marker work** (clot phases less 'ib projection' and 'clot diagnostics') "
          f"| {m1:.3f} | {m2:.3f} |",
          f"| **implicit coupling's extra projection** ('ib projection') | {p1:.3f} | "
          f"{p2:.3f} |",
          f"| **whole step (wall)** | {c1['ms_per_step']:.3f} | {c2['ms_per_step']:.3f} |", "",
          f"Network: {c1['beads']} beads, {c1['boundary']} on the boundary.  'advection' "
          "includes 'clot spread' (spreading the explicit force, called from inside the "
          "stepper); 'clot implicit' includes 'ib projection', the grid work of the "
          "implicit force's correction (its pressure solve, its addition to the flow).  "
          "The marker work is what the 25 % target covers "
          "(forces, spreading, interpolation, equilibrium, topology; the per-step "
          "diagnostics apart); the extra projection "
          "is a fluid solve that the stable coupling adds, shown on its own line.", "",
          f"Marker work / fluid step: {100 * m1 / f1:.0f} % on 1 rank (target 25 %); with "
          f"the extra projection {100 * (m1 + p1) / f1:.0f} %.  "
          f"10,000 steps on 2 ranks: {c2['ms_per_step'] * 10:.1f} s from this profile "
          "(target 20 s; the Python timers of this profile include their own overhead)."]
    L += ["", "The whole thesis case as users run it, 10,000 steps on 2 ranks, and its "
          "per-phase profile from PETSc's log stages: `fullrun.md` (`bench/fullrun.py`)."]
    (B / "markers.md").write_text("\n".join(L) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--clot-only", action="store_true")
    ap.add_argument("--ranks-label", default="1")
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args()
    if a.report:
        return report()
    from mpi4py import MPI
    rank = MPI.COMM_WORLD.Get_rank()
    res = {}
    if not a.clot_only:
        res["transfer"] = {n: bench_transfer(n) for n in (1000, 10000, 100000)}
    res["clot"] = bench_clot()
    if rank != 0:
        return
    out = ROOT / "docs" / "benchmarks" / f"markers_{a.ranks_label}rank.json"
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
