"""Convergence of the detachment events users read from a clot run -- the first bond snap,
the first embolus and the first debris -- for a soft clot, the fluid, the markers and the
network refined in turn.

    .venv/bin/python bench/snap_convergence.py                 # every study, then the report
    .venv/bin/python bench/snap_convergence.py --study grid    # one study (see below)
    .venv/bin/python bench/snap_convergence.py --tabulate      # the report from the cache only

The scene is ``thesis_re346_f1e5`` with ``clot.stiffness_factor = 1`` (the soft thesis
clot, Re 346): one semi-ellipse network (``clot.n_boundary`` boundary beads, the seeded
interior) built from the [clot] section alone, so the same beads and bonds at the same
places on every grid.  Its immersed-boundary markers lie along the boundary edges at most
min(``clot.marker_spacing`` h, bead spacing / ``clot.markers_per_edge``) apart, so they
resolve both the grid and the network's edges.  Each run goes until half the clot has broken
away (free pieces hold half its rest area: 'half shed') or ``--max-time``, and records on
the way the first snap (the bonds, their end beads), the first debris and the first
embolus (a free piece of at least ``clot.embolus_min_area``, its beads).

Studies (each a table of docs/benchmarks/snap_convergence.md, one row per run), all at
``--spacing`` cells and ``--per-edge`` markers per edge unless they vary them:

* ``grid``: the grids ``--grids`` (chorin, dt 1e-3; a grid named with ``@2`` runs on 2
  ranks, one named with ``:6.25e-4`` at that dt, for a grid where dt 1e-3 is above the
  advective CFL limit -- the event times change by 0.02 % under dt halving, the dt
  study): event times, their differences to the finest grid and between successive
  grids, the observed order from three successive grids, whether the piece is the same.
* ``markers``: ``clot.markers_per_edge`` over ``--per-edges`` on each of
  ``--marker-grids`` (the markers refined at a fixed grid and network).
* ``dt``: ``--dts`` on ``--dt-grids``.
* ``scheme``: ``time.scheme = 'ab2cn'`` on ``--scheme-grids``, beside chorin.
* ``ranks``: ``--ranks-grid`` on 2 ranks (``run/mpiexec``) beside the 1-rank run.
* ``network``: ``clot.n_boundary`` over ``--boundaries`` and ``clot.seed`` over
  ``--seeds`` on each of ``--network-grids`` (the network refined at a fixed grid; each
  network its own seeded interior, so the seeds give the spread of one resolution), for
  each rupture rule: ``--snap-lengths`` (a fixed ratio) and ``--snap-references`` (the
  ratio scaled to one fracture energy); ``--network-per-edge`` sets the markers per edge
  of chosen network sizes (the markers' spacing then need not halve with the beads').

Every finished run is stored in ``--cache`` (JSON) at once, and a run found there is not
repeated (``--fresh`` repeats it), so an interrupted study goes on where it stopped and
the report can be remade from the cache.  With ``--resumable DIR`` a run also leaves its
checkpoint every 1000 steps in DIR, and a run stopped early (a session's end) goes on
from its last checkpoint, bit for bit, when the study is run again.  Wall times include
set-up (each part's, for a resumed run); on a shared machine they are rough.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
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
STUDIES = ("grid", "markers", "dt", "scheme", "ranks", "network")
MAX_TIME = 15.0   # default end of a run without an embolus (dimensionless time)
#: the share of the clot's rest area that must have broken away for 'half shed'
SHED = 0.5
N_BOUNDARY = 100  # the scene's clot.n_boundary


# ----------------------------------------------------------------------------- one run
def case_key(grid, spacing, per_edge, dt, scheme="chorin", ranks=1, n_boundary=N_BOUNDARY,
             seed=0, snap_length=0.0, snap_reference=0.0):
    """The cache key of one run (``seed``: clot.seed, the interior's; ``snap_length``:
    clot.snap_length; ``snap_reference``: clot.snap_reference_length; each named where
    not 0)."""
    return (f"{grid}|ms={spacing:g}|k={per_edge}|nb={n_boundary}|dt={dt:g}|{scheme}"
            f"|ranks={ranks}" + (f"|seed={seed}" if seed else "")
            + (f"|ell={snap_length:g}" if snap_length else "")
            + (f"|lG={snap_reference:g}" if snap_reference else ""))


def parse_key(key):
    grid, ms, k, nb, dt, scheme, ranks, *rest = key.split("|")
    opt = dict(f.split("=") for f in rest)
    return dict(grid=grid, spacing=float(ms[3:]), per_edge=int(k[2:]), n_boundary=int(nb[3:]),
                dt=float(dt[3:]), scheme=scheme, ranks=int(ranks[6:]),
                seed=int(opt.get("seed", 0)), snap_length=float(opt.get("ell", 0.0)),
                snap_reference=float(opt.get("lG", 0.0)))


def _overrides(c):
    nx, ny = (int(v) for v in c["grid"].split("x"))
    return [f"domain.nx={nx}", f"domain.ny={ny}", "clot.stiffness_factor=1",
            f"clot.marker_spacing={c['spacing']:g}", f"clot.markers_per_edge={c['per_edge']}",
            f"clot.n_boundary={c['n_boundary']}", f"clot.seed={c['seed']}",
            f"clot.snap_length={c['snap_length']:g}",
            f"clot.snap_reference_length={c['snap_reference']:g}",
            f"time.dt={c['dt']:g}",
            f"time.scheme={c['scheme']}"]


def _piece(model, event):
    """The bead indices of the free piece an embolus or debris event names (the piece
    of the current labelling with its bead count and centroid)."""
    fr = model._frags
    best, gap = None, np.inf
    for f in np.flatnonzero(fr.free & (fr.count == event["beads"])):
        d = float(np.hypot(*(fr.centroid[f] - event["centroid"])))
        if d < gap:
            best, gap = f, d
    if best is None:
        return None
    return np.flatnonzero((fr.labels == best) & model.active).tolist()


def shed_fraction(model):
    """The share of the clot's rest area in free pieces, those still in the channel and
    those gone: how much of the clot has broken away, whatever the pieces' sizes."""
    fr, area = model._frags, model.bead_area
    gone = ~model.active
    free = model.active & fr.free[fr.labels]
    return float((area[gone].sum() + area[free].sum()) / area.sum())


