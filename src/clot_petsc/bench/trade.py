"""Speed against accuracy: error against wall time for the knobs users turn.

Three problems with a known or reference answer:

1. start-up Poiseuille (exact series): grid (ny 8..64, nx = 5 ny), scheme (chorin,
   ab2cn), dt, solver family; error = max |u - exact| at t = 0.5, Re = 10;
2. flow past a tethered cylinder (Re 100, developed inflow): drag at t = 3 against the
   finest-grid run, for grids and delta kernels;
3. the thesis clot made soft enough to snap (Re 346, stiffness factor 1, a 25-bead
   network): times of the first snap, the first embolus and half the clot broken away
   against the converged reference, from the runs of
   ``bench/snap_convergence.py`` (its committed docs/benchmarks/snap_convergence.json:
   grids and marker settings, each run's wall time), not run again here; and the bead
   network's resolution (``clot.n_boundary``) at a fixed grid: the mean over the random
   interiors against the finest network's mean, with one interior's scatter beside it.

Writes ``docs/benchmarks/trade.md``, ``trade.csv`` and the Pareto plot ``trade.png``
(error against wall time, the non-dominated settings joined).

    .venv/bin/python -m clot_petsc bench trade [--quick]
"""
from __future__ import annotations

import argparse
import csv
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]


def poiseuille(ny, scheme, dt, solver, T=0.5, Re=10.0):
    from ..fluid.inflow import make_inflow
    from ..fluid.stepper import Stepper
    from ..grid import MACGrid
    g = MACGrid(5.0, 1.0, 5 * ny, ny)
    ex = make_inflow("startup_poiseuille", Re, 1.0)
    t0 = time.perf_counter()
    st = Stepper(g, Re, dt, ex, scheme=scheme, pressure_solver=solver, velocity_solver=solver)
    for _ in range(int(round(T / dt))):
        st.step()
    wall = time.perf_counter() - t0
    err = float(np.abs(g.owned_array(st.u) - ex(st.t, g.coords("u")[1])).max())
    return wall, err


def sim_run(scene, overrides, steps, until=None):
    """Run ``steps`` steps (or, with ``until``, stop once ``until(sim)`` is true)."""
    from .. import scene as sc
    from ..simulation import Simulation
    t0 = time.perf_counter()
    sim = Simulation(sc.resolve(scene, overrides + [f"time.steps={steps}",
                                                    "output.plots=false"]))
    for _ in range(steps):
        sim.step()
        if until is not None and until(sim):
            break
    return time.perf_counter() - t0, sim


def main(argv=None):
    ap = argparse.ArgumentParser(prog="clot_petsc bench trade")
    ap.add_argument("--quick", action="store_true", help="fewer settings (a smoke run)")
    a = ap.parse_args(argv)
    rows = []

    def add(problem, setting, wall, err, quantity):
        rows.append(dict(problem=problem, setting=setting, wall_s=wall, error=err,
                         quantity=quantity))
        print(rows[-1], flush=True)

    # 1. start-up Poiseuille against the exact series
    nys = (8, 16) if a.quick else (8, 16, 32, 64)
    for scheme in ("chorin", "ab2cn"):
        for ny in nys:
            for dt in ((0.01,) if a.quick else (0.02, 0.005, 0.00125)):
                w, e = poiseuille(ny, scheme, dt, "fft")
                add("poiseuille", f"{scheme} ny={ny} dt={dt:g} fft", w, e, "max|u-exact|")
    for solver in ("amg", "pfmg", "direct", "jacobi"):
        w, e = poiseuille(32 if not a.quick else 16, "ab2cn", 0.005, solver)
        add("poiseuille", f"ab2cn ny={32 if not a.quick else 16} dt=0.005 {solver}", w, e,
            "max|u-exact|")
    # 2. tethered cylinder: drag against the finest grid
    grids = ((100, 20), (200, 40)) if a.quick else ((100, 20), (200, 40), (400, 80))
    steps = 200 if a.quick else 3000  # t = 3: past the impulsive start (interior fluid)
    drags = {}
    for nx, ny in grids:
        for kern in (("peskin4",) if (nx, ny) == grids[-1] or a.quick else
                     ("peskin4", "cosine4", "roma3", "hat2")):
            w, sim = sim_run("obstacle_cylinder", [f"domain.nx={nx}", f"domain.ny={ny}",
                                                   f"obstacle.kernel={kern}",
                                                   "obstacle.radius=0.15"], steps)
            drags[(nx, ny, kern)] = (w, sim.obstacle.history[-1]["drag"])
    ref = drags[(*grids[-1], "peskin4")][1]
    for (nx, ny, kern), (w, d) in drags.items():
        if (nx, ny) != grids[-1]:
            add("cylinder", f"{nx}x{ny} {kern}", w, abs(d - ref) / abs(ref), "rel. drag error")
    # 3. the soft thesis clot's first snap and first embolus: the runs of the detachment
    # convergence study (bench/snap_convergence.py, its committed cache), each against
    # the study's converged reference, its finest one-rank grid at the study's settings
    study = ROOT / "docs" / "benchmarks" / "snap_convergence.json"
    runs = json.loads(study.read_text()) if study.exists() else {}
    clot_rows = clot_trade(runs) if runs else []
    for row in clot_rows + (clot_network_trade(runs) if runs else []):
        add("soft clot", row["setting"], row["wall_s"], row["error"], row["quantity"])
    write(rows, a)
    if not clot_rows:
        print(f"no soft-clot rows: {study} is missing (run bench/snap_convergence.py)")


