"""The whole thesis case, two source trees side by side: wall times interleaved.

Runs the default scene (thesis case: Re 346, factor 1e5, 250x50, dt 1e-3) for 10,000
steps on 2 ranks exactly as a user does (`python -m clot_petsc run`, no plots), from two
source trees in turn -- old, new, old, new, ... -- ``--pairs`` times, and writes the
walls, their medians and the ratio into ``--out``.  The machine's speed drifts between
minutes, so only interleaved runs compare two versions fairly; the table also quotes the
median of docs/benchmarks/fullrun.md for reference.

    git archive OLD | tar -x -C /tmp/old && (cd /tmp/old && CC=mpicc \\
        /work/main/.venv/bin/python setup.py build_ext --inplace)
    .venv/bin/python bench/fullrun_ab.py --old /tmp/old/src --label-old OLD \\
        --out docs/benchmarks/integrator_ab.md
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_once(src, steps, out, ranks):
    """One CLI run of the tree whose package lies under ``src``; (process wall, loop
    wall) in seconds."""
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(ranks), sys.executable, "-m",
           "clot_petsc", "run", "thesis_re346_f1e5", f"time.steps={steps}",
           "output.plots=false", "output.progress=0", "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=out.parent, env=env)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise SystemExit(f"run of {src} failed ({p.returncode}): {p.stderr[-2000:]}")
    return wall, json.loads((out / "summary.json").read_text())["wall_seconds"]


def committed_median():
    """The median process wall of docs/benchmarks/fullrun.md, or None."""
    path = ROOT / "docs" / "benchmarks" / "fullrun.md"
    m = re.search(r"\| median \| \*\*([0-9.]+)\*\*", path.read_text()) if path.exists() else None
    return float(m.group(1)) if m else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the old tree's src/ folder")
    ap.add_argument("--label-old", default="old")
    ap.add_argument("--new", default=str(ROOT / "src"))
    ap.add_argument("--label-new", default="this tree")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "integrator_ab.md"))
    a = ap.parse_args()
    tmp = ROOT / "results" / "fullrun_ab"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    walls = {"old": [], "new": []}
    for i in range(a.pairs):
        for which, src in (("old", a.old), ("new", a.new)):
            w, lw = run_once(src, a.steps, tmp / f"{which}{i}", a.ranks)
            walls[which].append((w, lw))
            print(f"pair {i + 1} {which}: process {w:.2f} s, loop {lw:.2f} s", flush=True)
    med = {k: statistics.median(w for w, _ in v) for k, v in walls.items()}
    ref = committed_median()
    L = [f"# The thesis case, {a.steps:,} steps on {a.ranks} ranks: two trees interleaved",
         "", f"Made by `bench/fullrun_ab.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
         f"UTC, 2 cores.  Old: {a.label_old}; new: {a.label_new}.  Command: `run/mpiexec -n "
         f"{a.ranks} python -m clot_petsc run thesis_re346_f1e5 time.steps={a.steps} "
         "output.plots=false "
         "output.progress=0`, the two trees alternately.", "",
         "| pair | old process (s) | old loop (s) | new process (s) | new loop (s) |",
         "|---|---|---|---|---|"]
    for i, ((wo, lo), (wn, ln)) in enumerate(zip(walls["old"], walls["new"])):
        L.append(f"| {i + 1} | {wo:.2f} | {lo:.2f} | {wn:.2f} | {ln:.2f} |")
    L += [f"| median | **{med['old']:.2f}** | "
          f"{statistics.median(l for _, l in walls['old']):.2f} | **{med['new']:.2f}** | "
          f"{statistics.median(l for _, l in walls['new']):.2f} |", "",
          f"New against old (medians of the process walls): "
          f"**{100 * (med['new'] / med['old'] - 1):+.1f} %**."]
    if ref is not None:
        L += ["", f"docs/benchmarks/fullrun.md's median: {ref:.2f} s; the new median is "
              f"{100 * (med['new'] / ref - 1):+.1f} % from it (a different stretch of the "
              "machine's speed: the interleaved ratio above is the fair comparison)."]
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
