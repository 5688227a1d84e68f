"""The whole thesis case on 2 ranks: wall time and per-phase profile.

Runs the default scene (thesis case: Re 346, factor 1e5, 250x50, dt 1e-3) for 10,000
steps on 2 ranks exactly as a user does (`python -m clot_petsc run`, no plots),
``--repeats`` times (default 5) for the wall time, then once more under PETSc's
``-log_view`` for the per-phase (log stage) profile, whose own overhead makes that run
slower.  Writes
docs/benchmarks/fullrun.md and the raw log to docs/benchmarks/fullrun_logview_2ranks.txt.

    .venv/bin/python bench/fullrun.py            # ~2 min on 2 cores
    .venv/bin/python bench/fullrun.py --steps 2000 --repeats 1   # a quick look
    .venv/bin/python bench/fullrun.py --ranks 1 --repeats 3      # -> fullrun_1rank.md

(``--ranks 1`` writes docs/benchmarks/fullrun_1rank.md and fullrun_logview_1rank.txt.)

Marker work = the 'clot ...' stages (forces, spreading, the implicit marker-space solve,
interior equilibrium, topology), the work held to 25 % of the fluid step; the per-step
diagnostics ('clot diagnostics') are reported beside it; fluid step = advection,
velocity solves, pressure solve, correction.  The implicit coupling's extra projection
('ib projection': the grid work that the coupling adds to the flow, each step's
projected increment -- a pressure solve and its addition to u, v -- and at a rebuild the
probes of the marker mobility N) is listed apart.
"""
from __future__ import annotations

import argparse
import collections
import csv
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

import provenance

ROOT = Path(__file__).resolve().parents[1]
FLUID = ("advection", "velocity solve", "pressure solve", "correction")
STAGE = re.compile(r"^\s*\d+:\s+(.+?):\s+([0-9.]+e[+-]\d+)\s+([0-9.]+)%")


def run_once(steps, out, logview=None, ranks=2):
    """One CLI run on ``ranks`` ranks; (process wall seconds, loop wall seconds, the
    run's phase wall timers)."""
    env = dict(os.environ)
    if logview:
        env["PETSC_OPTIONS"] = (env.get("PETSC_OPTIONS", "") + f" -log_view :{logview}")
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(ranks), sys.executable, "-m", "clot_petsc",
           "run", "thesis_re346_f1e5", f"time.steps={steps}", "output.plots=false",
           "output.progress=0",
           "--out", str(out), "--quiet"]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise SystemExit(f"run failed ({p.returncode}): {p.stderr[-2000:]}")
    summary = json.loads((Path(out) / "summary.json").read_text())
    return wall, summary["wall_seconds"], summary["phase_seconds"]


def split_phases(ph):
    """(fluid step, marker work, diagnostics, extra projection) in seconds from a run's
    phase wall timers (summary.json's phase_seconds), which include nested phases:
    'clot spread' runs inside 'advection', 'ib projection' inside 'clot implicit' (and
    inside 'clot forces' at a rebuild of the implicit maps)."""
    spread, proj = ph.get("clot spread", 0.0), ph.get("ib projection", 0.0)
    diag = ph.get("clot diagnostics", 0.0) + ph.get("clot wall load", 0.0)
    fluid = sum(ph.get(k, 0.0) for k in FLUID) - spread
    clot = sum(v for k, v in ph.items() if k.startswith("clot"))
    return fluid, clot - proj - diag, diag, proj


