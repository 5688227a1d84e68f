"""Drag and lift of a rigid (stiffly tethered) cylinder against the Schaefer & Turek
benchmark 2D-1, at 10, 20, 40 cells per diameter.

    .venv/bin/python bench/cylinder_drag.py      # -> docs/benchmarks/cylinder_drag.md/csv

Benchmark: Schaefer & Turek 1996, "Benchmark computations of laminar flow around a
cylinder" (Notes Numer. Fluid Mech. 52, 547-566), case 2D-1: channel of height H = 0.41
and length 2.2, cylinder of diameter D = 0.1 centred at (0.2, 0.2), parabolic inflow of
peak 0.3 (mean U = 0.2), nu = 1e-3, Re = U D / nu = 20, steady.  Reference values: the high-precision ones
usually quoted for 2D-1, C_D = 5.57953523384, C_L = 0.010618948146 (the 1996 paper
gives the bounds 5.57-5.59 and 0.0104-0.0110), C = 2 F / (rho U^2 D).

The project's dimensionless scene has the channel height as the length unit and the
mean inflow speed as the velocity unit, so the benchmark is lx = 2.2 / 0.41, ly = 1,
centre (0.2 / 0.41, 0.2 / 0.41), radius 0.05 / 0.41, flow.Re = U H / nu = 82, inflow
"poiseuille" (developed, mean 1), and C_D = 2 F / D with F the dimensionless force per
unit depth and D = 0.1 / 0.41.  The outflow differs: the benchmark's is do-nothing
(nu du/dn - p n = 0), the project's du/dx = 0 with p~ = 0 (docs/model.md, closures).
Both hold a developed Poiseuille profile exactly; 15 diameters behind a Re 20 cylinder
the flow is that profile, so the difference is negligible here.

The force is the one the markers put on the fluid over the step (F0 - dt K U, the
implicit coupling's), summed with the opposite sign: in a steady state it is the force
of the fluid on the body.  Square cells, h = D / n, dt = 0.25 h (Courant number 0.375 at
the inflow's peak), ab2cn, from the developed channel flow to t = 4 (about 0.8
channel-throughs at the mean speed; the drag's last time unit changed it by the
'drift' column).

Configurations: the old obstacle defaults (markers 0.5 h apart, tether 1e4), the
rigid limit without the offset (markers h apart, tether 1e6), and the defaults now
(the same, markers retracted by the kernel's effective-surface offset, 0.5 h for
peskin4: obstacle.retract = -1).
"""
from __future__ import annotations

import argparse
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from clot_petsc.io.atomic import write_csv
from provenance import cpu

ROOT = Path(__file__).resolve().parents[1]

H = 0.41
D, LX, C0 = 0.1 / H, 2.2 / H, 0.2 / H
RE = 0.2 * H / 1e-3
CD_REF, CL_REF = 5.57953523384, 0.010618948146

CONFIGS = {
    "old": dict(label="old defaults: spacing 0.5 h, tether 1e4, no offset (not steady)",
                keys=["obstacle.spacing=0.5", "obstacle.stiffness=1e4",
                      "obstacle.retract=0"]),
    "rigid": dict(label="spacing 1.0 h, tether 1e6, no offset",
                  keys=["obstacle.spacing=1.0", "obstacle.stiffness=1e6",
                        "obstacle.retract=0"]),
    "default": dict(label="defaults now: spacing 1.0 h, tether 1e6, markers retracted "
                          "by the kernel's offset", keys=[]),
}


