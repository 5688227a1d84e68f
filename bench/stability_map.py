"""The full stability map: outcome of every extreme case, as a table and figure.

Two maps, each case classified by clot_petsc.stability.classify (clean / refused /
stopped / garbage), developed Poiseuille flow from the start (the harshest start):

1. clot: Re in {1, 10, 100, 346, 1000, 2000} x stiffness factor in {1e2 ... 1e6} x
   coupling {implicit, explicit}, thesis geometry 250 x 50, dt = 1e-3, 300 steps;
2. flow only: Re x dt in {1e-3, 5e-3, 1e-2, 2e-2, 4e-2} (up to the advective limit
   and beyond), coarse 60 x 12 and fine 240 x 48 grids, 300 steps.

    .venv/bin/python bench/stability_map.py     # -> docs/benchmarks/stability_map.{md,csv,png}
"""
from __future__ import annotations

import csv
import itertools
import time
from datetime import datetime, timezone
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from clot_petsc.stability import classify  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RES = [1, 10, 100, 346, 1000, 2000]
FACTORS = [1e2, 1e3, 1e4, 1e5, 1e6]
DTS = [1e-3, 5e-3, 1e-2, 2e-2, 4e-2]
CODE = {"clean": 0, "refused": 1, "stopped": 2, "garbage": 3}
STEPS = 300


def main():
    rows = []
    t0 = time.perf_counter()
    for Re, f, c in itertools.product(RES, FACTORS, ("implicit", "explicit")):
        o, d = classify("thesis_re346_f1e5", [f"flow.Re={Re}", f"clot.stiffness_factor={f}",
                                              f"clot.coupling={c}", "flow.inflow=poiseuille",
                                              "output.plots=false"], STEPS)
        rows.append(dict(map="clot", Re=Re, factor=f, coupling=c, grid="250x50", dt=1e-3,
                         outcome=o, why=d.get("why", "")[:140],
                         max_stretch=d.get("max_stretch", "")))
        print(rows[-1], flush=True)
    for Re, dt, (nx, ny) in itertools.product(RES, DTS, ((60, 12), (240, 48))):
        o, d = classify("channel_quick", [f"flow.Re={Re}", f"time.dt={dt}", f"domain.nx={nx}",
                                          f"domain.ny={ny}", "flow.inflow=poiseuille"], STEPS)
        rows.append(dict(map="flow", Re=Re, factor="", coupling="", grid=f"{nx}x{ny}", dt=dt,
                         outcome=o, why=d.get("why", "")[:140], max_stretch=""))
        print(rows[-1], flush=True)
    wall = time.perf_counter() - t0
    out = ROOT / "docs" / "benchmarks"
    with open(out / "stability_map.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    figure(rows, out / "stability_map.png")
    counts = {k: sum(r["outcome"] == k for r in rows) for k in CODE}
    lines = ["# Stability map", "",
             f"Made by `bench/stability_map.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
             f"UTC in {wall:.0f} s; {len(rows)} cases, {STEPS} steps each, developed Poiseuille "
             "flow from the start.  Outcomes: " + ", ".join(f"{k} {v}" for k, v in counts.items())
             + ".  *garbage* (a run that finishes with non-finite or unbounded fields) must be 0.",
             "", "![map](stability_map.png)", "",
             "| map | Re | factor | coupling | grid | dt | outcome | why |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['map']} | {r['Re']} | {r['factor']} | {r['coupling']} | {r['grid']} "
                     f"| {r['dt']} | {r['outcome']} | {r['why'].replace('|', '/')} |")
    (out / "stability_map.md").write_text("\n".join(lines) + "\n")


def figure(rows, path):
    cmap = matplotlib.colors.ListedColormap(["#4caf50", "#2196f3", "#ff9800", "#e91e63"])
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    panels = [("clot", "implicit", None), ("clot", "explicit", None),
              ("flow", None, "60x12"), ("flow", None, "240x48")]
    for ax, (m, c, grid) in zip(axes, panels):
        cols = FACTORS if m == "clot" else DTS
        Z = np.full((len(RES), len(cols)), np.nan)
        for r in rows:
            if r["map"] != m or (c and r["coupling"] != c) or (grid and r["grid"] != grid):
                continue
            Z[RES.index(r["Re"]), cols.index(r["factor"] if m == "clot" else r["dt"])] = \
                CODE[r["outcome"]]
        ax.imshow(Z, cmap=cmap, vmin=-0.5, vmax=3.5, origin="lower", aspect="auto")
        ax.set_yticks(range(len(RES)), [str(x) for x in RES])
        ax.set_xticks(range(len(cols)), [f"{x:g}" for x in cols])
        ax.set_ylabel("Re")
        ax.set_xlabel("stiffness factor" if m == "clot" else "dt")
        ax.set_title(f"clot, {c} coupling" if m == "clot" else f"flow only, {grid}", fontsize=9)
    handles = [matplotlib.patches.Patch(color=cmap(i), label=k) for k, i in CODE.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
