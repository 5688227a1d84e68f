"""Does the fluid resolve the clot's feet?  The stretch of the bonds that tie the clot's
outermost boundary beads to the wall, followed in time on refined grids, for networks of
several bead spacings.

    .venv/bin/python bench/foot_resolution.py                   # runs, then the report
    .venv/bin/python bench/foot_resolution.py --tabulate        # the report from the cache

The first bond to snap in the soft thesis clot is the bond from the boundary bead at its
upstream foot to that bead's wall anchor (docs/benchmarks/snap_convergence.md).  That bond
is half a bead spacing long and stands on the wall, so the flow that stretches it is the
flow within half a bead spacing of the wall at the clot's upstream corner: a grid resolves
the first snap only where its cells are well below that length, whatever it does for the
clot as a whole.  This benchmark measures it directly, without the snap's threshold: for
each ``--boundaries`` network (``clot.n_boundary``; the same network on every grid) and
each ``--grids`` grid it runs the scene ``thesis_re346_f1e5`` at ``clot.stiffness_factor =
1`` with the default markers (``clot.marker_spacing = 0.5``, ``clot.markers_per_edge =
4``: the snap_convergence study's settings) to ``--time`` and tabulates the stretch
(length / rest length) of the upstream and downstream foot bonds at the times ``--at``:
their change between successive grids, the observed order, and the cells across the foot
bond (its rest length / h).

Each finished run is kept in ``--cache`` (JSON) and not repeated; a grid named with ``@2``
runs on 2 ranks (through run/mpiexec).
"""
from __future__ import annotations

import argparse
import math
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance
from runcache import load, store

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "benchmarks"
SCENE = "thesis_re346_f1e5"


def key_of(grid, nb, t_end, ranks):
    return f"{grid}|nb={nb}|t={t_end:g}|ranks={ranks}"


def feet(net):
    """(upstream, downstream) foot bonds: the bonds from a boundary bead to a wall anchor
    with the smallest and the largest rest midpoint x."""
    ba = net.foot_bonds()
    mid = 0.5 * (net.X[net.bonds[ba, 0], 0] + net.X[net.bonds[ba, 1], 0])
    return int(ba[np.argmin(mid)]), int(ba[np.argmax(mid)])