def run_case(key, max_time, save=None, every=1000, resume=None):
    """Run one case until its first embolus or ``max_time``; a dict of what happened.

    ``save(result)``, if given, gets the result so far (``complete`` false) at each first
    event and every ``every`` steps, so that a run stopped early still leaves its first
    snap and how far it came.  ``resume``, a folder, makes the run resumable: every
    ``every`` steps the simulation's checkpoint and what this function has found so far
    (progress.json) are written there, and a run that finds them there goes on from
    them -- a run of hours can be stopped and continued (bit for bit: the simulation's
    restart is)."""
    from petsc4py import PETSc
    from clot_petsc import checks, scene as sc
    from clot_petsc.clot.kinds import KIND_NAMES
    from clot_petsc.simulation import Simulation
    c = parse_key(key)
    t0 = time.perf_counter()
    scene = sc.resolve(SCENE, _overrides(c))
    warnings = []
    checks.enforce(scene, warnings.append)
    sim = Simulation(scene)
    model, net = sim.clot, sim.clot.net
    X0, kind0 = net.X.copy(), net.kind.copy()
    # (the network as built: its hash, and its shortest foot bond before any snaps)
    built = dict(sha256=hashlib.sha256(X0.tobytes() + net.bonds.tobytes()
                                       + kind0.tobytes()).hexdigest(),
                 foot_bond=float(net.L0[net.foot_bonds()].min()))
    max_steps = int(round(max_time / c["dt"]))
    snap = emb = deb = half = None
    seen, markers = 0, None
    total = float(model.bead_area.sum())
    rank0 = PETSc.COMM_WORLD.getRank() == 0
    progress = None if resume is None else Path(resume) / "progress.json"
    if progress is not None and progress.exists():
        found = json.loads(progress.read_text())
        sim.restore(Path(resume) / "checkpoint.h5")
        snap, deb, emb, half = (found[k] for k in ("snap", "deb", "emb", "half"))
        seen, markers = found["seen"], found["markers"]
        t0 -= found["wall_s"]   # (the wall time of the earlier part counts)
        if rank0:
            print(f"{key}: resumed at step {len(model.history)} from {resume}", flush=True)

    def result(complete):
        return _result(key, c, max_time, t0, sim, warnings, markers, scene, kind0, built,
                       snap, deb, emb, half, complete)

    while len(model.history) < max_steps:
        sim.step()
        if markers is None and model._layout is not None:
            markers = int(model._layout.n)   # at the build's topology
        new, seen = model.events[seen:], len(model.events)
        before = (snap, deb)
        for e in new:
            if e["event"] == "snap" and snap is None:
                bonds = []
                for b in e["bonds"]:
                    i, j = (int(v) for v in net.bonds[b])
                    bonds.append(dict(bond=int(b), beads=[i, j],
                                      kinds=[KIND_NAMES[int(kind0[i])],
                                             KIND_NAMES[int(kind0[j])]],
                                      rest_mid=(0.5 * (X0[i] + X0[j])).tolist()))
                snap = dict(step=e["step"], t=e["t"], t_phys=e["t_phys"], bonds=bonds)
            elif e["event"] == "debris" and deb is None:
                deb = dict(step=e["step"], t=e["t"], t_phys=e["t_phys"], beads=e["beads"],
                           area=e["area"], members=_piece(model, e))
            elif e["event"] == "fragment" and e["embolus"] and emb is None:
                emb = dict(step=e["step"], t=e["t"], t_phys=e["t_phys"], beads=e["beads"],
                           area=e["area"], members=_piece(model, e),
                           centroid=e["centroid"],
                           snapped=np.flatnonzero(~net.alive).tolist())
        if new and half is None:   # (the shed area changes only with an event)
            f = shed_fraction(model)
            if f >= SHED:
                e = new[-1]
                half = dict(step=e["step"], t=e["t"], t_phys=e["t_phys"], fraction=f,
                            area=f * total)
        if half is not None and emb is not None:
            break
        if save is not None and ((snap, deb) != before or len(model.history) % every == 0):
            save(result(False))
        if progress is not None and len(model.history) % every == 0:
            Path(resume).mkdir(parents=True, exist_ok=True)
            sim.save_checkpoint(resume)   # (collective), then what was found by then
            if rank0:
                from clot_petsc.io.atomic import write_text
                write_text(progress, json.dumps(dict(
                    snap=snap, deb=deb, emb=emb, half=half, seen=seen, markers=markers,
                    wall_s=time.perf_counter() - t0)) + "\n")
    return result(True)


def _result(key, c, max_time, t0, sim, warnings, markers, scene, kind0, built, snap, deb,
            emb, half, complete):
    from petsc4py import PETSc
    from clot_petsc import scene as sc
    model, net, g = sim.clot, sim.clot.net, sim.grid
    h = model.history
    return dict(key=key, **c, complete=complete, steps=len(h), t_end=float(sim.stepper.t),
                max_time=max_time, wall_s=time.perf_counter() - t0,
                ranks_run=int(PETSc.COMM_WORLD.getSize()), warnings=warnings,
                h=float(min(g.hx, g.hy)), markers=markers,
                marker_length=float(model.marker_spacing),
                T_s=float(sim.scales.physical_time(1.0)),
                network=dict(beads=int(net.n_beads), bonds=int(len(net.bonds)),
                             boundary=int(np.count_nonzero(kind0 == 1)),
                             anchors=int(np.count_nonzero(kind0 == 2)),
                             interior=int(np.count_nonzero(kind0 == 0)),
                             boundary_spacing=float(sc.boundary_spacing(scene["clot"])),
                             **built),
                max_stretch=max(r["max_stretch"] for r in h),
                # the first step a boundary bead was on a wall (model.md, 'Wall contact')
                first_wall_contact=next((r["step"] for r in h if r["beads_on_wall"]), None),
                first_snap=snap, first_debris=deb, first_embolus=emb, half_shed=half,
                commit=provenance.commit(),
                date=f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC")


# ----------------------------------------------------------------------------- the cache
def ensure(key, a):
    """The cached result of ``key``, running it first if needed (2 ranks: through
    run/mpiexec, a child process of this script)."""
    data = load(a.cache)
    r = data.get(key)
    if (r is not None and r.get("complete", True) and not a.fresh
            and "half_shed" in r and (r["half_shed"] or r["max_time"] >= a.max_time)):
        return r
    c = parse_key(key)
    print(f"running {key} ...", flush=True)
    if c["ranks"] == 1:
        r = run_case(key, a.max_time, save=lambda r: store(a.cache, r),
                     resume=_resume_folder(a, key))
        store(a.cache, r)
    else:
        cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(c["ranks"]), sys.executable,
               __file__, "--case", key, "--cache", str(a.cache), "--max-time",
               str(a.max_time)] + (["--resumable", str(a.resumable)] if a.resumable else [])
        subprocess.run(cmd, check=True, env=os.environ.copy())
        r = load(a.cache)[key]
    print(_line(r), flush=True)
    return r