def stages(logfile):
    """{stage name: seconds (average over ranks)} from a -log_view file."""
    out, on = {}, False
    for line in Path(logfile).read_text().splitlines():
        if line.startswith("Summary of Stages"):
            on = True
            continue
        if on:
            m = STAGE.match(line)
            if m:
                out[m.group(1).strip()] = float(m.group(2))
            elif out and not line.strip():
                break
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ranks", type=int, default=2)
    a = ap.parse_args()
    tmp = ROOT / "results" / f"fullrun_{a.ranks}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    R = a.ranks
    runs = [run_once(a.steps, tmp / f"run{i}", ranks=R) for i in range(a.repeats)]
    for w, lw, ph in runs:
        f, m, _, _ = split_phases(ph)
        print(f"process {w:.2f} s, time loop {lw:.2f} s, marker/fluid {100 * m / f:.1f} %",
              flush=True)
    log = tmp / "logview.txt"
    lv_wall, lv_loop, _ = run_once(a.steps, tmp / "logview", logview=log, ranks=R)
    st = stages(log)
    # Newton iterations of the interior equilibrium per step (the run's diagnostics)
    with open(tmp / "logview" / "diagnostics.csv") as fh:
        its = collections.Counter(int(r["snes_iterations"]) for r in csv.DictReader(fh))
    fluid = sum(st.get(k, 0.0) for k in FLUID)
    # the marker work held to 25 % of the fluid step; the per-step diagnostics (their
    # own stage, 'clot diagnostics') are reported beside it
    diag = st.get("clot diagnostics", 0.0) + st.get("clot wall load", 0.0)
    marker = sum(v for k, v in st.items() if k.startswith("clot")) - diag
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=ROOT).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "src", "csrc"],
                           capture_output=True, text=True, cwd=ROOT).stdout.strip()
    cpu = provenance.cpu()
    walls = [w for w, _, _ in runs]
    loops = [lw for _, lw, _ in runs]
    parts = [split_phases(ph) for _, _, ph in runs]
    ratios = [100 * m / f for f, m, _, _ in parts]
    rk = f"{R} rank{'s' if R > 1 else ''}"
    L = [f"# The thesis case, {a.steps:,} steps on {rk}", "",
         f"Made by `bench/fullrun.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, "
         f"commit {commit}{' (+ local changes)' if dirty else ''}, {cpu}, 2 cores.  "
         f"Command: `run/mpiexec -n {R} python -m clot_petsc run time.steps={a.steps} "
         "output.plots=false output.progress=0` (the default scene: Re 346, factor 1e5, "
         "250x50, dt 1e-3, implicit coupling).", "",
         "| run | process wall (s) | time loop (s) | fluid step (ms) | marker work (ms) "
         "| marker / fluid |", "|---|---|---|---|---|---|"]
    for i, ((w, lw, _), (f, m, _, _)) in enumerate(zip(runs, parts)):
        L.append(f"| {i + 1} | {w:.2f} | {lw:.2f} | {1e3 * f / a.steps:.3f} | "
                 f"{1e3 * m / a.steps:.3f} | {100 * m / f:.1f} % |")
    L += [f"| fastest | **{min(walls):.2f}** | {min(loops):.2f} | | | |",
          f"| median | **{statistics.median(walls):.2f}** | {statistics.median(loops):.2f} "
          f"| | | **{statistics.median(ratios):.1f} %** |",
          "", f"Process wall: the whole command (start-up of {R} Python rank{'s' if R > 1 else ''}, set-up, the "
          "steps, the final output).  Target: at most 20 s on 2 ranks.  This VM's speed "
          "drifts by up to 1.5x between runs a minute apart (same code, same command): the "
          "fastest run is what the code does on an undisturbed machine, the median what a "
          "user of this VM sees.", "",
          "Fluid step and marker work of each timed run: the run's own phase wall timers "
          f"(summary.json's phase_seconds, mean over the {rk}; no PETSc logging): fluid "
          "step = advection + velocity solves + pressure solve + correction, less the "
          "spreading called from inside advection; marker work = the clot phases (forces, "
          "spreading, the implicit marker-space solve with its interpolation, equilibrium, "
          "topology) less the implicit coupling's extra projection ('ib projection': "
          "its pressure solve and the velocity update, and the probes of the marker "
          "mobility N at a rebuild -- grid work the coupling adds to the flow) and the "
          "per-step diagnostics, both reported below.  Target: marker work at most 25 % "
          "of the fluid step.", "",
          f"## Per phase (PETSc log stages, one more run under -log_view: {lv_wall:.2f} s, "
          "the logging's own overhead included)", "",
          "| stage | s | ms / step | % of run |", "|---|---|---|---|"]
    total = sum(st.values())
    for k, v in st.items():
        L.append(f"| {k} | {v:.2f} | {1e3 * v / a.steps:.3f} | {100 * v / total:.1f} |")
    L += ["", f"- fluid step (advection, velocity, pressure, correction): "
          f"{1e3 * fluid / a.steps:.3f} ms a step",
          f"- implicit coupling's extra projection (ib projection): "
          f"{1e3 * st.get('ib projection', 0.0) / a.steps:.3f} ms a step",
          f"- marker work (the clot stages but diagnostics: forces, spreading, the "
          f"implicit marker-space solve with its interpolation, equilibrium, topology): "
          f"{1e3 * marker / a.steps:.3f} ms a step = **{100 * marker / fluid:.0f} %** of the "
          "fluid step (target: at most 25 %)",
          f"- the per-step diagnostics (clot diagnostics: boundary speed, stretch, area, "
          f"forces, spacing; clot wall load: the load on the wall and the box around the "
          f"clot; outside the target): {1e3 * diag / a.steps:.3f} ms a step; "
          f"with them the clot's work is {100 * (marker + diag) / fluid:.0f} % of the fluid "
          "step",
          "- interior equilibrium, SNES Newton iterations a step (the -log_view run): "
          + ", ".join(f"{k} on {v:,} steps" for k, v in sorted(its.items())),
          f"- Main Stage (the run loop, health checks, output, set-up): "
          f"{st.get('Main Stage', 0.0):.2f} s", ""]
    tag = "" if R == 2 else f"_{R}rank{'s' if R > 1 else ''}"
    (ROOT / "docs" / "benchmarks" / f"fullrun{tag}.md").write_text("\n".join(L))
    shutil.copy(log, ROOT / "docs" / "benchmarks" / f"fullrun_logview_{R}rank{'s' if R > 1 else ''}.txt")
    print("\n".join(L))


if __name__ == "__main__":
    main()