def run_case(key, at):
    from petsc4py import PETSc
    from clot_petsc import checks, scene as sc
    from clot_petsc.simulation import Simulation
    grid, nb, t_end, ranks = key.split("|")
    nx, ny = (int(v) for v in grid.split("x"))
    t_end = float(t_end[2:])
    scene = sc.resolve(SCENE, [f"domain.nx={nx}", f"domain.ny={ny}", "clot.stiffness_factor=1",
                               f"clot.n_boundary={int(nb[3:])}", "clot.marker_spacing=0.5",
                               "clot.markers_per_edge=4", "time.dt=1e-3",
                               "time.scheme=chorin"])
    checks.enforce(scene, lambda w: None)
    t0 = time.perf_counter()
    sim = Simulation(scene)
    net = sim.clot.net
    up, down = feet(net)
    L0 = net.L0[[up, down]].copy()
    dt = scene["time"]["dt"]
    marks = {int(round(t / dt)): t for t in at if t <= t_end + 1e-12}
    stretch = {}
    for step in range(1, int(round(t_end / dt)) + 1):
        sim.step()
        if step in marks:
            d = net.X[net.bonds[[up, down], 0]] - net.X[net.bonds[[up, down], 1]]
            s = np.hypot(d[:, 0], d[:, 1]) / L0
            stretch[f"{marks[step]:g}"] = [float(v) if net.alive[b] else None
                                          for v, b in zip(s, (up, down))]
    g = sim.grid
    return dict(key=key, grid=grid, n_boundary=int(nb[3:]), ranks=int(ranks[6:]),
                h=float(min(g.hx, g.hy)), foot_bonds=[up, down], foot_length=L0.tolist(),
                stretch=stretch, wall_s=time.perf_counter() - t0,
                commit=provenance.commit(),
                date=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")


def get(a, key):
    data = load(a.cache)
    if key in data and not a.fresh:
        return data[key]
    ranks = int(key.rsplit("ranks=", 1)[1])
    print(f"running {key} ...", flush=True)
    if ranks == 1:
        store(a.cache, run_case(key, a.at_list))
    else:
        subprocess.run([str(ROOT / "run" / "mpiexec"), "-n", str(ranks), sys.executable,
                        __file__, "--case", key, "--cache", str(a.cache), "--at", a.at],
                       check=True)
    return load(a.cache)[key]


def report(a):
    data = load(a.cache)
    L = ["# Does the fluid resolve the clot's feet?", "",
         f"Made by `python bench/foot_resolution.py --boundaries {a.boundaries} --grids "
         f"{a.grids} --time {a.time:g} --at {a.at}`.  Scene `{SCENE}` with "
         "`clot.stiffness_factor=1` (the soft thesis clot, Re 346; chorin, dt = 1e-3, the "
         "default markers: `clot.marker_spacing=0.5`, `clot.markers_per_edge=4`).  The "
         "*foot bonds* tie the outermost boundary beads of the clot's base to their wall "
         "anchors; the upstream one is the first bond to snap "
         "(docs/benchmarks/snap_convergence.md).  Each cell is the bond's stretch minus 1 "
         "(length / rest length - 1) at time t; 'cells' is the bond's rest length / h; "
         "'change' is the difference to the next coarser grid, 'order' log2 of the ratio of "
         "successive changes (monotone triples only).", ""]
    for nb in a.boundary_list:
        rows = [data[k] for k in (key_of(g, nb, a.time, r) for g, r in a.grid_list)
                if k in data]
        if not rows:
            continue
        L += [f"## clot.n_boundary = {nb}: foot bonds {rows[0]['foot_length'][0]:.5f} "
              f"(upstream), {rows[0]['foot_length'][1]:.5f} (downstream) long", "",
              f"{_provenance(rows)}.", ""]
        for side, name in ((0, "upstream"), (1, "downstream")):
            L += [f"{name.capitalize()} foot:", "",
                  "| t | " + " | ".join(f"{r['grid']} ({r['foot_length'][side] / r['h']:.2f} "
                                        "cells)" for r in rows) + " | changes | orders |",
                  "|---|" + "---|" * (len(rows) + 2)]
            for t in a.at_list:
                v = [(r["stretch"].get(f"{t:g}") or [None, None])[side] for r in rows]
                e = [None if x is None else x - 1.0 for x in v]
                ch = [None if None in (p, q) else q - p for p, q in zip(e, e[1:])]
                od = []
                for c1, c2 in zip(ch, ch[1:]):
                    od.append("-" if None in (c1, c2) or c1 * c2 <= 0 or c2 == 0
                              else f"{math.log2(abs(c1) / abs(c2)):.2f}")
                L.append(f"| {t:g} | " + " | ".join("snapped" if x is None else f"{x:.4f}"
                                                    for x in e)
                         + " | " + ", ".join("-" if c is None else f"{c:+.4f}" for c in ch)
                         + " | " + (", ".join(od) or "-") + " |")
            L.append("")
    L += ["A negative order means the change grows with refinement: the grid does not yet "
          "resolve what stretches the bond.  Per network, the upstream foot's orders at the "
          "last time, against the cells across the bond on the finest grid of each triple:", ""]
    for nb in a.boundary_list:
        rows = [data[k] for k in (key_of(g, nb, a.time, r) for g, r in a.grid_list)
                if k in data]
        t = f"{a.at_list[-1]:g}"
        e = [(r["stretch"].get(t) or [None])[0] for r in rows]
        if len(rows) < 3 or None in e:
            continue
        ch = [q - p for p, q in zip(e, e[1:])]
        parts = [f"{math.log2(abs(c1) / abs(c2)):.2f} at {r['foot_length'][0] / r['h']:.2f} "
                 "cells" if c1 * c2 > 0 else f"- at {r['foot_length'][0] / r['h']:.2f} cells"
                 for c1, c2, r in zip(ch, ch[1:], rows[2:])]
        L.append(f"- n_boundary {nb}: " + ", ".join(parts))
    L += ["", "The foot's stretch converges only on grids that put several cells across the "
          "foot bond: a grid fine enough for the clot as a whole (its height, its "
          "adhesion) can be far too coarse for the first snap of a finely resolved "
          "network, whose foot bond is half a bead spacing long."]
    from clot_petsc.io.atomic import write_text
    write_text(OUT / "foot_resolution.md", "\n".join(L) + "\n")
    print("\n".join(L))


def _provenance(rows):
    commits = sorted({r["commit"] for r in rows})
    dates = sorted(r["date"] for r in rows)
    return (f"Commit {', '.join(commits)}; runs made {dates[0]} .. {dates[-1]}; wall s "
            + ", ".join(f"{r['grid']} {r['wall_s']:.0f}"
                        + (f" ({r['ranks']} ranks)" if r["ranks"] > 1 else "") for r in rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--boundaries", default="25,50,100", help="clot.n_boundary values")
    ap.add_argument("--grids", default="250x50,500x100,1000x200,2000x400@2")
    ap.add_argument("--time", type=float, default=2.0, help="end of each run")
    ap.add_argument("--at", default="0.25,0.5,1,1.5,2", help="times of the table")
    ap.add_argument("--cache", type=Path, default=OUT / "foot_resolution.json")
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--tabulate", action="store_true")
    ap.add_argument("--case", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    a.at_list = [float(v) for v in a.at.split(",")]
    a.boundary_list = [int(v) for v in a.boundaries.split(",")]
    a.grid_list = [(g.partition("@")[0], int(g.partition("@")[2] or 1))
                   for g in a.grids.split(",")]
    if a.case:
        from petsc4py import PETSc
        r = run_case(a.case, a.at_list)
        if PETSc.COMM_WORLD.getRank() == 0:
            store(a.cache, r)
        return
    if not a.tabulate:
        for nb in a.boundary_list:
            for g, ranks in a.grid_list:
                get(a, key_of(g, nb, a.time, ranks))
    report(a)


if __name__ == "__main__":
    main()
