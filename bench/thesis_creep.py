"""Does the thesis clot stop creeping in developed flow?  Bead speeds over a long run.

The thesis clot (thesis_re346_f1e5: Re 346, factor 1e5) starts in the developed channel
flow (``flow.inflow = poiseuille``) and runs for ``--time`` time units with the sealed
surface (the default) and with the porous one (``clot.surface = "porous"``), on one
grid, one run at a time in this process.  Every ``--every`` time units it records the
beads' mean speed over the last step (boundary and interior beads), the clot's load on
the wall (``wall_load_*``), the flow's kinetic energy and how fast the flow around the
clot still changes: the rms of du/dt over the cells within ``--near`` of the clot's
centre (from the last step), in units of U/T.  A Kelvin-Voigt clot under a steady load
settles at kappa/eta, the retardation rate, whatever its surface; where the load keeps
changing the clot follows it, and the flow's own rate of change says how much of what is
left is the flow's.  Writes docs/benchmarks/thesis_creep.md.

    .venv/bin/python bench/thesis_creep.py                   # 125x25, t = 150, ~20 min
    .venv/bin/python bench/thesis_creep.py --time 20 --md /tmp/c.md
"""
from __future__ import annotations

import argparse
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance

ROOT = Path(__file__).resolve().parents[1]
SCENE = "thesis_re346_f1e5"
SURFACES = {"sealed": [],
            "porous Da 1e-5": ["clot.surface=porous", "clot.darcy_number=1e-5"],
            "porous Da 1e-4": ["clot.surface=porous", "clot.darcy_number=1e-4"]}


def run(grid, surface, t_end, every, near, extra=()):
    from clot_petsc.clot.network import ANCHOR
    from clot_petsc.scene import resolve
    from clot_petsc.simulation import Simulation
    nx, ny = grid.split("x")
    ov = [f"domain.nx={nx}", f"domain.ny={ny}", "flow.inflow=poiseuille",
          "output.plots=false", "output.progress=0", "output.interval=0",
          "output.snapshots=[]", *SURFACES[surface], *extra]
    sim = Simulation(resolve(SCENE, ov))
    st, g, clot = sim.stepper, sim.grid, sim.clot
    net = clot.net
    law = clot.law
    ke = float(np.median(law.kappa / law.eta))
    moving = net.kind != ANCHOR
    c = net.X[moving].mean(axis=0)
    Xc, Yc = np.meshgrid((np.arange(g.nx) + 0.5) * g.hx, (np.arange(g.ny) + 0.5) * g.hy)
    zone = np.hypot(Xc - c[0], Yc - c[1]) < near
    rows, nxt, t0 = [], every, time.perf_counter()
    while st.t < t_end - 1e-9:
        last = st.t + st.dt >= nxt - 1e-9
        if last:
            X0, u0 = net.X.copy(), g.gather(st.u)
        sim.step()
        if not last:
            continue
        nxt += every
        h = clot.history[-1]
        sp = np.hypot(*(net.X - X0).T) / st.dt
        u1 = g.gather(st.u)
        dudt = (u1 - u0) / st.dt
        rows.append(dict(
            t=float(st.t), speed=float(sp[moving & clot.active].mean()),
            speed_max=float(sp[moving & clot.active].max()),
            wall_load=[h["wall_load_x"], h["wall_load_y"]],
            adhesion=[h["adhesion_x"], h["adhesion_y"]],
            bonds=int(h["bonds_alive"]), area=float(h["area"]),
            energy=float(0.5 * (u1 ** 2).sum() * g.hx * g.hy),
            flow_change=float(np.sqrt(np.mean(dudt[zone] ** 2)))))
        print(surface, json.dumps(rows[-1]), flush=True)
    return dict(surface=surface, grid=grid, kappa_over_eta=ke, rows=rows,
                wall_seconds=time.perf_counter() - t0, overrides=ov,
                commit=provenance.commit())