FINDINGS = """## What the table shows

- **The old defaults never settle.**  Markers 0.5 h apart on tethers of 1e4 creep along
  the surface: their offsets grow (0.07 h at t = 8, 0.17 h at t = 24 at 10 cells per
  diameter) and the drag rises by about 0.5 % per time unit (7.82 at t = 4, 8.04 at
  t = 24).  They are also 5-9 times slower (more markers, more marker iterations).
- **Markers h apart on tethers of 1e6 are the rigid limit** and steady: at 10 cells per
  diameter the tethers 1e5, 1e6, 1e8 give C_D 6.15590, 6.15578, 6.15577, and dt = 0.125 h
  gives the same 6.15578 (the coupling's viscous splitting does not reach the steady
  state).  Markers closer than a cell over-constrain the marker system (more no-slip
  points than the grid resolves): with 1e6 the drag is 6.16, 6.26, 7.07, 8.33 at marker
  spacings 1.0, 0.85, 0.7, 0.5 h.  Kernels at spacing h (10 cells per diameter): roma3
  5.960, hat2 6.064, peskin4 6.156, cosine4 6.160, peskin6 6.292 -- the wider the
  kernel, the larger the body the fluid sees.
- **Why 'rigid' is first order and 5 % high at 20 cells per diameter:** the regularised
  delta function puts the no-slip surface outside the markers.  Measured independently on
  a flat IB plate (a rectangle 0.2 thick from x = 0.5 to 4.5 in a 5 x 1 channel, Re 10-40,
  the zero of the gap's parabolic profile at x = 2.5 fitted through the cells more than
  2.5 h from the markers): 0.50 h outside the markers for peskin4 and cosine4 at
  ny = 40, for three sub-cell positions of the plate and for markers 0.5 h or 1.0 h apart
  (0.44 h at ny = 80); 0.30 h for roma3 and hat2; 0.61 h for peskin6.  With the markers
  retracted by 0.5 h the plate's effective wall is on its outline to 0.002 h.
- **'default' retracts the markers by that offset** (obstacle.retract = -1: 0.5 h for
  peskin4; the known effective-radius calibration of diffuse-interface IB, e.g.
  Breugem 2012, J. Comput. Phys. 231, 0.3 h for Roma's kernel; here taken from the plate,
  not fitted to the cylinder).  C_D is then within 1.1 % of the reference at 10, 20 and
  40 cells per diameter.  Its error is no longer a clean power of h (-0.18, -1.04,
  -0.47 %): what is left is of the size of the offset's own variation with h (0.50 ->
  0.44 h on the plate) and of the circle's placement relative to the cells, so an order
  from these three grids means little; from 20 to 40 it is 1.15.
- C_L (reference 0.0106) is a small difference of large forces; it converges to the
  reference with the retraction (0.0137, 0.0117, 0.0106) and is 16 % high at 40 cells
  per diameter without it.
- **At 80 cells per diameter** (1760 x 328 cells) the error is -0.27 %: from 20 to 80
  the drag rises monotonically (5.52148, 5.55333, 5.56457), self-convergence order 1.50
  from the three differences' ratio, and the finest three extrapolate to 0.16 % below
  the reference (the outflow closure and the offset's own variation are of that size);
  against the reference the error falls at order 1.15 (20 -> 40) and 0.81 (40 -> 80).
"""


def overrides(cells_per_d, T, cfl=0.25, extra=()):
    h = D / cells_per_d
    ny, nx = int(round(1.0 / h)), int(round(LX / h))
    dt = cfl * h
    steps = int(round(T / dt))
    return [f"domain.nx={nx}", f"domain.ny={ny}", f"domain.lx={LX!r}", f"flow.Re={RE!r}",
            "flow.inflow=poiseuille", f"obstacle.cx={C0!r}", f"obstacle.cy={C0!r}",
            f"obstacle.radius={D / 2!r}", f"time.dt={dt!r}", f"time.steps={steps}",
            "time.scheme=ab2cn", *extra], steps, h


def coefficients(cells_per_d, T=4.0, extra=()):
    """(C_D, C_L, drift of C_D over the last time unit, largest marker offset / h,
    markers, wall s) of one run."""
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    ov, steps, h = overrides(cells_per_d, T, extra=extra)
    t0 = time.perf_counter()
    sim = Simulation(sc.resolve("obstacle_cylinder", ov))
    for _ in range(steps):
        sim.step()
    wall = time.perf_counter() - t0
    hist = sim.obstacle.history
    cd = np.array([2 * r["drag"] / D for r in hist])
    t = np.array([r["t"] for r in hist])
    k = np.searchsorted(t, t[-1] - 1.0)
    return dict(cd=cd[-1], cl=2 * hist[-1]["lift"] / D, drift=abs(cd[-1] - cd[k]) / cd[-1],
                offset=hist[-1]["max_offset"] / h, markers=len(sim.obstacle.X), wall_s=wall)


def order(vals, ns):
    """Observed orders from consecutive refinements (by the differences, and by the
    errors against the reference)."""
    out = []
    for k in range(2, len(vals)):
        a, b = vals[k - 1] - vals[k - 2], vals[k] - vals[k - 1]
        r = np.log(ns[k] / ns[k - 1])
        p_self = np.log(abs(a) / abs(b)) / r if a * b > 0 else float("nan")
        out.append(p_self)
    return out


