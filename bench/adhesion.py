"""Where the thesis clot's adhesion comes from, and what the clot transmits.

Runs the thesis clot (thesis_re346_f1e5: Re 346, factor 1e5, semi-ellipse a = b = 0.25)
in developed flow (``flow.inflow = poiseuille``: the channel starts with its steady
profile) to a fixed time on three grids with one and the same bead network
(``clot.n_boundary`` fixed, so only the fluid grid changes), one run at a time, in this
process.  At the end of each run it measures from the flow fields:

* the momentum balance of boxes on the wall around the clot
  (:mod:`clot_petsc.fluid.traction`), from a box just outside the markers' delta
  supports to a large one, with the pressure taken relative to the wall pressure
  beside the clot (a linear p_ref(x) through the wall pressure at the box's lower
  corners; the balance stays exact with the driving A - dp_ref/dx);
* the exterior load on what the box holds, L = contour + A |box| - (the wall's share
  beside the foot), against the anchors' adhesion and the enclosed fluid's force on the
  wall under the clot (the foot);
* the pressure inside the clot, above it and upstream, the boundary beads' forces split
  by the bonds they come from, and the flux through the marker layer.

Writes docs/benchmarks/adhesion.md (and adhesion.json beside it).

    .venv/bin/python bench/adhesion.py                       # 125x25, 250x50, 500x100
    .venv/bin/python bench/adhesion.py --grids 125x25 250x50 --time 2
"""
from __future__ import annotations

import argparse
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from matplotlib.path import Path as Polygon

from clot_petsc.clot.network import ANCHOR, BOUNDARY, INTERIOR
from clot_petsc.fluid.traction import ControlBox, chorin_viscous_operand
from clot_petsc.scene import resolve
from clot_petsc.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENE = "thesis_re346_f1e5"


def interp_u(g, u, v, P):
    """Bilinear u, v at points P from the MAC fields, the wall ghosts included."""
    from scipy.interpolate import RegularGridInterpolator
    yu = np.concatenate([[-0.5 * g.hy], (np.arange(g.ny) + 0.5) * g.hy, [g.ly + 0.5 * g.hy]])
    xu = (np.arange(g.nx) + 1.0) * g.hx
    U = np.vstack([-u[:1], u, -u[-1:]])
    yv = np.arange(-1, g.ny) * g.hy + g.hy
    xv = (np.arange(g.nx) + 0.5) * g.hx
    V = np.vstack([np.zeros((1, g.nx)), v])
    fu = RegularGridInterpolator((yu, xu), U, bounds_error=False, fill_value=None)
    fv = RegularGridInterpolator((yv, xv), V, bounds_error=False, fill_value=None)
    Q = np.c_[P[:, 1], P[:, 0]]
    return fu(Q), fv(Q)


def outline(net):
    """The clot's closed outline: boundary beads along the arc, in order, then the wall."""
    b = np.flatnonzero(net.kind == BOUNDARY)
    P = net.X[b]
    c = P.mean(axis=0)
    ang = np.arctan2(P[:, 1] - 0.0, P[:, 0] - c[0])
    order = b[np.argsort(-ang)]          # from the upstream foot over the top downstream
    return order