def _network_k_option(rows, a):
    """The --network-per-edge option of a network table whose rows have it."""
    k = {nb: a.network_k[nb] for nb in dict.fromkeys(r["n_boundary"] for r in rows)
         if nb in a.network_k}
    return "" if not k else " --network-per-edge " + ",".join(f"{n}:{v}" for n, v in k.items())


def _resume_folder(a, key):
    """The folder of ``key``'s checkpoints under --resumable (None without it)."""
    if a.resumable is None:
        return None
    return a.resumable / key.replace("|", "_").replace("=", "-")


def _line(r):
    def ev(name):
        e = r[name]
        return f"{name} {e['step']} (t {e['t']:.4g})" if e else f"{name} none"
    return (f"{r['key']}: {ev('first_snap')}, {ev('first_debris')}, {ev('first_embolus')}; "
            f"{r['steps']} steps in {r['wall_s']:.0f} s")


# ----------------------------------------------------------------------------- tables
def _t(r, name):
    e = r.get(name) if r else None
    return e["t"] if e else None


def _fmt(v, f="{:.4f}"):
    return "-" if v is None else f.format(v)


def _rel(a, b):
    return None if a is None or b is None else (a - b) / b


def _pct(v):
    return "-" if v is None else f"{100 * v:+.2f} %"


def _jaccard(a, b):
    if not a or not b:
        return None
    a, b = set(a), set(b)
    return len(a & b) / len(a | b)


def _bond_text(snap):
    if not snap:
        return "-"
    out = []
    for b in snap["bonds"]:
        k = "-".join(s[0] for s in b["kinds"])   # a(nchor), b(oundary), i(nterior)
        out.append(f"{b['bond']} ({k}, x {b['rest_mid'][0]:.3f}, y {b['rest_mid'][1]:.3f})")
    return "; ".join(out)


def _orders(values, ratios):
    """Observed orders from successive triples of (h-ordered) values; text lines."""
    L = []
    for k in range(len(values) - 2):
        e0, e1, e2 = values[k:k + 3]
        if None in (e0, e1, e2):
            continue
        d1, d2 = e1 - e0, e2 - e1
        lab = ", ".join(ratios[k:k + 3])
        tiny = 1e-9 * max(abs(e2), 1.0)   # (the same step, up to rounding of step x dt)
        d1, d2 = (0.0 if abs(d) < tiny else d for d in (d1, d2))
        if d2 == 0:
            L.append(f"{lab}: differences {d1:+.4g}, 0: the last two agree to the step")
        elif d1 == 0:
            L.append(f"{lab}: differences 0, {d2:+.4g}: no order")
        elif d1 * d2 < 0:
            L.append(f"{lab}: differences {d1:+.4g}, {d2:+.4g}: not monotone, no order")
        else:
            p = math.log2(abs(d1) / abs(d2))
            # (an extrapolation only where the order is near the scheme's)
            tail = f", Richardson limit {e2 + d2 / (2 ** p - 1):.4f}" if p >= 0.5 else ""
            L.append(f"{lab}: differences {d1:+.4g}, {d2:+.4g}: observed order {p:.2f}{tail}")
    return L


EVENTS = (("first_snap", "first snap"), ("first_embolus", "first embolus"),
          ("half_shed", "half shed"), ("first_debris", "first debris"))


