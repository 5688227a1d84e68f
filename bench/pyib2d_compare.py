"""clot_petsc's clot against pyIB2d's Turek-Hron example, a step's wall time on the
same grids, run interleaved.

    .venv/bin/python bench/pyib2d_compare.py --setup results/pyib2d   # once: pyIB2d + venv
    .venv/bin/python bench/pyib2d_compare.py --ib2d results/pyib2d/IB2d/pyIB2d \\
        --python results/pyib2d/venv/bin/python           # -> docs/benchmarks/pyib2d.md

pyIB2d (N. A. Battista's IB2d, Python port) is never part of this repository: ``--setup
DIR`` clones it from GitHub into DIR/IB2d and makes its own virtual environment DIR/venv
(numpy, scipy, matplotlib, numba, pyfftw from PyPI).  Its Turek-Hron example (2055
Lagrangian points: a beam on a cylinder between channel walls, springs, beams, target
and mass points, an FFT fluid solve on a periodic box) is timed by bench/pyib2d_run.py
under that environment; clot_petsc's is the thesis clot (Re 346, factor 1e5, developed
Poiseuille inflow) with about 2000 boundary beads on the same grid, at its default
coupling (``clot.implicit_solver = 'auto'``), the scene of marker_iterations.md.  For
each grid the two run in turn, ``--repeats`` times, each in its own process; a row
gives the median over its repeats of each run's median step (after the first), and the
set-up and first step beside it.  The two codes do different work in a step (pyIB2d:
explicit forces, one FFT solve of a periodic box; clot_petsc: an implicit marker solve
of the stiff clot, the interior's equilibrium, a channel with walls and an outflow), so
the table compares the cost of the step a user of each gets at this marker count, not
the same arithmetic.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import provenance
from marker_iterations import overrides
from worker import run_worker

ROOT = Path(__file__).resolve().parents[1]
IB2D_GIT = "https://github.com/nickabattista/IB2d"
PACKAGES = ["numpy", "scipy", "matplotlib", "numba", "pyfftw"]


def worker(spec):
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    t = time.perf_counter()
    sim = Simulation(sc.resolve("thesis_re346_f1e5", spec["overrides"]))
    setup = time.perf_counter() - t
    imp = sim.integrator.coupling("clot").marker_solve
    times, its = [], []
    for _ in range(spec["steps"] + 1):
        t = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t)
        its.append(imp.iterations)
    rest = sorted(times[1:])
    print("RESULT " + json.dumps(dict(
        markers=int(imp.n), points=int(len(imp.marker_positions)), mode=imp.mode,
        setup_s=setup, first_step_s=times[0], ms_per_step=1e3 * rest[len(rest) // 2],
        directions=sum(its[1:]) / len(its[1:]))), flush=True)


def setup(folder):
    """Clone IB2d and make pyIB2d's virtual environment under ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "IB2d").exists():
        subprocess.run(["git", "clone", "--depth", "1", IB2D_GIT, str(folder / "IB2d")],
                       check=True)
    if not (folder / "venv").exists():
        subprocess.run([sys.executable, "-m", "venv", str(folder / "venv")], check=True)
    subprocess.run([str(folder / "venv" / "bin" / "pip"), "install", "-q", *PACKAGES],
                   check=True)
    print(f"pyIB2d: --ib2d {folder / 'IB2d' / 'pyIB2d'} --python {folder / 'venv/bin/python'}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setup", type=Path, help="clone IB2d and make its venv here, then stop")
    ap.add_argument("--ib2d", type=Path, help="the pyIB2d folder of an IB2d checkout")
    ap.add_argument("--python", help="pyIB2d's Python (its virtual environment's)")
    ap.add_argument("--grids", default="256x64,1024x256")
    ap.add_argument("--beads", type=int, default=2000, help="the clot's boundary beads")
    ap.add_argument("--steps", type=int, default=10, help="timed steps after the first")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "pyib2d.md"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(json.loads(a.worker))
    if a.setup:
        return setup(a.setup)
    if not (a.ib2d and a.python):
        ap.error("--ib2d and --python are needed (or --setup DIR first)")
    runner = Path(__file__).with_name("pyib2d_run.py")
    rows = []
    for grid in a.grids.split(","):
        nx, ny = (int(v) for v in grid.split("x"))
        runs = {"pyIB2d": [], "clot_petsc": []}
        for _ in range(a.repeats):
            runs["pyIB2d"].append(run_worker(runner, dict(
                ib2d=str(a.ib2d.resolve()), nx=nx, ny=ny, steps=a.steps), ROOT,
                python=a.python))
            runs["clot_petsc"].append(run_worker(__file__, dict(
                overrides=overrides(grid, a.beads, "auto"), steps=a.steps), ROOT))
            print(grid, runs["pyIB2d"][-1], runs["clot_petsc"][-1], flush=True)
        for code, rs in runs.items():
            bad = [r["error"] for r in rs if "error" in r]
            if bad:
                raise SystemExit(f"{code} at {grid} failed: {bad[0]}")
        row = {"grid": grid}
        for code, rs in runs.items():
            # (the medians over the repeats; the marker count and mode as run)
            keys = ["ms_per_step", "setup_s", "first_step_s"]
            row[code] = {k: statistics.median(r[k] for r in rs)
                         for k in keys + (["directions"] if code == "clot_petsc" else [])}
            row[code].update({k: rs[0][k] for k in ("markers", "mode") if k in rs[0]})
        rows.append(row)
    cpu = provenance.cpu()
    L = ["# clot_petsc against pyIB2d: a step's wall time at about 2000 markers", "",
         f"Made by `bench/pyib2d_compare.py --grids {a.grids} --beads {a.beads} --steps "
         f"{a.steps} --repeats {a.repeats}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
         f"UTC, commit {provenance.commit()}, 1 rank / 1 process each ({cpu}).  pyIB2d: "
         "its Turek-Hron example (bench/pyib2d_run.py: the grid and a square-cell height "
         "set, output off); clot_petsc: the thesis clot with the boundary beads given, "
         "default coupling.  *ms/step*: the median over the repeats of each run's median "
         "step after the first; *set-up*: to the first step; *first step*: pyIB2d's "
         "includes numba's compilation, clot_petsc's the dense marker solve's first N "
         "and inverse.", "",
         "| grid | pyIB2d markers | pyIB2d ms/step | pyIB2d set-up s | pyIB2d first step s "
         "| clot_petsc boundary beads | marker solve | projections a step "
         "| clot_petsc ms/step | clot_petsc set-up s | clot_petsc first step s "
         "| pyIB2d / clot_petsc per step |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p, c = r["pyIB2d"], r["clot_petsc"]
        L.append(f"| {r['grid']} | {p['markers']} | {p['ms_per_step']:.1f} | "
                 f"{p['setup_s']:.1f} | {p['first_step_s']:.2f} | {c['markers']} | "
                 f"{c['mode']} | {c['directions']:.1f} | {c['ms_per_step']:.1f} | "
                 f"{c['setup_s']:.1f} | {c['first_step_s']:.2f} | "
                 f"{p['ms_per_step'] / c['ms_per_step']:.2f} |")
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