def _read(csv):
    """The rows of an earlier table (cylinder_drag.csv)."""
    import csv as _csv
    with open(csv) as f:
        rows = [{k: (v if k == "config" else float(v)) for k, v in r.items()}
                for r in _csv.DictReader(f)]
    for r in rows:
        r["cells_per_d"], r["markers"] = int(r["cells_per_d"]), int(r["markers"])
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", default="10,20,40")
    ap.add_argument("--configs", default="old,rigid,default")
    ap.add_argument("--old-cells", default="10,20",
                    help="cells per diameter of the old defaults (slow to settle)")
    ap.add_argument("--T", type=float, default=4.0)
    ap.add_argument("--table-only", action="store_true",
                    help="rewrite the .md from the .csv without running")
    ap.add_argument("--add", action="store_true",
                    help="keep the .csv's other rows: run only --configs x --cells and "
                         "put them in (a run replaces its configuration's row at its cells)")
    a = ap.parse_args()
    csv = ROOT / "docs" / "benchmarks" / "cylinder_drag.csv"
    rows = _read(csv) if a.table_only or a.add else []
    if a.table_only:
        a.configs = ",".join(dict.fromkeys(r["config"] for r in rows))
    for name in ([] if a.table_only else a.configs.split(",")):
        cells = a.old_cells if name == "old" else a.cells
        for n in (int(v) for v in cells.split(",")):
            r = coefficients(n, a.T, CONFIGS[name]["keys"])
            r.update(config=name, cells_per_d=n, err_cd=(r["cd"] - CD_REF) / CD_REF,
                     err_cl=(r["cl"] - CL_REF) / CL_REF)
            print(f"{name} {n}: C_D {r['cd']:.5f} ({100 * r['err_cd']:+.2f} %), C_L "
                  f"{r['cl']:.5f}, drift {r['drift']:.1e}, {r['wall_s']:.0f} s", flush=True)
            rows = [q for q in rows if (q["config"], q["cells_per_d"]) != (name, n)] + [r]
    ran = a.configs
    if a.add:   # every configuration of the table, in the order of CONFIGS, coarse to fine
        rows.sort(key=lambda r: (list(CONFIGS).index(r["config"]), r["cells_per_d"]))
        a.configs = ",".join(dict.fromkeys(r["config"] for r in rows))
    stamp = f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M}"
    added = f"{ran} at {a.cells} cells per diameter"
    L = ["# Rigid cylinder: drag and lift against Schaefer & Turek 2D-1", "",
         (f"Rows of earlier runs of `python bench/cylinder_drag.py` (cylinder_drag.csv), "
          f"the table written on {stamp} UTC (`--table-only`)." if a.table_only else
          f"Made by `python bench/cylinder_drag.py` on {stamp} UTC (1 rank, {cpu()}, "
          "shared with other jobs: wall times are rough)" + (
              f"; the rows of {added} then put into the table of an earlier run "
              "(`--add`)." if a.add else ".")),
         "",
         "Reference (Schaefer & Turek 1996, case 2D-1, Re 20, steady): "
         f"C_D = {CD_REF}, C_L = {CL_REF}.  Mapped onto the dimensionless scene: "
         f"lx = {LX:.5f}, ly = 1, centre ({C0:.5f}, {C0:.5f}), radius {D / 2:.5f}, "
         f"Re = {RE:g} (channel height and mean speed), poiseuille inflow; "
         "outflow du/dx = 0, p~ = 0 instead of the benchmark's do-nothing.  Square cells, "
         f"dt = 0.25 h, ab2cn, t = {a.T:g}; 'drift' is the relative change of C_D over the "
         "last time unit, 'offset' the largest marker displacement from its tether point.",
         "",
         "| configuration | cells / D | grid | markers | C_D | error | order | C_L | "
         "drift | offset / h | wall s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for name in a.configs.split(","):
        rs = [r for r in rows if r["config"] == name]
        ns = [r["cells_per_d"] for r in rs]
        errs = [abs(r["err_cd"]) for r in rs]
        p_ref = [float("nan")] + [np.log(errs[k - 1] / errs[k]) / np.log(ns[k] / ns[k - 1])
                                  for k in range(1, len(rs))]
        p_self = order([r["cd"] for r in rs], ns)
        for k, r in enumerate(rs):
            r["order_vs_ref"] = p_ref[k]
            ov, _, _ = overrides(r["cells_per_d"], a.T)
            grid = f"{ov[0].split('=')[1]}x{ov[1].split('=')[1]}"
            L.append(f"| {name} | {r['cells_per_d']} | {grid} | {r['markers']} | "
                     f"{r['cd']:.5f} | {100 * r['err_cd']:+.2f} % | "
                     f"{'' if k == 0 else f'{p_ref[k]:.2f}'} | {r['cl']:.5f} | "
                     f"{r['drift']:.1e} | {r['offset']:.1e} | {r['wall_s']:.0f} |")
        if p_self:
            # (the limit the finest three extrapolate to, where they converge)
            p, d = p_self[-1], rs[-1]["cd"] - rs[-2]["cd"]
            cd = rs[-1]["cd"] + d / (2 ** p - 1) if np.isfinite(p) else None
            limit = ("" if cd is None else f"; the finest three extrapolate to {cd:.4f} "
                     f"({100 * (cd / CD_REF - 1):+.2f} % of the reference)")
            notes.append(f"- {name} ({CONFIGS[name]['label']}): self-convergence order "
                         f"{', '.join(f'{p:.2f}' for p in p_self)} from the differences of "
                         f"consecutive grids{limit}")
        else:
            notes.append(f"- {name}: {CONFIGS[name]['label']}")
    L += ["", "'order' is log(e_coarse / e_fine) / log 2 of the C_D errors against the "
          "reference.", ""] + notes + ["", FINDINGS]
    out = ROOT / "docs" / "benchmarks"
    (out / "cylinder_drag.md").write_text("\n".join(L) + "\n")
    write_csv(out / "cylinder_drag.csv", rows)
    print("\n".join(L))


if __name__ == "__main__":
    main()
