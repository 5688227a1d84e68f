"""Before/after timing of the thesis clot step: two source trees, runs interleaved.

The 2-core host's speed drifts by up to 2x between minutes, so comparing a committed
table with a new run says little; this runs both trees alternately, several times each,
and reports medians side by side.

    git worktree add /tmp/old <commit> && (cd /tmp/old && CC=mpicc \\
        /work/main/.venv/bin/python setup.py build_ext --inplace)
    .venv/bin/python bench/ab_compare.py --old /tmp/old/src --label-old <commit> \\
        --out docs/benchmarks/ab_compare.md

Each sample: the default scene (thesis Re 346, factor 1e5), 20 warm-up steps, then the
wall time of 500 steps, on 1 and on 2 ranks (``run/mpiexec``), in a fresh process with
``PYTHONPATH`` set to the tree.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = r"""
import time
from mpi4py import MPI
from clot_petsc import scene as sc
from clot_petsc.simulation import Simulation
sim = Simulation(sc.resolve("thesis_re346_f1e5"))
for _ in range(20):
    sim.step()
MPI.COMM_WORLD.Barrier()
t0 = time.perf_counter()
for _ in range(500):
    sim.step()
MPI.COMM_WORLD.Barrier()
if MPI.COMM_WORLD.rank == 0:
    print((time.perf_counter() - t0) / 500 * 1e3)
"""


def sample(src, ranks):
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", SAMPLE]
    if ranks > 1:
        cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(ranks)] + cmd
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd="/tmp")
    return float(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True, help="src/ folder of the old tree")
    ap.add_argument("--label-old", default="old")
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    trees = {a.label_old: Path(a.old), "this tree": ROOT / "src"}
    res = {(k, r): [] for k in trees for r in (1, 2)}
    for _ in range(a.repeats):
        for ranks in (1, 2):
            for k, src in trees.items():
                res[(k, ranks)].append(sample(src, ranks))
                print(k, ranks, f"{res[(k, ranks)][-1]:.3f} ms/step", flush=True)
    stamp = f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M}"
    L = ["# Thesis clot step: two source trees, interleaved", "",
         f"Made by `bench/ab_compare.py` on {stamp} UTC (2-core Xeon VM whose speed drifts: "
         f"the two trees alternate, {a.repeats} samples each).  ms per step, 500 steps after "
         "20 warm-up steps of the default scene; median (min-max).", "",
         "| tree | 1 rank | 2 ranks | 10,000 steps on 2 ranks (from the median) |",
         "|---|---|---|---|"]
    for k in trees:
        c = []
        for r in (1, 2):
            v = res[(k, r)]
            c.append(f"{statistics.median(v):.3f} ({min(v):.3f}-{max(v):.3f})")
        L.append(f"| {k} | {c[0]} | {c[1]} | {statistics.median(res[(k, 2)]) * 10:.1f} s |")
    o, n = ([statistics.median(res[(k, r)]) for r in (1, 2)] for k in trees)
    L += ["", f"Speed-up of this tree: {o[0] / n[0]:.2f}x on 1 rank, {o[1] / n[1]:.2f}x on 2 "
          "ranks."]
    text = "\n".join(L) + "\n"
    print(text)
    if a.out:
        Path(a.out).write_text(text)


if __name__ == "__main__":
    main()
