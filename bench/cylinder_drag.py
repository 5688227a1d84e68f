"""Grid convergence of the drag on a tethered cylinder (a flow-with-obstacle case against
its finest-grid solution), per delta kernel.

    .venv/bin/python bench/cylinder_drag.py      # -> docs/benchmarks/cylinder_drag.md/csv

Scene obstacle_cylinder with radius 0.15 (blockage 0.3 of the channel), Re 100, developed
inflow, drag at t = 3 (3000 steps of dt = 1e-3) on 100x20 ... 800x160.  For each kernel
the observed order p from the three finest grids and the Richardson-extrapolated drag
D* = D_f + (D_f - D_m) / (2^p - 1); errors are given against D* and against the finest
grid.  Why this study: a delta function spreads a marker's force over its support, so the
body the fluid sees is wider than the marker circle by a fraction of a cell; at 30 %
blockage the drag is very sensitive to that effective radius, and the wider the kernel,
the larger the coarse-grid error.
"""
from __future__ import annotations

import argparse
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from clot_petsc.io.atomic import write_csv

ROOT = Path(__file__).resolve().parents[1]


def drag(nx, ny, kernel, steps):
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    t0 = time.perf_counter()
    sim = Simulation(sc.resolve("obstacle_cylinder", [f"domain.nx={nx}", f"domain.ny={ny}",
                                                      f"obstacle.kernel={kernel}",
                                                      "obstacle.radius=0.15"]))
    for _ in range(steps):
        sim.step()
    h = sim.obstacle.history
    return h[-1]["drag"], time.perf_counter() - t0, max(r["max_offset"] for r in h)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grids", default="100x20,200x40,400x80,800x160")
    ap.add_argument("--kernels", default="peskin4,roma3")
    ap.add_argument("--steps", type=int, default=3000)
    a = ap.parse_args()
    grids = [tuple(int(v) for v in g.split("x")) for g in a.grids.split(",")]
    rows = []
    for kern in a.kernels.split(","):
        for nx, ny in grids:
            d, w, off = drag(nx, ny, kern, a.steps)
            print(f"{kern} {nx}x{ny}: drag {d:.6g} ({w:.0f} s)", flush=True)
            rows.append(dict(kernel=kern, grid=f"{nx}x{ny}", nx=nx, drag=d, wall_s=w,
                             max_offset=off))
    stamp = f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M}"
    L = ["# Tethered cylinder: grid convergence of the drag", "",
         f"Made by `python bench/cylinder_drag.py` on {stamp} UTC (1 rank, 2-core Xeon shared "
         f"with other jobs: wall times are rough).  Radius 0.15, Re 100, t = {a.steps / 1000:g}.",
         "", "| kernel | grid | drag | rel. error vs finest | rel. error vs extrapolated | "
         "largest marker offset | wall s |", "|---|---|---|---|---|---|---|"]
    notes = []
    for kern in a.kernels.split(","):
        rs = [r for r in rows if r["kernel"] == kern]
        D = np.array([r["drag"] for r in rs])
        Dx = None
        if len(D) >= 3 and (D[-2] - D[-3]) * (D[-1] - D[-2]) > 0:
            p = np.log(abs(D[-2] - D[-3]) / abs(D[-1] - D[-2])) / np.log(2.0)
            Dx = D[-1] + (D[-1] - D[-2]) / (2 ** p - 1)
            notes.append(f"- {kern}: observed order {p:.2f} from the three finest grids; "
                         f"extrapolated drag {Dx:.6g}")
        elif len(D) >= 3:
            notes.append(f"- {kern}: drag not monotone over the three finest grids: no order")
        for r in rs:
            ef = abs(r["drag"] - D[-1]) / abs(D[-1])
            ex = abs(r["drag"] - Dx) / abs(Dx) if Dx is not None else float("nan")
            r.update(err_finest=ef, err_extrapolated=ex)
            L.append(f"| {kern} | {r['grid']} | {r['drag']:.6g} | {ef:.3g} | {ex:.3g} | "
                     f"{r['max_offset']:.2e} | {r['wall_s']:.0f} |")
    L += [""] + notes
    out = ROOT / "docs" / "benchmarks"
    (out / "cylinder_drag.md").write_text("\n".join(L) + "\n")
    write_csv(out / "cylinder_drag.csv", rows)
    print("\n".join(L))


if __name__ == "__main__":
    main()