def series_table(rows, label, col):
    """Rows ordered coarse to fine (or large to small dt): event times, differences to
    the last row that has the event, and to the row before."""
    def last(name):
        return next((r for r in reversed(rows) if r[name]), None)
    ref_s, ref_e, ref_h = last("first_snap"), last("first_embolus"), last("half_shed")
    L = [f"| {col} | steps run | first snap t (step) | snapped bond (ends, rest x, y) | "
         "first debris t (step, beads) | first embolus t (step) | embolus beads / area | "
         "bonds snapped by then | "
         "embolus bead overlap with the last | half shed t (step) | "
         "snap t vs the last | embolus t vs the last | half shed t vs the last | "
         "snap t vs previous | embolus t vs previous | half shed t vs previous | wall s |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    prev = None
    for r in rows:
        s, e, d, hs = r["first_snap"], r["first_embolus"], r["first_debris"], r.get("half_shed")
        ov = _jaccard(e["members"] if e else None,
                      ref_e["first_embolus"]["members"] if ref_e else None)
        L.append(
            f"| {label(r)} | {r['steps']}"
            + ("" if r.get("complete", True) else " (stopped early)") + " | "
            + (f"{s['t']:.4f} ({s['step']})" if s else "none") + " | "
            + _bond_text(s) + " | "
            + (f"{d['t']:.4f} ({d['step']}, {d['beads']})" if d else "none") + " | "
            + (f"{e['t']:.4f} ({e['step']})" if e else "none") + " | "
            + (f"{e['beads']} / {e['area']:.4f} | {len(e['snapped'])}" if e else "- | -")
            + " | "
            + ("-" if ov is None else f"{ov:.2f}") + " | "
            + (f"{hs['t']:.4f} ({hs['step']})" if hs else "none") + " | "
            + _pct(_rel(_t(r, "first_snap"), _t(ref_s, "first_snap"))) + " | "
            + _pct(_rel(_t(r, "first_embolus"), _t(ref_e, "first_embolus"))) + " | "
            + _pct(_rel(_t(r, "half_shed"), _t(ref_h, "half_shed"))) + " | "
            + " | ".join(_pct(_rel(_t(r, n), _t(prev, n))) if prev else "-"
                         for n in ("first_snap", "first_embolus", "half_shed")) + " | "
            + f"{r['wall_s']:.0f} |")
        prev = r
    L.append("")
    labs = [label(r) for r in rows]
    for name, text in EVENTS[:3]:
        for line in _orders([_t(r, name) for r in rows], labs):
            L.append(f"- {text} over {line}")
    first = [tuple(b["bond"] for b in r["first_snap"]["bonds"]) if r["first_snap"] else None
             for r in rows]
    if len(set(first)) == 1 and first[0]:
        L.append(f"- first snapped bond: {', '.join(map(str, first[0]))} on every row")
    else:
        L.append("- first snapped bond: " + ", ".join(
            f"{label(r)} {'-' if f is None else ' '.join(map(str, f))}"
            for r, f in zip(rows, first)))
    L.append("- first debris (beads): " + ", ".join(
        f"{label(r)} {' '.join(map(str, r['first_debris']['members'] or ['?']))}"
        if r["first_debris"] else f"{label(r)} none" for r in rows))
    for r in rows:
        if not r["first_embolus"]:
            why = ("the run's limit" if r.get("complete", True)
                   else "where the run was stopped")
            L.append(f"- {label(r)}: no embolus by t = {r['t_end']:.4g} ({why})")
    warn = sorted({w.split(':')[1].strip()[:60] for r in rows for w in r["warnings"]})
    L.append("- warnings at set-up: " + ("; ".join(warn) if warn else "none"))
    return L


def foot_resolution(rows, label=lambda r: r["grid"]):
    """How many cells the fluid puts across the clot's shortest foot bond (a boundary bead's
    bond to its wall anchor), per row: the first bond to snap is a foot bond, and the
    flow that stretches it is resolved only where the cells are well below its length.
    (A run cached before the foot length was recorded takes it from a run of the same
    network, by hash, or else as half the boundary spacing, marked '~'.)"""
    known = {r["network"]["sha256"]: r["network"]["foot_bond"] for r in rows
             if "foot_bond" in r["network"]}
    parts = []
    for r in rows:
        foot = r["network"].get("foot_bond", known.get(r["network"]["sha256"]))
        if foot is None:   # (a built outline's first bead: half a spacing from the wall)
            cells = f"~{0.5 * r['network']['boundary_spacing'] / r['h']:.2f}"
        else:
            cells = f"{foot / r['h']:.2f}"
        parts.append(f"{label(r)} {cells}")
    one = len({r["network"]["sha256"] for r in rows}) == 1 and known
    head = ("- cells across the shortest foot bond (its rest length"
            + (f" {next(iter(known.values())):.5f}" if one else "") + " / h): ")
    return [head + ", ".join(parts)]


def _provenance(rows):
    commits = sorted({r["commit"] for r in rows})
    dates = sorted(r["date"] for r in rows)
    ranks = sorted({r["ranks_run"] for r in rows})
    span = dates[0] if dates[0] == dates[-1] else f"{dates[0]} .. {dates[-1]}"
    return (f"commit {', '.join(commits)}; runs made {span}; "
            f"{' and '.join(map(str, ranks))} rank{'s' if ranks != [1] else ''}")


def _dts(rows):
    return ",".join(f"{r['dt']:g}" for r in rows)


def _grids(rows):
    return ",".join(r["grid"] for r in rows)


def _cap(rows):
    """The --max-time option of a table's command where its runs were capped earlier than
    the default."""
    m = min(r["max_time"] for r in rows)
    return "" if m == MAX_TIME else f" --max-time {m:g}"


def _grid_name(g):
    """(grid, ranks) of a --grids entry such as '2000x400@2' or '4000x800@2:8e-4'."""
    grid, _, ranks = g.split(":")[0].partition("@")
    return grid, int(ranks or 1)


def _grid_dt(g):
    """The time step of a --grids entry: 1e-3 unless it names one after a colon."""
    return float(g.partition(":")[2] or 1e-3)


def _dt_text(rows):
    """The time step of a grid table: 1e-3, and the rows that ran at another."""
    other = [f"{r['dt']:g} on {r['grid']}" for r in rows if r["dt"] != 1e-3]
    return "1e-3" + (f"; {', '.join(other)}" if other else "")


def _network_text(n):
    return (f"{n['beads']} beads ({n['boundary']} boundary, {n['anchors']} anchors on the "
            f"wall, {n['interior']} interior), {n['bonds']} bonds, boundary beads "
            f"{n['boundary_spacing']:.5f} apart")


def report(a):
    data = load(a.cache)
    got = lambda keys: [data[k] for k in keys if k in data]  # noqa: E731
    key = lambda g, **kw: case_key(g, kw.pop("spacing", a.spacing),  # noqa: E731
                                   kw.pop("per_edge", a.per_edge), kw.pop("dt", 1e-3), **kw)
    L = ["# Soft clot: convergence of the first snap, first debris and first embolus", ""]
    some = next(iter(data.values()), None)
    if some:
        L += [f"Scene `{SCENE}` with `clot.stiffness_factor=1` (the soft thesis clot, "
              "Re 346), implicit coupling at its defaults (marker solve to rtol 1e-6), "
              "`clot.embolus_min_area` at its default.  The network is built from the "
              "[clot] section alone: at a given `clot.n_boundary` it is the same on every "
              "grid (the report checks it by a hash of positions, bonds and kinds).  The "
              "immersed-boundary markers lie along the boundary edges, the edges from the "
              "clot's feet to the wall included, at most s = min(`clot.marker_spacing` h, "
              "bead spacing / `clot.markers_per_edge`) apart.  Each run goes until half "
              "the clot has broken away (*half shed*: free pieces, in the channel or gone, "
              f"hold {SHED:.0%} of its rest area; a measure that does not hang on the "
              "embolus size threshold or on how the clot breaks) or t = "
              f"{MAX_TIME:g} (dimensionless; steps = t / dt; a table whose command has "
              "--max-time stopped its runs earlier).", "",
              "Times t are dimensionless (physical seconds = t x "
              f"{some['T_s']:.5g} s); a snapped bond is given by its index, the kinds of its "
              "ends at the build (a anchor, b boundary, i interior) and its rest midpoint; "
              "'bead overlap' is |A and B| / |A or B| of the embolus's beads against those "
              "of the last row that has an embolus.  The differences are relative, to the "
              "last row that has the event and to the row before; an event's time is "
              "known to one step (dt).", ""]

    def same_network(rows):
        nets = list(dict.fromkeys(r["network"]["sha256"] for r in rows))
        if len(nets) == 1:
            return (f"the network: {_network_text(rows[0]['network'])}; the same on every "
                    "row (hash).")
        # (the hash is of the bits: the same build can differ in the last bits of the
        # positions from one machine to another; say which rows share which)
        groups = "; ".join(", ".join(r["grid"] for r in rows if r["network"]["sha256"] == h)
                           + f" {h[:8]}" for h in nets)
        return (f"the network: {_network_text(rows[0]['network'])}; {len(nets)} different "
                f"by their bit-for-bit hash ({groups}).")

    settings = f"--spacing {a.spacing:g} --per-edge {a.per_edge}"
    if "grid" in a.study_list or a.tabulate:
        for nb, ell in ((nb, ell) for nb in a.grid_boundary_list
                        for ell in a.grid_snap_length_list):
            rows = got([key(_grid_name(g)[0], ranks=_grid_name(g)[1], n_boundary=nb,
                            snap_length=ell, dt=_grid_dt(g))
                        for g in a.grid_list])
            if rows:
                rule = "" if not ell else f", clot.snap_length = {ell:g}"
                L += [f"## Grid refinement, clot.n_boundary = {nb}{rule} (clot.marker_spacing "
                      f"= {a.spacing:g}, clot.markers_per_edge = {a.per_edge}; chorin, "
                      f"dt = {_dt_text(rows)})",
                      "", f"`python bench/snap_convergence.py --study grid --grids {a.grids} "
                      f"--grid-boundaries {nb} --grid-snap-lengths {ell:g} "
                      f"{settings}{_cap(rows)}`; {_provenance(rows)}; "
                      f"{same_network(rows)}  "
                      "Marker spacing s: " + ", ".join(
                          f"{r['grid']} {r['marker_length']:.5g} ({r['markers']} markers)"
                          for r in rows) + ".", ""]
                L += series_table(rows, lambda r: r["grid"] + (
                    f" ({r['ranks']} ranks)" if r["ranks"] > 1 else "") + (
                    f" (dt {r['dt']:g})" if r["dt"] != 1e-3 else ""), "grid") + [""]
                L += foot_resolution(rows) + [""]
    if "markers" in a.study_list or a.tabulate:
        for g in a.marker_grids.split(","):
            rows = got([key(g, per_edge=k) for k in a.per_edge_list])
            if len(rows) < 2:
                continue
            L += [f"## Markers refined at a fixed grid and network: {g} "
                  f"(clot.marker_spacing = {a.spacing:g}; chorin, dt = 1e-3)", "",
                  f"`python bench/snap_convergence.py --study markers --marker-grids {g} "
                  f"--per-edges {','.join(str(r['per_edge']) for r in rows)} "
                  f"--spacing {a.spacing:g}{_cap(rows)}`; {_provenance(rows)}; "
                  f"{same_network(rows)}", ""]
            L += series_table(rows, lambda r: f"{r['per_edge']} (s = {r['marker_length']:.4g}, "
                              f"{r['markers']} markers)", "markers per edge") + [""]
    if "dt" in a.study_list or a.tabulate:
        for nb, g in ((nb, g) for nb in a.grid_boundary_list for g in a.dt_grids.split(",")):
            rows = got([key(g, dt=dt, n_boundary=nb) for dt in a.dt_list])
            if len(rows) < 2:
                continue
            L += [f"## Time step, {g}, clot.n_boundary = {nb} (chorin)", "",
                  f"`python bench/snap_convergence.py --study dt --dt-grids {g} "
                  f"--dts {_dts(rows)} --grid-boundaries {nb} {settings}{_cap(rows)}`; "
                  f"{_provenance(rows)}.", ""]
            L += series_table(rows, lambda r: f"{r['dt']:g}", "dt") + [""]
    if "scheme" in a.study_list or a.tabulate:
        for nb in a.grid_boundary_list:
            rows = got([key(g, scheme="ab2cn", n_boundary=nb)
                        for g in a.scheme_grids.split(",")])
            if rows:
                L += [f"## Time scheme ab2cn against chorin, clot.n_boundary = {nb} "
                      "(dt = 1e-3)", "",
                      f"`python bench/snap_convergence.py --study scheme --scheme-grids "
                      f"{_grids(rows)} --grid-boundaries {nb} {settings}{_cap(rows)}`; "
                      f"{_provenance(rows)}.", "",
                      "| grid | dt / (Re h^2) | snap t chorin | snap t ab2cn | difference | "
                      "embolus t chorin | embolus t ab2cn | difference | same piece (overlap) |",
                      "|---|---|---|---|---|---|---|---|---|"]
                for r in rows:
                    c = data.get(key(r["grid"], n_boundary=nb))
                    if c is None:
                        continue
                    ov = _jaccard((r["first_embolus"] or {}).get("members"),
                                  (c["first_embolus"] or {}).get("members"))
                    L.append(f"| {r['grid']} | {r['dt'] / (346.0 * r['h'] ** 2):.3f} | "
                             f"{_fmt(_t(c, 'first_snap'))} | {_fmt(_t(r, 'first_snap'))} | "
                             f"{_pct(_rel(_t(r, 'first_snap'), _t(c, 'first_snap')))} | "
                             f"{_fmt(_t(c, 'first_embolus'))} | {_fmt(_t(r, 'first_embolus'))} | "
                             f"{_pct(_rel(_t(r, 'first_embolus'), _t(c, 'first_embolus')))} | "
                             f"{'-' if ov is None else f'{ov:.2f}'} |")
                L.append("")
    if "ranks" in a.study_list or a.tabulate:
        for nb in a.grid_boundary_list:
            one = data.get(key(a.ranks_grid, n_boundary=nb))
            two = data.get(key(a.ranks_grid, ranks=2, n_boundary=nb))
            if one and two:
                L += [f"## 1 rank against 2 ranks, {a.ranks_grid}, clot.n_boundary = {nb} "
                      "(chorin, dt = 1e-3)", "",
                      f"`python bench/snap_convergence.py --study ranks --ranks-grid "
                      f"{a.ranks_grid} --grid-boundaries {nb} {settings}` (2 ranks through "
                      "run/mpiexec); "
                      f"{_provenance([one, two])}.", "",
                      "| event | 1 rank: step, t | 2 ranks: step, t | same bonds / beads |",
                      "|---|---|---|---|"]
                for name, text in EVENTS:
                    e1, e2 = one.get(name), two.get(name)
                    if name == "first_snap":
                        same = (e1 and e2 and [b["bond"] for b in e1["bonds"]]
                                == [b["bond"] for b in e2["bonds"]])
                    elif name == "half_shed":
                        same = e1 and e2 and e1["step"] == e2["step"]
                    else:
                        same = e1 and e2 and e1["members"] == e2["members"]
                    L.append(f"| {text} | " + (f"{e1['step']}, {e1['t']:.4f}" if e1 else "none")
                             + " | " + (f"{e2['step']}, {e2['t']:.4f}" if e2 else "none")
                             + f" | {'-' if not (e1 or e2) else 'yes' if same else 'no'} |")
                L += ["", f"Largest stretch over the run: {one['max_stretch']:.6f} (1 rank), "
                      f"{two['max_stretch']:.6f} (2 ranks).", ""]
    if "network" in a.study_list or a.tabulate:
        earlier = {}   # rule -> (grid, its rows): the last grid written, for the pairs
        for ng, ell, lG in ((g, e, r) for g in a.network_grids.split(",")
                            for e, r in a.rules):
            grid, ranks = _grid_name(ng)
            rows = got([key(grid, ranks=ranks, n_boundary=nb, seed=sd, snap_length=ell,
                            snap_reference=lG, per_edge=a.network_k.get(nb, a.per_edge))
                        for nb in a.boundary_list for sd in a.seed_list])
            if len({r["n_boundary"] for r in rows}) > 1:
                rule = ("each bond's own stretch" if not ell else
                        f"the stretch averaged over clot.snap_length = {ell:g}")
                rule += (" and one snap ratio (clot.snap_length = 0)" if not (ell or lG)
                         else "" if not lG else
                         f", each bond's snap ratio scaled to one fracture energy "
                         f"(clot.snap_reference_length = {lG:g})")
                L += [f"## The network refined at a fixed grid, {ng}, rupture at "
                      f"{rule} (chorin, dt = 1e-3)", "",
                      f"`python bench/snap_convergence.py --study network --network-grids "
                      f"{ng} --boundaries "
                      f"{','.join(dict.fromkeys(str(r['n_boundary']) for r in rows))} --seeds "
                      f"{','.join(dict.fromkeys(str(r.get('seed', 0)) for r in rows))} "
                      f"--snap-lengths {ell:g} --snap-references {lG:g} "
                      f"{settings}{_network_k_option(rows, a)}{_cap(rows)}`; "
                      f"{_provenance(rows)}.  Each row its own network: "
                      "`clot.n_boundary` boundary beads, the interior seeded (`clot.seed`) at "
                      "the scene's `clot.interior_spacing` times their spacing, so the networks "
                      "of one n_boundary differ in their interiors only.", ""]
                L += [f"- n_boundary {r['n_boundary']}, seed {r.get('seed', 0)}: "
                      f"{_network_text(r['network'])}; markers {r['markers']}, "
                      f"s = {r['marker_length']:.4g}" for r in rows]
                L += [""] + series_table(rows, lambda r: f"{r['n_boundary']} / {r.get('seed', 0)}",
                                         "n_boundary / seed") + [""]
                L += foot_resolution(rows, lambda r: f"n_boundary {r['n_boundary']} / "
                                     f"seed {r.get('seed', 0)}") + [""]
                L += ["By n_boundary, over the seeds (mean, and the range min .. max):", "",
                      "| n_boundary | runs | first snap t | first embolus t | embolus beads | "
                      "embolus area | half shed t | left on the wall at half shed |",
                      "|---|---|---|---|---|---|---|---|"]
                for nb in dict.fromkeys(r["n_boundary"] for r in rows):
                    sub = [r for r in rows if r["n_boundary"] == nb]
                    cells = []
                    for name in ("first_snap", "first_embolus", "embolus_beads",
                                 "embolus_area", "half_shed", "stump"):
                        v = [_value(r, name) for r in sub if _value(r, name) is not None]
                        cells.append("-" if not v else
                                     f"{np.mean(v):.4g} ({min(v):.4g} .. {max(v):.4g})"
                                     + (f", sd {np.std(v, ddof=1):.2g}" if len(v) > 1
                                        else ""))
                    L.append(f"| {nb} | {len(sub)} | " + " | ".join(cells) + " |")
                L += ["", "*Left on the wall at half shed*: the share of the clot's rest "
                      "area still anchored when half of it has broken away (the rest is in "
                      "pieces: the first embolus and the debris).  The first embolus is the "
                      "clot's body torn off an anchored base: as the base left on the wall "
                      "thins with the network, the embolus's area grows.", ""]
                L += _ensemble_lines(rows)
                if (ell, lG) in earlier:
                    L += _paired_lines(rows, *earlier[(ell, lG)])
                earlier[(ell, lG)] = (ng, rows)
    from clot_petsc.io.atomic import write_csv, write_text
    # (the report beside its cache: a study into a scratch cache leaves the committed
    # tables as they are)
    write_text(a.cache.with_suffix(".md"), "\n".join(L).rstrip() + "\n")
    rows = []
    for r in sorted(data.values(), key=lambda r: r["key"]):
        row = {k: r.get(k, 0) for k in (
            "grid", "spacing", "per_edge", "n_boundary", "seed", "marker_length", "dt",
            "scheme", "ranks", "steps", "wall_s", "max_stretch", "markers", "commit", "date")}
        for name, _ in EVENTS:
            e = r.get(name)
            row[f"{name}_step"] = e["step"] if e else None
            row[f"{name}_t"] = e["t"] if e else None
            row[f"{name}_s"] = e["t_phys"] if e else None
        row["first_snap_bonds"] = (" ".join(str(b["bond"]) for b in r["first_snap"]["bonds"])
                                   if r["first_snap"] else None)
        row["first_embolus_beads"] = (r["first_embolus"]["beads"] if r["first_embolus"]
                                      else None)
        row["first_embolus_area"] = (r["first_embolus"]["area"] if r["first_embolus"]
                                     else None)
        rows.append(row)
    write_csv(a.cache.with_suffix(".csv"), rows)
    print("\n".join(L))


# ----------------------------------------------------------------------------- main
def _ensemble_lines(rows):
    """Whether the events' means over the interiors move with n_boundary by more than
    the interiors' own scatter: for each pair of successive n_boundary, the difference of
    the means against its standard error (Welch), for the first snap and half shed; and
    the observed order of the means from successive triples."""
    by = {}
    for r in rows:
        by.setdefault(r["n_boundary"], []).append(r)
    nbs = sorted(by)
    out = []
    for name, text in (("first_snap", "first snap"), ("first_embolus", "first embolus"),
                       ("embolus_area", "first embolus's area"), ("half_shed", "half shed"),
                       ("stump", "share left on the wall at half shed")):
        parts = []
        for a, b in zip(nbs, nbs[1:]):
            va = [_value(r, name) for r in by[a] if _value(r, name) is not None]
            vb = [_value(r, name) for r in by[b] if _value(r, name) is not None]
            if len(va) < 2 or len(vb) < 2:
                continue
            d = np.mean(vb) - np.mean(va)
            se = math.sqrt(np.var(va, ddof=1) / len(va) + np.var(vb, ddof=1) / len(vb))
            parts.append(f"{a} -> {b}: {d:+.3f} ({d / np.mean(va):+.1%}), "
                         f"{abs(d) / se:.1f} standard errors")
        if parts:
            out.append(f"- {text}, change of the mean over the interiors: " + "; ".join(parts))
        # the means' own convergence, coarse network to fine (a single run: its value)
        have = [nb for nb in nbs if any(_value(r, name) is not None for r in by[nb])]
        means = [float(np.mean([_value(r, name) for r in by[nb]
                                if _value(r, name) is not None])) for nb in have]
        for line in _orders(means, [f"n_boundary {nb}" for nb in have]):
            out.append(f"- {text}, mean over the interiors, over {line}")
    return out + [""] if out else []


def _paired_lines(rows, other_grid, other):
    """The same interiors (n_boundary and seed) on this grid against ``other_grid``'s
    runs ``other``: for each n_boundary the mean, min and max of the relative change of
    the half-shed time (a grid's effect on each network, free of the interiors'
    scatter)."""
    at = {(r["n_boundary"], r.get("seed", 0)): _value(r, "half_shed") for r in other}
    parts = []
    for nb in dict.fromkeys(r["n_boundary"] for r in rows):
        d = [_value(r, "half_shed") / at[(nb, r.get("seed", 0))] - 1.0 for r in rows
             if r["n_boundary"] == nb and _value(r, "half_shed") is not None
             and at.get((nb, r.get("seed", 0))) is not None]
        if d:
            plural = "s" if len(d) > 1 else ""
            parts.append(f"n_boundary {nb}: {np.mean(d):+.2%} ({len(d)} interior{plural}, "
                         f"{min(d):+.1%} .. {max(d):+.1%})")
    return ([f"- half shed, the same interiors against {other_grid}: " + "; ".join(parts),
             ""] if parts else [])


def _value(r, name):
    """A run's number for the summaries over interiors: an event's time t, the first
    embolus's beads (``embolus_beads``) or area (``embolus_area``), or the share of the
    clot's rest area still anchored at half shed (``stump``); None where the run has
    none."""
    if name == "stump":
        return None if not r.get("half_shed") else 1.0 - r["half_shed"]["fraction"]
    if name in ("embolus_beads", "embolus_area"):
        e = r.get("first_embolus")
        return None if not e else e["beads" if name == "embolus_beads" else "area"]
    return _t(r, name) if r.get(name) else None


def _floats(text):
    return [float(v) for v in text.split(",") if v]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--study", default=",".join(STUDIES),
                    help=f"comma-separated studies to run: {', '.join(STUDIES)} "
                         "(default: all)")
    ap.add_argument("--spacing", type=float, default=0.5,
                    help="clot.marker_spacing (cells) of every study")
    ap.add_argument("--per-edge", type=int, default=4,
                    help="clot.markers_per_edge of every study but markers")
    ap.add_argument("--grids", default="125x25,250x50,500x100,1000x200,2000x400@2",
                    help="grids of the grid study, coarse to fine (NXxNY, or NXxNY@2 for "
                         "2 ranks)")
    ap.add_argument("--grid-boundaries", default=str(N_BOUNDARY),
                    help="clot.n_boundary of the grid study's networks (one series each)")
    ap.add_argument("--grid-snap-lengths", default="0",
                    help="clot.snap_length of the grid study's runs (one series each)")
    ap.add_argument("--network-per-edge", default="", metavar="NB:K,...",
                    help="clot.markers_per_edge K of the network study's n_boundary NB "
                         "where not --per-edge (e.g. 400:1: a fine network's markers as far "
                         "apart as the 100-bead network's at 4)")
    ap.add_argument("--per-edges", default="1,2,4,8",
                    help="clot.markers_per_edge values of the markers study")
    ap.add_argument("--marker-grids", default="500x100",
                    help="grids of the markers study")
    ap.add_argument("--dts", default="1e-3,5e-4,2.5e-4", help="time steps of the dt study")
    ap.add_argument("--dt-grids", default="500x100",
                    help="grids of the dt study")
    ap.add_argument("--scheme-grids", default="250x50,500x100",
                    help="grids of the ab2cn runs")
    ap.add_argument("--ranks-grid", default="250x50",
                    help="grid of the 1-rank against 2-rank comparison")
    ap.add_argument("--boundaries", default="50,100,200",
                    help="clot.n_boundary values of the network study")
    ap.add_argument("--network-grids", default="500x100,1000x200",
                    help="grids of the network study (a grid@2 runs on 2 ranks)")
    ap.add_argument("--seeds", default="0,1,2",
                    help="clot.seed values (the interior) of the network study")
    ap.add_argument("--snap-lengths", default="0,0.03",
                    help="clot.snap_length values of the network study")
    ap.add_argument("--snap-references", default="0,0.0208",
                    help="clot.snap_reference_length values of the network study (each "
                         "with the bond's own stretch; 0.0208: the median rest length of "
                         "the 100-bead network)")
    ap.add_argument("--max-time", type=float, default=MAX_TIME,
                    help="dimensionless time at which a run that has not shed half the "
                         "clot stops")
    ap.add_argument("--cache", type=Path, default=OUT / "snap_convergence.json",
                    help="JSON file of finished runs (read, and added to run by run); "
                         "the report goes beside it (its .md and .csv)")
    ap.add_argument("--fresh", action="store_true",
                    help="repeat runs already in the cache")
    ap.add_argument("--tabulate", action="store_true",
                    help="run nothing: write the report from the cache")
    ap.add_argument("--resumable", type=Path, metavar="DIR",
                    help="make each run resumable: its checkpoint every 1000 steps in a "
                         "folder of DIR named by its key; a run stopped early goes on from "
                         "there when the study is run again")
    ap.add_argument("--case", help=argparse.SUPPRESS)   # one run, into the cache (mpiexec)
    a = ap.parse_args(argv)
    a.study_list = [s for s in a.study.split(",") if s]
    bad = set(a.study_list) - set(STUDIES)
    if bad:
        ap.error(f"--study: unknown {', '.join(sorted(bad))} (choose from {', '.join(STUDIES)})")
    a.dt_list = _floats(a.dts)
    a.grid_list = [g for g in a.grids.split(",") if g]
    a.per_edge_list = [int(v) for v in a.per_edges.split(",") if v]
    try:
        a.network_k = {int(nb): int(k) for nb, k in
                       (v.split(":") for v in a.network_per_edge.split(",") if v)}
    except ValueError:
        ap.error(f"--network-per-edge {a.network_per_edge!r}: give NB:K pairs, e.g. 400:1")
    a.boundary_list = [int(v) for v in a.boundaries.split(",") if v]
    a.grid_boundary_list = [int(v) for v in a.grid_boundaries.split(",") if v]
    a.grid_snap_length_list = _floats(a.grid_snap_lengths)
    a.seed_list = [int(v) for v in a.seeds.split(",") if v]
    a.snap_length_list = _floats(a.snap_lengths)
    a.snap_reference_list = _floats(a.snap_references)
    # the rupture rules of the network study: each snap length with a fixed ratio, and
    # each reference length with the bond's own stretch
    a.rules = ([(ell, 0.0) for ell in a.snap_length_list]
               + [(0.0, lG) for lG in a.snap_reference_list if lG])
    if a.case:
        from petsc4py import PETSc
        rank0 = PETSc.COMM_WORLD.getRank() == 0
        r = run_case(a.case, a.max_time,
                     save=(lambda r: store(a.cache, r)) if rank0 else None,
                     resume=_resume_folder(a, a.case))
        if rank0:
            store(a.cache, r)
        return
    if not a.tabulate:
        key = lambda g, **kw: case_key(g, a.spacing, kw.pop("per_edge", a.per_edge),  # noqa
                                       kw.pop("dt", 1e-3), **kw)
        keys = []
        if "grid" in a.study_list:
            keys += [key(_grid_name(g)[0], ranks=_grid_name(g)[1], n_boundary=nb,
                         snap_length=ell, dt=_grid_dt(g))
                     for nb in a.grid_boundary_list for ell in a.grid_snap_length_list
                     for g in a.grid_list]
        if "markers" in a.study_list:
            keys += [key(g, per_edge=k) for g in a.marker_grids.split(",")
                     for k in a.per_edge_list]
        if "dt" in a.study_list:
            keys += [key(g, dt=dt, n_boundary=nb) for nb in a.grid_boundary_list
                     for g in a.dt_grids.split(",") for dt in a.dt_list]
        if "scheme" in a.study_list:
            keys += [key(g, scheme="ab2cn", n_boundary=nb) for nb in a.grid_boundary_list
                     for g in a.scheme_grids.split(",")]
        if "ranks" in a.study_list:
            keys += [key(a.ranks_grid, ranks=r, n_boundary=nb) for nb in a.grid_boundary_list
                     for r in (1, 2)]
        if "network" in a.study_list:
            keys += [key(_grid_name(ng)[0], ranks=_grid_name(ng)[1], n_boundary=nb,
                         seed=sd, snap_length=ell, snap_reference=lG,
                         per_edge=a.network_k.get(nb, a.per_edge))
                     for ng in a.network_grids.split(",")
                     for ell, lG in a.rules for nb in a.boundary_list
                     for sd in a.seed_list]
        for k in dict.fromkeys(keys):
            ensure(k, a)
    report(a)


if __name__ == "__main__":
    main()