def write_md(results, a):
    L = ["# The thesis clot's creep in developed flow", "",
         f"Made by `bench/thesis_creep.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} "
         f"UTC (1 rank): {SCENE} on {a.grid} with `flow.inflow=poiseuille` (the developed "
         f"channel flow from the start), chorin, dt = 1e-3, to t = {a.time:g} (units of "
         "T = L/U).  *speed*: the moving beads' mean speed over one step, in U; *flow "
         f"change*: the rms of du/dt over the cells within {a.near:g} of the clot's "
         "centre, in U/T; *load*: the clot's load on the wall (diagnostics.csv "
         "`wall_load_*`).  Command: `python bench/thesis_creep.py --grid "
         f"{a.grid} --time {a.time:g}`.", ""]
    for r in results:
        rows = r["rows"]
        ke = r["kappa_over_eta"]
        L += [f"## {r['surface']} (kappa/eta = {ke:.4f} per T; wall "
              f"{r['wall_seconds']:.0f} s; commit {r.get('commit', 'not recorded')})", "",
              "| t | speed | largest speed | flow change | load x | load y | anchors y "
              "| bonds | area |", "|---|---|---|---|---|---|---|---|---|"]
        picks = sorted({0, 1, 2, 4} | {k for k in range(len(rows))
                                       if rows[k]["t"] % 10 < 1e-6 or k == len(rows) - 1})
        for k in picks:
            if k >= len(rows):
                continue
            w = rows[k]
            L.append(f"| {w['t']:g} | {w['speed']:.2e} | {w['speed_max']:.2e} | "
                     f"{w['flow_change']:.2e} | {w['wall_load'][0]:.4f} | "
                     f"{w['wall_load'][1]:.4f} | {w['adhesion'][1]:.4f} | {w['bonds']} | "
                     f"{w['area']:.5f} |")
        # the decay rate of the speed over the last half of the run, against kappa/eta
        t = np.array([w["t"] for w in rows])
        s = np.array([w["speed"] for w in rows])
        f = np.array([w["flow_change"] for w in rows])
        half = t >= t[-1] / 2
        rate = -np.polyfit(t[half], np.log(s[half]), 1)[0]
        frate = -np.polyfit(t[half], np.log(f[half]), 1)[0]
        L += ["", f"Over t = {t[half][0]:g} .. {t[-1]:g}: the speed falls at "
              f"{rate:.4f} per T (kappa/eta {ke:.4f}); the flow around the clot changes "
              f"at a rate that falls at {frate:.4f} per T; speed / flow change at the end "
              f"{s[-1] / f[-1]:.2e}.", ""]
    L += ["## Over the whole run", "",
          "| surface | speed at the end | speed / speed at t = 1 | area change from t = 1 | bonds "
          "snapped | flow change at the end |", "|---|---|---|---|---|---|"]
    for r in results:
        w0, w1 = r["rows"][0], r["rows"][-1]
        L.append(f"| {r['surface']} | {w1['speed']:.2e} | {w1['speed'] / w0['speed']:.1e} | "
                 f"{100 * (w1['area'] / w0['area'] - 1):+.2f} % | {w0['bonds'] - w1['bonds']} "
                 f"| {w1['flow_change']:.1e} |")
    Path(a.md).write_text("\n".join(L) + "\n")
    print("\n".join(L))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="125x25")
    ap.add_argument("--time", type=float, default=150.0)
    ap.add_argument("--every", type=float, default=1.0)
    ap.add_argument("--near", type=float, default=0.5)
    ap.add_argument("--surfaces", nargs="*", default=list(SURFACES))
    ap.add_argument("--json", default=str(ROOT / "docs" / "benchmarks" / "thesis_creep.json"))
    ap.add_argument("--md", default=str(ROOT / "docs" / "benchmarks" / "thesis_creep.md"))
    ap.add_argument("--from-json", nargs="*", default=None)
    a = ap.parse_args()
    if a.from_json is not None:
        results = [r for f in a.from_json for r in json.loads(Path(f).read_text())]
    else:
        results = [run(a.grid, s, a.time, a.every, a.near) for s in a.surfaces]
        Path(a.json).write_text(json.dumps(results, indent=1) + "\n")
    write_md(results, a)


if __name__ == "__main__":
    main()