def _thesis_rule(r):
    """Whether a convergence-study run is a one-scheme baseline: chorin at dt 1e-3, each
    bond snapping at its own stretch and one ratio (no snap length, no reference)."""
    return (r["scheme"] == "chorin" and r["dt"] == 1e-3 and not r.get("snap_length")
            and not r.get("snap_reference"))


def clot_trade(runs, spacing=0.5, per_edge=4, n_boundary=25):
    """Rows (setting, wall_s, error, quantity) of the soft clot's event times from the
    convergence study's ``runs`` (its JSON cache): every one-rank chorin run at dt 1e-3
    of the network with ``n_boundary`` boundary beads (seed 0, the thesis's rupture rule)
    against the finest grid at the study's marker settings (``spacing`` cells,
    ``per_edge`` markers per edge), the reference.

    The default network is the one whose events the study's grids converge (its foot
    bond spans up to 6 cells there: docs/benchmarks/foot_resolution.md); a reference
    that is not converged would make every error meaningless."""
    pick = [r for r in runs.values() if _thesis_rule(r) and r["n_boundary"] == n_boundary
            and not r.get("seed") and r["first_snap"]]
    main = [r for r in pick if r["spacing"] == spacing and r["per_edge"] == per_edge]
    if not main:
        return []
    ref = min(main, key=lambda r: r["h"])   # (the finest grid, on whatever ranks)
    out = []
    for r in sorted(pick, key=lambda r: (-r["h"], -r["marker_length"])):
        if r is ref or r["ranks"] != 1:   # (a 2-rank run repeats its 1-rank twin)
            continue
        setting = (f"{r['grid']}, markers {r['spacing']:g} h / {r['per_edge']} per edge"
                   f" (s = {r['marker_length']:.3g})")
        for name, text in (("first_snap", "first-snap"), ("first_embolus", "first-embolus"),
                           ("half_shed", "half-shed")):
            if r.get(name) and ref.get(name):
                out.append(dict(setting=setting, wall_s=r["wall_s"],
                                error=abs(r[name]["t"] - ref[name]["t"]) / ref[name]["t"],
                                quantity=f"rel. error of the {text} time against "
                                         f"{ref['grid']} ({n_boundary} boundary beads)"))
    return out


