"""Event times against the implicit coupling's numerical settings.

The marker solve of the implicit coupling iterates to ``clot.implicit_rtol`` with each
step's J, preconditioned by an inverse lagged from where the markers were; the lagged
inverse is remade when its first step leaves more than ``clot.implicit_rebuild`` of the
residual.  So ``implicit_rebuild`` should change the cost and not the answer, and
``implicit_rtol`` the answer by no more than its own size.  This runs the thesis clot at
stiffness factor 1 (it snaps and sheds within 8000 steps) to its first fragment, and at
factor 1e4 and Re 100 (where a bond snaps after some 3 s of physical time) for 100,000
steps, under several settings (and the first case with the default markers, case 2),
and writes the first snap, the first fragment, the projections per
step and the rebuilds into docs/benchmarks/rebuild_settings.md.

    .venv/bin/python bench/rebuild_settings.py                   # both cases, ~1 h
    .venv/bin/python bench/rebuild_settings.py --cases 0 --grid 125x25   # a look
    .venv/bin/python bench/rebuild_settings.py --cases 2 \
        --out docs/benchmarks/rebuild_settings_default_markers.md        # ~6 min
"""
from __future__ import annotations

import argparse
import time
from datetime import datetime, timezone
from pathlib import Path

import provenance

ROOT = Path(__file__).resolve().parents[1]
#: the events of a piece breaking off: an embolus, or debris (smaller than
#: clot.embolus_min_area)
PIECES = ("fragment", "debris")
#: (label, overrides): the rebuild thresholds at the default tolerance, then the
#: tolerances at the default threshold
SETTINGS = [
    ("rebuild 1e-3", ["clot.implicit_rebuild=1e-3"]),
    ("rebuild 1e-2", ["clot.implicit_rebuild=1e-2"]),
    ("rebuild 1e-1 (default)", ["clot.implicit_rebuild=1e-1"]),
    ("rtol 1e-4", ["clot.implicit_rtol=1e-4"]),
    ("rtol 1e-8", ["clot.implicit_rtol=1e-8"]),
]


def run_case(scene, grid, extra, steps):
    """Run to the first fragment (or ``steps``): its first snap and fragment events, the
    marker solve's projections per step and rebuilds, the wall seconds."""
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    nx, ny = grid.split("x")
    sim = Simulation(sc.resolve(scene, [f"domain.nx={nx}", f"domain.ny={ny}",
                                        f"time.steps={steps}", *extra]))
    solve = sim.integrator.coupling("clot").marker_solve
    projections = 0
    t0 = time.perf_counter()
    for k in range(steps):
        sim.step()
        projections += solve.iterations
        if any(e["event"] in PIECES for e in sim.clot.events):
            break
    wall = time.perf_counter() - t0
    ev = sim.clot.events
    snap = next((e for e in ev if e["event"] == "snap"), None)
    frag = next((e for e in ev if e["event"] in PIECES), None)
    return {"snap": snap, "fragment": frag, "steps": k + 1, "wall": wall,
            "cost": (projections / (k + 1), solve.rebuilds)}


def rel(a, b):
    return 100.0 * (a - b) / b


#: the cases: (title, scene, grid, factor, steps, settings, further overrides)
CASES = [
    ("Thesis clot, Re 346, stiffness factor 1 (snaps and sheds)", "thesis_re346_f1e5",
     "250x50", "1", 12000, SETTINGS, []),
    ("Thesis clot, Re 100, stiffness factor 1e4 (a slow first snap)", "thesis_re100_f1e4",
     "250x50", "1e4", 100000,
     SETTINGS[:3], []),
    ("Thesis clot, Re 346, stiffness factor 1, the default markers", "thesis_re346_f1e5",
     "250x50", "1", 12000, SETTINGS,
     ["clot.marker_spacing=0.5", "clot.markers_per_edge=4"]),
]


def table(title, scene, grid, factor, steps, settings, more=()):
    res = {}
    for label, extra in settings:
        res[label] = run_case(scene, grid, [f"clot.stiffness_factor={factor}", *more,
                                            *extra], steps)
        print(title, label, (res[label]["snap"] or {}).get("t_phys"), flush=True)
    ref = res["rebuild 1e-1 (default)"]
    L = [f"## {title}", "",
         f"Scene {scene} with clot.stiffness_factor = {factor}"
         + "".join(f", {o}" for o in more) + f", grid {grid}, dt = 1e-3, "
         f"each run to its first free piece (embolus or debris) or {steps} steps.", "",
         "| setting | first snap | first free piece | snap vs default | piece vs default "
         "| projections / step | rebuilds | wall s |",
         "|---|---|---|---|---|---|---|---|"]
    for label, _ in settings:
        r = res[label]
        s, f = r["snap"], r["fragment"]
        ds = (f"{rel(s['t_phys'], ref['snap']['t_phys']):+.3f} %"
              if s and ref.get("snap") else "")
        df = (f"{rel(f['t_phys'], ref['fragment']['t_phys']):+.3f} %"
              if f and ref.get("fragment") else "")
        cost = r["cost"]
        L.append(
            f"| {label} | "
            + (f"{s['t_phys']:.5f} s (step {s['step']}, bond {s['bonds'][0]})" if s else "none")
            + " | "
            + (f"{f['t_phys']:.5f} s (step {f['step']}, {f['beads']} bead(s))" if f else "none")
            + f" | {ds} | {df} | {cost[0]:.2f} | {cost[1]} | {r['wall']:.0f} |")
    return L


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="0,1", help="which of CASES (indices)")
    ap.add_argument("--grid", default=None, help="override every case's grid (a look)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "rebuild_settings.md"))
    a = ap.parse_args()
    L = ["# Event times against the implicit coupling's settings", "",
         f"Made by `bench/rebuild_settings.py` on "
         f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {provenance.commit()} (1 rank, this shared 2-core "
         "machine: wall seconds are indicative).",
         "",
         "`clot.implicit_rebuild` decides when the lagged inverse of the marker system is "
         "remade; `clot.implicit_rtol` is the residual the marker solve iterates to with "
         "each step's J.  Differences are against the default settings (rebuild 1e-1, "
         "rtol 1e-6).  'projections / step' counts the marker solve's projected "
         "corrections, 'rebuilds' the lagged inverses built (each 2 n probe projections, n "
         "boundary beads).", ""]
    for k in (int(c) for c in a.cases.split(",")):
        title, scene, grid, factor, steps, settings, more = CASES[k]
        L += table(title, scene, a.grid or grid, factor, steps, settings, more) + [""]
    Path(a.out).write_text("\n".join(L))
    print("\n".join(L))


if __name__ == "__main__":
    main()
