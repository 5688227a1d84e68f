"""Force balance and jumps of a clot over a long run: the thesis clot and the default scene.

For a massless clot the force its boundary beads apply to the fluid and the adhesion the
wall's anchors hold balance; the implicit coupling corrects each step's force until they
agree to ``clot.balance_tol`` (docs/model.md, the coupling).  This runs, one CLI run
each on 1 rank,

* ``thesis_re346_f1e5`` (Re 346, factor 1e5, 250x50, the beads as markers) for
  ``--steps`` steps: a stiff clot in developed flow, whose marker maps are rebuilt
  hundreds of times;
* the default scene ``carotid_soft_clot`` to its first embolus: a soft clot deforming a
  few % a step, its bonds snapping and its pieces breaking away;

and reports from each one's diagnostics.csv: the balance error |F_fluid + F_adhesion| /
|F_fluid| (largest, median, steps above 1 %), the force corrections, the largest
one-step relative change of |F_fluid| and of |F_adhesion| (and at the rebuilds of the
marker solve's lagged inverse).  Writes docs/benchmarks/force_balance.md.

    .venv/bin/python bench/force_balance.py                   # 20,000 thesis steps, ~2 min
    .venv/bin/python bench/force_balance.py --steps 200000    # the long run (~25 min)
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from provenance import commit

ROOT = Path(__file__).resolve().parents[1]
QUIET = ["output.plots=false", "output.progress=0", "output.interval=0",
         "output.snapshots=[]"]


def run(scene, overrides, folder):
    """One serial run of ``scene``; its diagnostics rows and summary."""
    cmd = [sys.executable, "-m", "clot_petsc", "run", scene, *QUIET, *overrides,
           "--out", str(folder), "--quiet", "--overwrite"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ))
    if p.returncode:
        raise SystemExit(f"{scene}: run failed ({p.returncode}): {p.stderr[-2000:]}")
    rows = list(csv.DictReader(open(folder / "diagnostics.csv")))
    return rows, json.loads((folder / "summary.json").read_text())


def table(rows, summary):
    """The report's rows (quantity, value) of one run."""
    col = {k: np.array([float(r[k]) for r in rows]) for k in
           ("force_x", "force_y", "adhesion_x", "adhesion_y")}
    F = np.hypot(col["force_x"], col["force_y"])
    A = np.hypot(col["adhesion_x"], col["adhesion_y"])
    bal = np.hypot(col["force_x"] + col["adhesion_x"], col["force_y"] + col["adhesion_y"]) / F
    jF = np.abs(np.diff(F)) / F[:-1]
    jA = np.abs(np.diff(A)) / A[:-1]
    # the steps at which the marker solve's lagged inverse was rebuilt (jF[k] is the
    # change into step k + 2, rows being steps 1, 2, ...)
    reb = np.array([int(r["marker_rebuilds"]) for r in rows])
    at = np.flatnonzero(np.diff(reb) > 0)
    proj = np.array([int(r["marker_projections"]) for r in rows])
    cor = np.array([int(r["force_corrections"]) for r in rows])
    snaps = int(float(rows[0]["bonds_alive"]) - float(rows[-1]["bonds_alive"]))
    return [
        ("steps", f"{len(rows):,} ({summary['wall_seconds']:.0f} s)"),
        ("balance error, largest", f"{100 * bal.max():.3f} % (step {int(bal.argmax()) + 1})"),
        ("balance error, median", f"{100 * np.median(bal):.3f} %"),
        ("steps with a balance error above 1 %", f"{int((bal > 0.01).sum())}"),
        ("steps with a force correction / corrections in all",
         f"{int((cor > 0).sum()):,} / {int(cor.sum()):,} (largest in a step: {cor.max()})"),
        ("bonds snapped in the run", f"{snaps}"),
        ("largest one-step change of the force on the fluid",
         f"{100 * jF.max():.2f} % (step {int(jF.argmax()) + 2})"),
        ("largest one-step change of the adhesion",
         f"{100 * jA.max():.2f} % (step {int(jA.argmax()) + 2})"),
        ("steps whose force changed by more than 5 %", f"{int((jF > 0.05).sum())}"),
        ("rebuilds of the marker solve's lagged inverse",
         f"{reb[-1]} ({len(at)} after the first step)"),
        ("largest one-step change of force / adhesion at a rebuild",
         f"{100 * jF[at].max():.3f} % / {100 * jA[at].max():.3f} %" if len(at)
         else "no rebuild"),
        ("marker-solve projections per step (corrections included), mean / largest",
         f"{proj.mean():.2f} / {proj.max()}"),
        ("force on the fluid at the end (|F|)", f"{F[-1]:.5f}"),
    ]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="thesis steps")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "force_balance.md"))
    a = ap.parse_args()
    cases = [("thesis_re346_f1e5", [f"time.steps={a.steps}"],
              f"the thesis clot, {a.steps:,} steps"),
             ("carotid_soft_clot", [], "the default scene, to its first embolus")]
    L = [f"# Force balance: {cases[0][2]}, and {cases[1][2]}", "",
         f"Made by `bench/force_balance.py --steps {a.steps}` on "
         f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {commit()}; each run "
         "`python -m clot_petsc run SCENE ...` on 1 rank, `clot.balance_tol` 0.5 % "
         "(the default).  The balance error is |force on the fluid + adhesion| / |force on "
         "the fluid| of a step; a force correction adds the defect between the clot's own "
         "end-of-step force and the linearised one to the step (docs/model.md).", ""]
    for scene, overrides, what in cases:
        rows, summary = run(scene, overrides, ROOT / "results" / f"force_balance_{scene}")
        L += [f"## `{scene}`: {what}", "", "| quantity | value |", "|---|---|"]
        L += [f"| {q} | {v} |" for q, v in table(rows, summary)] + [""]
        print("\n".join(L[-16:]), flush=True)
    Path(a.out).write_text("\n".join(L) + "\n")


if __name__ == "__main__":
    main()