def clot_network_trade(runs, grid="500x100", spacing=0.5, per_edge=4, min_interiors=3):
    """Rows (setting, wall_s, error, quantity) of the bead network's resolution: for each
    ``clot.n_boundary`` run on ``grid`` with at least ``min_interiors`` random interiors
    (one-rank chorin runs at dt 1e-3, the thesis's rupture rule), the mean of each event
    time over its interiors against the finest network's mean; ``wall_s`` is one run's
    mean wall time.  The setting also gives one interior's scatter (the standard
    deviation over the interiors, relative): the error a single run carries on top.

    A random network's detachment time is a property of the network's statistics, not of
    one realisation (docs/benchmarks/snap_convergence.md), so the reference is a mean."""
    by = {}
    for r in runs.values():
        if (_thesis_rule(r) and r["grid"] == grid and r["ranks"] == 1
                and r["spacing"] == spacing and r["per_edge"] == per_edge):
            by.setdefault(r["n_boundary"], []).append(r)
    nets = sorted(nb for nb, rs in by.items() if len(rs) >= min_interiors)
    if len(nets) < 2:
        return []
    ref_nb = nets[-1]
    out = []
    for name, text in (("first_snap", "first-snap"), ("first_embolus", "first-embolus"),
                       ("half_shed", "half-shed")):
        ref = [r[name]["t"] for r in by[ref_nb] if r.get(name)]
        if len(ref) < min_interiors:
            continue
        for nb in nets[:-1]:
            ts = [r[name]["t"] for r in by[nb] if r.get(name)]
            if len(ts) < min_interiors:
                continue
            mean = float(np.mean(ts))
            out.append(dict(
                setting=f"{grid}, n_boundary {nb} ({len(ts)} interiors; one interior's "
                        f"sd {np.std(ts, ddof=1) / mean:.1%})",
                wall_s=float(np.mean([r["wall_s"] for r in by[nb]])),
                error=abs(mean - np.mean(ref)) / np.mean(ref),
                quantity=f"rel. error of the mean {text} time over interiors against "
                         f"n_boundary {ref_nb} on {grid}"))
    return out


def pareto(points):
    """Indices of the non-dominated (wall, error) points, by increasing wall time."""
    order = sorted(range(len(points)), key=lambda k: (points[k][0], points[k][1]))
    best, keep = float("inf"), []
    for k in order:
        if points[k][1] < best:
            keep.append(k)
            best = points[k][1]
    return keep


def write(rows, a):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    out = ROOT / "docs" / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "trade.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    lines = ["# Speed against accuracy", "",
             f"Made by `python -m clot_petsc bench trade{' --quick' if a.quick else ''}` on "
             f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC (1 rank, 2-core Xeon; wall "
             "times include set-up).  Pareto-optimal settings per problem are marked *.", ""]
    for prob in dict.fromkeys(r["problem"] for r in rows):
        rs = [r for r in rows if r["problem"] == prob]
        for q in dict.fromkeys(r["quantity"] for r in rs):
            sub = [r for r in rs if r["quantity"] == q]
            pts = [(r["wall_s"], r["error"]) for r in sub]
            front = set(pareto(pts))
            lines += [f"## {prob}: {q}", "", "| setting | wall s | error | |", "|---|---|---|---|"]
            for k, r in enumerate(sub):
                lines.append(f"| {r['setting']} | {r['wall_s']:.3g} | {r['error']:.3g} | "
                             f"{'*' if k in front else ''} |")
            lines.append("")
            P = np.array(pts)
            pl = ax.loglog(P[:, 0], np.maximum(P[:, 1], 1e-16), "o", ms=4, label=f"{prob}: {q}")
            F = P[sorted(front, key=lambda k: pts[k][0])]
            ax.loglog(F[:, 0], np.maximum(F[:, 1], 1e-16), "-", color=pl[0].get_color(), lw=0.8)
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("error")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "trade.png", dpi=110)
    plt.close(fig)
    # observed orders of the Poiseuille study, to compare with the convergence tests
    lines += ["## Orders observed here (compare tests/test_channel_flow.py)", ""]
    for scheme in ("chorin", "ab2cn"):
        sub = [r for r in rows if r["problem"] == "poiseuille" and r["setting"].startswith(scheme)
               and r["setting"].endswith("fft")]
        by = {}
        for r in sub:
            ny = int(r["setting"].split("ny=")[1].split()[0])
            dt = float(r["setting"].split("dt=")[1].split()[0])
            by.setdefault(dt, []).append((ny, r["error"]))
        for dt, pairs in sorted(by.items()):
            pairs.sort()
            e = np.array([p[1] for p in pairs])
            if len(e) > 1:
                o = np.log2(e[:-1] / e[1:])
                lines.append(f"- {scheme}, dt = {dt:g}: errors {', '.join(f'{x:.2e}' for x in e)} "
                             f"over ny = {', '.join(str(p[0]) for p in pairs)}; orders "
                             f"{', '.join(f'{x:.2f}' for x in o)}")
    lines += ["", "![pareto](trade.png)", ""]
    (out / "trade.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
