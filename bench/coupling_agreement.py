"""The implicit and the explicit coupling where both are stable: first snap, first embolus.

At stiffness factor 1 (the thesis clot, Re 346) the thesis's explicit coupling is stable
at dt = 1e-3, so the two couplings can be compared on the same grids: the first bond to
snap, when, the first free piece of any size (debris, usually one bead shed from the
surface) and the first embolus (a piece of at least ``clot.embolus_min_area``: its beads
and where it formed).  Each case is one CLI run that ends at the first embolus
(``clot.stop_at_emboli=1``) or after ``--steps``.  Writes
docs/benchmarks/coupling_agreement.md.

    .venv/bin/python bench/coupling_agreement.py               # three grids, ~15 min
    .venv/bin/python bench/coupling_agreement.py --grids 125x25 --steps 3000   # a look
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def read_case(out):
    """The first snap and the first free piece of a finished run in ``out``."""
    ev = json.loads((out / "events.json").read_text())
    snap = next((e for e in ev if e["event"] == "snap"), None)
    emb = next((e for e in ev if e["event"] == "fragment" and e["embolus"]), None)
    piece = next((e for e in ev if e["event"] in ("fragment", "debris")), None)
    return {"snap": snap, "embolus": emb, "piece": piece,
            "steps": json.loads((out / "summary.json").read_text())["steps"]}


def run_case(grid, coupling, steps, out, reuse=False, spacing=0.0, extra=()):
    if reuse:
        return read_case(out)
    nx, ny = grid.split("x")
    cmd = [sys.executable, "-m", "clot_petsc", "run", "thesis_re346_f1e5",
           "clot.stiffness_factor=1", f"clot.coupling={coupling}", f"domain.nx={nx}",
           f"domain.ny={ny}", f"time.steps={steps}", "clot.stop_at_emboli=1",
           f"clot.marker_spacing={spacing}", *extra,
           "output.plots=false", "output.progress=0", "output.interval=0",
           "output.snapshots=[]", "--out", str(out), "--quiet", "--overwrite"]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=dict(os.environ))
    if p.returncode:
        return {"error": p.stderr.strip().splitlines()[-1] if p.stderr else p.returncode}
    return read_case(out)


def fmt(e, what):
    if e is None:
        return "none"
    if what == "snap":
        return f"{e['t_phys']:.5f} s (step {e['step']}, bond {e['bonds'][0]})"
    c = e["centroid"]
    return (f"{e['t_phys']:.5f} s (step {e['step']}, {e['beads']} bead"
            f"{'s' if e['beads'] > 1 else ''} at x = {c[0]:.3f}, y = {c[1]:.3f})")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default="125x25,250x50,500x100")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "coupling_agreement.md"))
    ap.add_argument("--reuse", action="store_true",
                    help="tabulate the runs already in results/coupling_agreement")
    ap.add_argument("--marker-spacing", type=float, default=0.0,
                    help="clot.marker_spacing of every run (0: the beads are the markers)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time")
    ap.add_argument("overrides", nargs="*",
                    help="further scene overrides of every run (e.g. clot.markers_per_edge=4)")
    a = ap.parse_args()
    tmp = ROOT / "results" / "coupling_agreement" / (
        f"s{a.marker_spacing:g}" + "".join("_" + o.replace("=", "") for o in a.overrides))
    tmp.mkdir(parents=True, exist_ok=True)
    cases = [(g, c) for g in a.grids.split(",") for c in ("implicit", "explicit")]
    with ThreadPoolExecutor(max_workers=a.jobs) as pool:
        res = dict(zip(cases, pool.map(lambda gc: run_case(gc[0], gc[1], a.steps,
                                                           tmp / f"{gc[0]}_{gc[1]}",
                                                           a.reuse, a.marker_spacing,
                                                           a.overrides),
                                       cases)))
    L = ["# Implicit and explicit coupling where both are stable", "",
         f"Made by `bench/coupling_agreement.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
         "UTC.  Scene: thesis_re346_f1e5 with clot.stiffness_factor = 1 (kappa* and eta* "
         "of the thesis's Table 4.I, no factor), dt = 1e-3, "
         f"clot.marker_spacing = {a.marker_spacing:g}"
         + "".join(f", {o}" for o in a.overrides) + ", clot.embolus_min_area at its "
         f"default, each run to its first embolus or {a.steps} steps.  Command: "
         f"`python bench/coupling_agreement.py --grids {a.grids} --marker-spacing "
         f"{a.marker_spacing:g}" + "".join(" " + o for o in a.overrides) + "`.", "",
         "| grid | coupling | first snap | first free piece | first embolus |",
         "|---|---|---|---|---|"]
    for (g, c), r in res.items():
        if "error" in r:
            L.append(f"| {g} | {c} | error: {r['error']} | | |")
        else:
            L.append(f"| {g} | {c} | {fmt(r['snap'], 'snap')} | "
                     f"{fmt(r['piece'], 'emb')} | {fmt(r['embolus'], 'emb')} |")
    L += ["", "Relative difference of the couplings (explicit against implicit):", ""]
    for g in a.grids.split(","):
        ri, re_ = res[(g, "implicit")], res[(g, "explicit")]
        parts = []
        for key in ("snap", "piece", "embolus"):
            ei, ee = ri.get(key), re_.get(key)
            if ei and ee:
                if key == "snap":
                    what = "same bond" if ei.get("bonds") == ee.get("bonds") else \
                        "different bond"
                else:   # the same piece: as many beads, formed within a cell's reach
                    h = 1.0 / int(g.split("x")[1])
                    near = np.hypot(*(np.subtract(ei["centroid"], ee["centroid"]))) < 2 * h
                    what = ("same piece" if near and ei["beads"] == ee["beads"] else
                            f"a different piece, {np.hypot(*np.subtract(ei['centroid'], ee['centroid'])) / h:.0f} cells apart")
                name = {"piece": "free piece"}.get(key, key)
                parts.append(f"first {name}: {100 * (ee['t_phys'] / ei['t_phys'] - 1):+.2f} %"
                             f" ({what})")
            else:
                parts.append(f"first {key}: not reached by both")
        L.append(f"- {g}: " + "; ".join(parts))
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
