"""Parallel scaling with a clot: strong scaling at 1000x200 and 2000x400, weak
scaling, per-phase times, efficiency, and equality of results across rank counts.

Each configuration is a worker process under run/mpiexec -n P (P = 1, 2; and 4 with
--oversubscribe for correctness only, timings then meaningless on 2 cores).  The scene is
the thesis case with the clot's boundary beads kept at half a cell apart on every grid
(n_boundary grows with the grid); developed Poiseuille inflow; WARM warm-up steps (the
marker mobility N is built there) then STEPS timed steps.

    .venv/bin/python bench/scaling.py          # -> docs/benchmarks/scaling.{md,csv}
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance

ROOT = Path(__file__).resolve().parents[1]
WARM, STEPS = 3, 20
#: interleaved repeats of the 1- and 2-rank runs (the 4-rank and weak runs: once)
REPEATS = 3


def overrides(nx, ny):
    h = 5.0 / nx
    nb = max(100, math.ceil(0.72 / (0.5 * h)))  # half-ellipse perimeter ~0.72
    return [f"domain.nx={nx}", f"domain.ny={ny}", f"clot.n_boundary={nb}",
            "flow.inflow=poiseuille", "output.plots=false"]


def worker(nx, ny, out):
    from mpi4py import MPI
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    comm = MPI.COMM_WORLD
    sim = Simulation(sc.resolve("thesis_re346_f1e5", overrides(nx, ny)))
    t0 = time.perf_counter()
    for _ in range(WARM):
        sim.step()
    warm = time.perf_counter() - t0
    sim.stepper.timers.clear()
    sim.integrator.timers.clear()
    if getattr(sim.integrator.coupling("clot"), "marker_solve", None) is not None:
        sim.integrator.coupling("clot").marker_solve.timers.clear()
    times = []
    for _ in range(STEPS):
        comm.Barrier()
        t = time.perf_counter()
        sim.step()
        comm.Barrier()
        times.append(time.perf_counter() - t)
    imp = sim.integrator.coupling("clot").marker_solve.timers if getattr(sim.integrator.coupling("clot"), "marker_solve", None) is not None else {}
    phases = {k: v / STEPS * 1e3 for k, v in {**sim.stepper.timers, **sim.integrator.timers,
                                                 **imp}.items()}
    if comm.Get_rank() == 0:
        np.save(out, sim.clot.net.X)
        print("RESULT " + json.dumps(dict(nx=nx, ny=ny, ranks=comm.Get_size(),
                                         median_ms=float(np.median(times)) * 1e3,
                                         warm_s=warm, phases=phases,
                                         beads=int(sim.clot.net.n_beads),
                                         boundary=int(len(sim.clot.moving())))), flush=True)


def run(nx, ny, P, tmp):
    out = tmp / f"X_{nx}x{ny}_{P}.npy"
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(P), sys.executable, __file__, "--worker",
           str(nx), str(ny), str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not line:
        raise SystemExit(f"worker failed: {p.stderr[-2000:]}")
    r = json.loads(line[0][7:])
    r["X"] = np.load(out)
    return r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", nargs=3)
    a = ap.parse_args()
    if a.worker:
        return worker(int(a.worker[0]), int(a.worker[1]), a.worker[2])
    tmp = ROOT / "results" / "scaling"
    tmp.mkdir(parents=True, exist_ok=True)
    rows = []
    configs = [(1000, 200, 1), (1000, 200, 2), (1000, 200, 4), (2000, 400, 1), (2000, 400, 2),
               (2000, 400, 4), (1440, 288, 2)]
    # the last: weak-scaling partner of 1000x200 on 1 rank (207,360 cells per rank against
    # 200,000: square cells and an FFT-friendly ny; 1414x283 had a prime ny = 283, whose
    # transforms pocketfft does by Bluestein's algorithm: its velocity solves took 42.7 ms
    # on 2 ranks against 6.2 ms for 1000x200 on 1 rank, the same cells per rank)
    # this VM's speed drifts by up to 2x from minute to minute: the 1- and 2-rank runs
    # are repeated REPEATS times, interleaved (1, 2, 1, 2, ...), and each repeat's speedup
    # is its own 1-rank time over its own 2-rank time; the table shows medians
    reps = {}
    for rep in range(REPEATS):
        for nx, ny, P in configs:
            if rep and P not in (1, 2) or rep and (nx, ny) == (1440, 288):
                continue
            r = run(nx, ny, P, tmp)
            reps.setdefault((nx, ny, P), []).append(r)
            print(rep, {k: v for k, v in r.items() if k != "X"}, flush=True)
    res = {}
    for key, rs in reps.items():
        r = dict(rs[len(rs) // 2])   # phases and X of one repeat; times: medians
        r["median_ms"] = float(np.median([x["median_ms"] for x in rs]))
        r["all_ms"] = [x["median_ms"] for x in rs]
        res[key] = r
    speedups = {(nx, ny): [a["median_ms"] / b["median_ms"] for a, b in
                           zip(reps[(nx, ny, 1)], reps[(nx, ny, 2)])]
                for nx, ny in ((1000, 200), (2000, 400))}
    for (nx, ny, P), r in res.items():
        base = res[(nx, ny, 1)] if (nx, ny, 1) in res else None
        diff = float(np.abs(r["X"] - base["X"]).max()) if base else float("nan")
        sp = (float(np.median(speedups[(nx, ny)])) if P == 2 and (nx, ny) in speedups else
              base["median_ms"] / r["median_ms"] if base else float("nan"))
        ph = r["phases"]
        fluid = sum(ph.get(k, 0) for k in ("advection", "velocity solve", "pressure solve",
                                           "correction")) - ph.get("clot spread", 0.0)
        rows.append(dict(cells=f"{nx}x{ny}", ranks=P, cells_per_rank=nx * ny // P,
                         beads=r["beads"], boundary=r["boundary"],
                         median_ms=round(r["median_ms"], 2),
                         runs_ms=" / ".join(f"{x:.1f}" for x in r["all_ms"]),
                         speedup=round(sp, 2),
                         efficiency=round(sp / P, 2) if base else "",
                         fluid_ms=round(fluid, 2),
                         ib_projection_ms=round(ph.get("ib projection", 0.0), 2),
                         # (wall timers are inclusive: 'clot implicit' holds the
                         # 'ib projection', a pressure solve and the velocity update
                         # -- 'clot forces' does at a rebuild, for N's probes -- and
                         # 'advection' holds 'clot spread')
                         marker_ms=round(sum(v for k, v in ph.items() if k.startswith("clot"))
                                         - ph.get("ib projection", 0.0), 2),
                         setup_and_warmup_s=round(r["warm_s"], 1),
                         max_bead_diff_vs_1rank=diff))
    weak = res[(1440, 288, 2)]["median_ms"] / res[(1000, 200, 1)]["median_ms"]
    with open(ROOT / "docs" / "benchmarks" / "scaling.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cpu = provenance.cpu()
    L = ["# Parallel scaling with a clot", "",
         f"Made by `bench/scaling.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC "
         f"({cpu}, 2 cores; 4 ranks are oversubscribed: correctness only).  Thesis scene, "
         f"boundary beads half a cell apart, developed inflow; median of {STEPS} steps after "
         f"{WARM} warm-up steps (which build the marker mobility N: one pressure solve per "
         f"boundary-bead component).  The 1- and 2-rank runs were made {REPEATS} times, "
         "interleaved: `runs_ms` lists each run's median step, `median_ms` is their median, "
         "and the 2-rank `speedup` is the median of the runs' own speedups (each 2-rank run "
         "against the 1-rank run just before it).  `fluid_ms`: advection, velocity and "
         "pressure solves, correction; `ib_projection_ms`: the implicit coupling's extra "
         "pressure solve; `marker_ms`: the clot phases without it (forces, spreading, the "
         "marker-space solve, equilibrium, topology); rank 0's timers.", "",
         "| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    for r in rows:
        L.append("| " + " | ".join(f"{v:.3g}" if isinstance(v, float) else str(v)
                                   for v in r.values()) + " |")
    for (nx, ny), sps in speedups.items():
        L.append(f"- {nx}x{ny}, 2 vs 1 rank, each repeat: "
                 + ", ".join(f"{x:.2f}x" for x in sps))
    L += ["", f"Weak scaling (cells per rank about fixed: 207,360 against 200,000): 1440x288 on 2 "
          f"ranks takes "
          f"{weak:.2f}x the time of 1000x200 on 1 rank (ideal 1.00)."]
    big = res[(2000, 400, 1)]
    ph = {k: v for k, v in big["phases"].items() if k.startswith("clot")}
    ph["clot implicit"] -= big["phases"].get("ib projection", 0.0)
    top = max(ph, key=ph.get)
    L += ["", "Reading: the fluid phases scale (they are distributed); the marker phases do not "
          "(the network is replicated by design, so every rank gets identical clot results: "
          "see the last column) and grow with the bead count.  At 2000x400 on one rank the "
          f"largest marker phase is '{top}', {ph[top]:.0f} of {big['median_ms']:.0f} ms per "
          "step.  Next: distribute the network (by fragment or by a domain split)."]
    (ROOT / "docs" / "benchmarks" / "scaling.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