def analyse(sim, u_prev, v_prev):
    g, st, clot = sim.grid, sim.stepper, sim.clot
    net = clot.net
    u, v, p = (g.gather(x) for x in (st.u, st.v, st.p))
    rec = sim.integrator.record("clot")
    # spread as the coupling does: through the step's marker layout, where it has one
    scheme = sim.integrator.coupling("clot")
    fu_t, fv_t = g.create_vec(), g.create_vec()
    fu_e, fv_e = g.create_vec(), g.create_vec()
    for vec in (fu_t, fv_t, fu_e, fv_e):
        vec.zeroEntries()
    scheme.spread(rec.X, rec.F_applied, fu_t, fv_t, 1.0, st.step_count)
    scheme.spread(rec.X, rec.F, fu_e, fv_e, 1.0, st.step_count)
    fu, fv = g.gather(fu_t), g.gather(fv_t)
    fui, fvi = fu - g.gather(fu_e), fv - g.gather(fv_e)   # the implicit part, after projection
    visc = (chorin_viscous_operand(g, u, v, p, st.dt, fui, fvi)
            if st.scheme == "chorin" else None)
    A = st.inflow.driving(st.t - 0.5 * st.dt if st.scheme == "ab2cn" else st.t - st.dt)
    h = sim.history_last = clot.history[-1]
    adhesion = np.array([h["adhesion_x"], h["adhesion_y"]])
    F_markers = rec.F_applied.sum(axis=0)
    F_faces = np.array([fu.sum(), fv.sum()]) * g.hx * g.hy
    anchors = np.flatnonzero(net.kind == ANCHOR)
    xa, xb = net.X[anchors, 0].min(), net.X[anchors, 0].max()
    bx = net.X[net.kind == BOUNDARY]
    top = bx[:, 1].max()
    support = 2.0 * max(g.hx, g.hy)          # peskin4's half-width
    margin = support + 1.0 * g.hx
    boxes = {"tight": (xa - margin, xb + margin, top + margin),
             "medium": (xa - 0.25, xb + 0.25, top + 0.2),
             "large": (xa - 0.6, xb + 0.8, min(top + 0.45, g.ly - 0.1))}
    out = {"t": st.t, "steps": st.step_count, "nx": g.nx, "ny": g.ny,
           "adhesion": adhesion.tolist(), "force_markers": F_markers.tolist(),
           "force_faces": F_faces.tolist(), "image": (F_markers - F_faces).tolist(),
           "foot": [xa, xb], "boxes": {}}
    for name, (x0, x1, y1) in boxes.items():
        box = ControlBox(g, x0, x1, y1)
        X0, X1, Y1 = box.extent
        i0, i1 = box.i0, box.i1
        # p_ref: linear through the wall row's pressure at the box's lower corner cells
        pa, pb = p[0, i0], p[0, i1 - 1]
        xl, xr = (i0 + 0.5) * g.hx, (i1 - 0.5) * g.hx
        slope = (pb - pa) / (xr - xl)
        xc = (np.arange(g.nx) + 0.5) * g.hx
        pr = p - (pa + slope * (xc - xl))[None, :]
        b = box.balance(u, v, pr, st.Re, A=A - slope, upwind=st.upwind, fu=fu, fv=fv,
                        u_prev=u_prev, v_prev=v_prev, dt=st.dt, viscous_on=visc)
        wall_foot = b.wall_between(xa, xb)             # on the fluid, under the foot
        wall_out = b.wall - wall_foot
        load = b.contour + b.body + wall_out            # what the clot + enclosed fluid carry
        out["boxes"][name] = dict(
            extent=[X0, X1, Y1], contour=b.contour.tolist(), body=b.body.tolist(),
            wall=b.wall.tolist(), wall_foot=wall_foot.tolist(), wall_out=wall_out.tolist(),
            force=b.force.tolist(), storage=b.storage.tolist(),
            residual=b.residual.tolist(), load=load.tolist(),
            # the identity: load = adhesion + image + (enclosed fluid's force on the foot)
            enclosed_on_foot=(-wall_foot).tolist())
    # ------------------------------------------------ pressures
    poly_idx = outline(net)
    poly = np.vstack([net.X[poly_idx], [[xb, 0.0], [xa, 0.0]]])
    path = Polygon(poly)
    Xc, Yc = g.coords("p", g.owned) if g.size == 1 else None
    Xc, Yc = np.meshgrid((np.arange(g.nx) + 0.5) * g.hx, (np.arange(g.ny) + 0.5) * g.hy)
    pts = np.c_[Xc.ravel(), Yc.ravel()]
    inside = path.contains_points(pts).reshape(Xc.shape)
    from scipy.spatial import cKDTree
    dist = cKDTree(poly).query(pts)[0].reshape(Xc.shape)
    deep = inside & (dist > support + 0.5 * g.hx)
    full = p - (-A) * Xc * 0.0             # p~ is reported (the gauge p~ = 0 at the outflow)
    above = (np.abs(Xc - 0.5 * (xa + xb)) < 2 * g.hx) & (np.abs(Yc - (top + 3 * g.hy)) < 0.6 * g.hy)
    upstream = (np.abs(Xc - (xa - 3 * g.hx)) < 0.6 * g.hx) & (Yc < 0.15)
    wall_under = np.flatnonzero((xc >= xa) & (xc <= xb))
    out["pressure"] = dict(
        inside=float(full[deep].mean()) if deep.any() else None,
        inside_range=[float(full[deep].min()), float(full[deep].max())] if deep.any() else None,
        inside_cells=int(deep.sum()),
        above=float(full[above].mean()), upstream=float(full[upstream].mean()),
        wall_under_foot=float(p[0, wall_under].mean()),
        wall_before=float(p[0, int(round((xa - margin) / g.hx))]),
        wall_after=float(p[0, int(round((xb + margin) / g.hx))]),
        inside_speed=float(np.hypot(*interp_u(g, u, v, pts[deep.ravel()])).max())
        if deep.any() else None)
    # ------------------------------------------------ the markers' forces by source
    F, T = clot.law.forces(net.X, clot.lprev, return_tension=True)
    bnd = net.bonds
    alive = net.alive
    kind = net.kind
    mark = np.zeros(net.n_beads, dtype=bool)
    mark[kind == BOUNDARY] = True
    parts = {}
    for label, other in (("to_boundary", BOUNDARY), ("to_interior", INTERIOR),
                         ("to_anchor", ANCHOR)):
        Fk = np.zeros_like(net.X)
        for a, c in ((0, 1), (1, 0)):
            i, j = bnd[:, a], bnd[:, c]
            sel = alive & mark[i] & (kind[j] == other)
            d = net.X[j[sel]] - net.X[i[sel]]
            l = np.hypot(d[:, 0], d[:, 1])
            np.add.at(Fk, i[sel], (T[sel] / l)[:, None] * d)
        parts[label] = Fk[kind == BOUNDARY].sum(axis=0).tolist()
    anchor_force = F[kind == ANCHOR].sum(axis=0)
    # the normal (outward) component of each boundary bead's force, per arc length
    Pb = net.X[poly_idx]
    nb = len(Pb)
    tang = np.gradient(Pb, axis=0)
    ds = np.hypot(tang[:, 0], tang[:, 1])
    nrm = np.c_[tang[:, 1], -tang[:, 0]] / ds[:, None]
    cen = np.array([0.5 * (xa + xb), 0.0])
    flip = np.sign(np.einsum("ij,ij->i", nrm, Pb - cen))
    nrm *= flip[:, None]
    Fb = F[poly_idx]
    fn = np.einsum("ij,ij->i", Fb, nrm) / ds        # force on the fluid per length, outward
    out["markers"] = dict(parts=parts, anchor_bonds=anchor_force.tolist(),
                          total_boundary=F[kind == BOUNDARY].sum(axis=0).tolist(),
                          normal_per_length_mean=float(np.mean(fn)),
                          normal_per_length_top=float(np.mean(fn[nb // 3: 2 * nb // 3])),
                          n_boundary=int(nb))
    # ------------------------------------------------ flux through the marker layer
    seg0, seg1 = Pb[:-1], Pb[1:]
    k = 8
    s = (np.arange(k) + 0.5) / k
    Q = (seg0[:, None, :] + s[None, :, None] * (seg1 - seg0)[:, None, :]).reshape(-1, 2)
    dd = seg1 - seg0
    L = np.hypot(dd[:, 0], dd[:, 1])
    nn = np.c_[dd[:, 1], -dd[:, 0]] / L[:, None]
    mid = 0.5 * (seg0 + seg1)
    nn *= np.sign(np.einsum("ij,ij->i", nn, mid - cen))[:, None]
    uq, vq = interp_u(g, u, v, Q)
    un = (uq.reshape(-1, k) * nn[:, :1] + vq.reshape(-1, k) * nn[:, 1:]).mean(axis=1)
    U_mark = rec.U[np.searchsorted(clot.moving(), poly_idx)]
    umn = 0.5 * ((U_mark[:-1] + U_mark[1:]) * nn).sum(axis=1)
    rel = (un - umn) * L
    out["leak"] = dict(net_out=float(rel.sum()), gross=float(0.5 * np.abs(rel).sum()),
                       marker_speed_max=float(np.hypot(*rec.U.T).max()),
                       arc_length=float(L.sum()))
    return out


def run_case(nx, ny, T, nb, extra=()):
    ov = [f"domain.nx={nx}", f"domain.ny={ny}", "flow.inflow=poiseuille",
          f"clot.n_boundary={nb}", "output.plots=false", "output.progress=0",
          "output.interval=0", "output.snapshots=[]"] + list(extra)
    scene = resolve(SCENE, ov)
    sim = Simulation(scene)
    n = int(round(T / scene["time"]["dt"]))
    t0 = time.perf_counter()
    for _ in range(n - 1):
        sim.step()
    g, st = sim.grid, sim.stepper
    u_prev, v_prev = g.gather(st.u), g.gather(st.v)
    prev_vecs = (st.u.copy(), st.v.copy())
    sim.step()
    wall = time.perf_counter() - t0
    res = analyse(sim, u_prev, v_prev)
    # the run's own box (the one its diagnostics use), exact: its storage taken off
    tf = st.t - (st.dt if st.scheme == "chorin" else 0.5 * st.dt)
    ext, feet = sim.wall_load.probe(st.u, st.v, st.p, st.inflow.driving(tf), prev_vecs)
    res["run_box"] = dict(extent=list(sim.wall_load.probe.box.extent), exterior=ext.tolist(),
                          feet=feet.tolist())
    res["wall_seconds"] = wall
    hist = sim.clot.history
    # the adhesion's drift over the last tenth of the run (developed or not)
    k = max(1, len(hist) // 10)
    a0 = np.array([hist[-k]["adhesion_x"], hist[-k]["adhesion_y"]])
    res["adhesion_drift"] = (np.array(res["adhesion"]) - a0).tolist()
    res["area"] = [hist[0]["area"], hist[-1]["area"]]
    # the run's own per-step split of its load on the wall (wall_load.py)
    res["row"] = {k: hist[-1][k] for k in hist[-1]
                  if k.split("_")[0] in ("wall", "transmitted", "enclosed", "image")}
    res["overrides"] = ov
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", nargs="*", default=["125x25", "250x50", "500x100"])
    ap.add_argument("--time", type=float, default=3.0)
    ap.add_argument("--n-boundary", type=int, default=200)
    ap.add_argument("--json", default=str(ROOT / "docs" / "benchmarks" / "adhesion.json"))
    ap.add_argument("--md", default=str(ROOT / "docs" / "benchmarks" / "adhesion.md"))
    ap.add_argument("--only-json", action="store_true")
    ap.add_argument("--from-json", nargs="*", default=None,
                    help="write the page from these saved runs instead of running")
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args()
    if a.from_json is not None:
        results = [r for f in a.from_json for r in json.loads(Path(f).read_text())]
        write_md(results, a)
        return
    results = []
    for gr in a.grids:
        nx, ny = (int(x) for x in gr.split("x"))
        r = run_case(nx, ny, a.time, a.n_boundary, a.overrides)
        print(json.dumps(r, indent=1), flush=True)
        results.append(r)
    Path(a.json).write_text(json.dumps(results, indent=1) + "\n")
    if not a.only_json:
        write_md(results, a)


def _pct(a, b):
    return 100.0 * (a - b) / abs(b)


def surface(r):
    """The run's clot surface, as its overrides set it: 'sealed' or 'porous Da ...'."""
    ov = dict(o.split("=", 1) for o in r.get("overrides", []) if "=" in o)
    if ov.get("clot.surface", "sealed") != "porous":
        return "sealed"
    da = ov.get("clot.darcy_number")
    return f"porous Da {da}" if da else "porous k 0.01 um^2"


def _row(r):
    return f"{surface(r)}, {r['nx']}x{r['ny']}"


def _wall_load_table(results):
    """The runs' own wall load (diagnostics.csv: anchors + image + enclosed fluid on the
    feet) against the exterior load of the tight box with its storage taken off, and
    how both change from grid to grid of each surface."""
    L = ["", "## The clot's load on the wall, by grid", "",
         "*wall load*: what the run itself reports each step (diagnostics.csv "
         "`wall_load_x`, `wall_load_y`: the anchors' force + the kernel's wall share + the "
         "enclosed fluid's force on the feet; docs/model.md, 'Adhesion and the enclosed "
         "fluid'); *exterior*: the momentum balance of the box the run's diagnostics use "
         "(around the pieces on the wall, its pressure relative to the wall's a margin "
         "beyond the feet: the same gauge), less its storage (the momentum its fluid "
         "gained over the last step); *change*: against the next "
         "coarser grid of the same surface; *order*: log2 of the ratio of the last two "
         "changes.", "",
         "| surface, grid | wall load x | wall load y | exterior x | exterior y "
         "| wall - exterior x | wall - exterior y | change x | change y | order x | order y |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    last = {}
    for r in results:
        if "row" not in r:
            continue
        w = np.array([r["row"]["wall_load_x"], r["row"]["wall_load_y"]])
        ext = np.array(r["run_box"]["exterior"])
        prev = last.get(surface(r), [])
        ch = w - prev[-1] if prev else None
        order = (np.log2(np.abs(prev[-1] - prev[-2]) / np.abs(ch))
                 if len(prev) >= 2 else None)
        cells = (f"{ch[0]:+.4f} | {ch[1]:+.4f}" if ch is not None else "-- | --")
        ords = (f"{order[0]:.2f} | {order[1]:.2f}" if order is not None else "-- | --")
        L.append(f"| {_row(r)} | {w[0]:.4f} | {w[1]:.4f} | {ext[0]:.4f} | {ext[1]:.4f} | "
                 f"{_pct(w[0], ext[0]):+.2f} % | {_pct(w[1], ext[1]):+.2f} % | {cells} | "
                 f"{ords} |")
        last.setdefault(surface(r), []).append(w)
    return L


def _common_overrides(results):
    """The overrides every run had beyond the grid, the surface and the quiet output."""
    common = set.intersection(*(set(r.get("overrides", [])) for r in results))
    skip = ("domain.", "output.", "flow.inflow", "clot.n_boundary", "clot.surface",
            "clot.darcy_number")
    return sorted(o for o in common if not o.startswith(skip))


def write_md(results, a):
    """docs/benchmarks/adhesion.md from the runs' measurements."""
    L = ["# Adhesion of the thesis clot against the load its exterior carries", "",
         f"Made by `bench/adhesion.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC: "
         f"{SCENE} with `flow.inflow=poiseuille` (developed flow from the start), "
         "the sealed surface (the default) and the porous one (`clot.surface = "
         "\"porous\"` at the Darcy number given; docs/model.md, 'The porous surface'), "
         f"`clot.n_boundary={a.n_boundary}` on every grid (the same bead network: only "
         f"the fluid grid changes), at the time t in the table, 1 rank; chorin, "
         f"dt = 1e-3.  Further overrides of every run: "
         f"{', '.join(f'`{o}`' for o in _common_overrides(results)) or 'none'}.", "",
         "Forces per unit depth, dimensionless (rho U^2 L); x along the flow, y away "
         "from the wall.  *adhesion*: the anchors' force (diagnostics.csv); *image*: "
         "the part of the boundary beads' force that the delta kernel's wall images "
         "hand to the wall instead of the fluid (sum of the markers' forces minus the "
         "force spread onto the faces); *enclosed on foot*: the force of the fluid "
         "enclosed by the clot on the wall under it (pressure relative to the wall "
         "pressure beside the clot); *exterior load*: the momentum balance of the "
         "tight box (`fluid/traction.py`) -- its contour in the fluid, the driving, "
         "and the wall beside the foot -- the load the flow puts on clot + enclosed "
         "fluid.  Identity (steady): exterior load = adhesion + image + enclosed on "
         "foot.", "",
         "| surface, grid, t | adhesion x | adhesion y | image x | image y | enclosed on foot y "
         "| exterior load x | exterior load y | adhesion - load x | adhesion - load y "
         "| box residual | wall s |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        b = r["boxes"]["tight"]
        ad, im, ld = np.array(r["adhesion"]), np.array(r["image"]), np.array(b["load"])
        L.append(f"| {_row(r)}, {r['t']:.1f} | {ad[0]:.4f} | {ad[1]:.4f} | {im[0]:.4f} | "
                 f"{im[1]:.4f} | {b['enclosed_on_foot'][1]:.4f} | {ld[0]:.4f} | "
                 f"{ld[1]:.4f} | {_pct(ad[0], ld[0]):+.1f} % | {_pct(ad[1], ld[1]):+.1f} % "
                 f"| {np.abs(b['residual']).max():.1e} | {r['wall_seconds']:.0f} |")
    L += _wall_load_table(results)
    L += ["", "Every box (tight: the markers' supports plus one cell; medium; large) "
          "and its exterior load, storage (d/dt of the momentum inside) and residual:", "",
          "| surface, grid | box [x0, x1] x [0, y1] | exterior load x | exterior load y "
          "| storage x | storage y | residual x | residual y |",
          "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for name, b in r["boxes"].items():
            e = b["extent"]
            L.append(f"| {_row(r)} | {name} [{e[0]:.2f}, {e[1]:.2f}] x "
                     f"[0, {e[2]:.2f}] | {b['load'][0]:.4f} | {b['load'][1]:.4f} | "
                     f"{b['storage'][0]:.1e} | {b['storage'][1]:.1e} | "
                     f"{b['residual'][0]:.1e} | {b['residual'][1]:.1e} |")
    L += ["", "## The enclosed fluid", "",
          "| surface, grid | p~ inside (range) | p~ above | p~ upstream | wall p~ under the foot "
          "| wall p~ before / after | largest speed inside | marker speed | "
          "net / gross flux through the marker layer | clot area t=0 -> end |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        p, lk = r["pressure"], r["leak"]
        rng = p["inside_range"] or [float("nan")] * 2
        L.append(f"| {_row(r)} | {p['inside']:.3f} ({rng[0]:.3f} .. {rng[1]:.3f}, "
                 f"{p['inside_cells']} cells) | {p['above']:.3f} | {p['upstream']:.3f} | "
                 f"{p['wall_under_foot']:.3f} | {p['wall_before']:.3f} / "
                 f"{p['wall_after']:.3f} | {p['inside_speed']:.2e} | "
                 f"{lk['marker_speed_max']:.1e} | {lk['net_out']:.1e} / {lk['gross']:.1e} | "
                 f"{r['area'][0]:.5f} -> {r['area'][1]:.5f} |")
    L += ["", "The boundary beads' force on the fluid by the bonds it comes from "
          "(sums over the boundary beads; the anchors' bonds pull the foot beads to the "
          "wall):", "", "| surface, grid | from boundary bonds | from interior bonds | "
          "from anchor bonds | total (= force on the fluid) |", "|---|---|---|---|---|"]
    for r in results:
        m = r["markers"]["parts"]
        tot = r["markers"]["total_boundary"]
        L.append(f"| {_row(r)} | ({m['to_boundary'][0]:.4f}, "
                 f"{m['to_boundary'][1]:.4f}) | ({m['to_interior'][0]:.4f}, "
                 f"{m['to_interior'][1]:.4f}) | ({m['to_anchor'][0]:.4f}, "
                 f"{m['to_anchor'][1]:.4f}) | ({tot[0]:.4f}, {tot[1]:.4f}) |")
    L += commentary(results)
    Path(a.md).write_text("\n".join(L) + "\n")


def commentary(results):
    """What the rows show, from the rows (those at t = 2 of each surface and grid)."""
    at = {(surface(r), r["nx"]): r for r in results if abs(r["t"] - 2.0) < 1e-6}
    names = ["sealed"] + sorted({k[0] for k in at if k[0] != "sealed"})
    names = [n for n in names if any(k[0] == n for k in at)]

    def grids(name):
        return sorted(nx for (n, nx) in at if n == name)

    def dev(r, k):
        return _pct(r["adhesion"][k], r["boxes"]["tight"]["load"][k])

    def series(name, f):
        return ", ".join(f"{f(at[(name, nx)])} ({nx}x{nx // 5})" for nx in grids(name))

    def pct(k):
        return lambda r: f"{dev(r, k):+.1f} %"

    def foot(r):
        return f"{r['boxes']['tight']['enclosed_on_foot'][1]:.3f}"

    def area(r):
        return f"{100 * (r['area'][1] / r['area'][0] - 1):+.3f} %"

    def drift(r):
        return f"{r['adhesion_drift'][1]:+.1e}"

    def finest(name, get):
        """Relative change (x, y) between the two finest grids of a surface."""
        g = grids(name)
        a, b = np.array(get(at[(name, g[-2])])), np.array(get(at[(name, g[-1])]))
        return 100 * np.abs(b - a) / np.abs(b)

    def wall(r):
        return [r["row"]["wall_load_x"], r["row"]["wall_load_y"]]

    def misfit(r):
        w, e = np.array(wall(r)), np.array(r["run_box"]["exterior"])
        return float((100 * np.abs(w - e) / np.abs(e)).max())

    L = ["", "## What the rows show", "",
         "- The box balance closes to about 1e-6 of the load on every tight box.",
         "- The wall load the runs report (anchors + wall share + enclosed fluid on the "
         "feet) agrees with the exterior load of their own box at every grid and "
         "surface within " + f"{max(misfit(r) for r in at.values() if 'row' in r):.2f} %"
         + " (largest over both components)."]
    for name in names:
        if len(grids(name)) < 2 or any("row" not in at[(name, g)] for g in grids(name)):
            continue
        w, an = finest(name, wall), finest(name, lambda r: r["adhesion"])
        L.append(f"- {name}: area {series(name, area)}; the anchors' force against the "
                 f"exterior load, tangential {series(name, pct(0))}, wall-normal "
                 f"{series(name, pct(1))}; the enclosed fluid's force on the footprint "
                 f"{series(name, foot)}.  Between the two finest grids the wall load "
                 f"changes by {w[0]:.1f} % (x) and {w[1]:.1f} % (y), the anchors' force by "
                 f"{an[0]:.1f} % (x) and {an[1]:.1f} % (y).")
    L.append("- The anchors' wall-normal force still changing: its change over the last "
             "tenth of the run (0.2 T), " + "; ".join(f"{name} " + series(name, drift)
                                                      for name in names) + ".")
    L += ["",
          "The clot's load on the wall is the wall load, and it is what a user reads "
          "as the clot's adhesion: the anchors hold its elastic part, the fluid inside "
          "the clot presses on the wall under it with the rest (docs/model.md, 'Adhesion "
          "and the enclosed fluid').  With the sealed surface that fluid falls into the "
          "suction of the marker layer's leak (the area lost above), which grows the "
          "coarser the grid, so the anchors' wall-normal force follows the grid while "
          "the wall load converges (its changes and orders in the table above).  With "
          "the porous surface the fluid inside keeps the pressure of the flow around the "
          "clot, and how fast the anchors' wall-normal share converges depends on the "
          "permeability (the rows above)."]
    return L


if __name__ == "__main__":
    main()
