"""The dense marker solve's mobility N = J P J^T read off the projection's lattice
Green's function (clot_petsc.ib.mobility) against N probed by projections: time and
agreement, and the cost of a rebuild in projections (the payback rule's
``KERNEL_REBUILD_TABLES``, ``KERNEL_REBUILD_ASSEMBLY``, ``KERNEL_REBUILD_SCALE``,
``FACTOR_REBUILD_SCALE``).

    .venv/bin/python bench/mobility.py                 # -> docs/benchmarks/mobility.md
    .venv/bin/python bench/mobility.py --cases 500x100:100,1000x200:500   # a look

Each case (grid : boundary beads) is the scene of bench/marker_iterations.py (the thesis
clot, Re 346, factor 1e5, developed Poiseuille inflow) after one step, in its own
process.  Timed there: one projection of the coupling (spread, pressure solve,
interpolate; the median of five), N from the tables (the box's tables and the look-ups),
N again with the tables kept (a rebuild), the dense lagged inverse made from it in
both forms (CA = C (I + N C)^{-1}, and the factors: clot_petsc.ib.lagged), and N
probed (2 n
projections) where that takes less than ``--probe-max`` seconds by the projection's
time; the relative difference of the two N (Frobenius).  A second table: the same N
kept in the markers' faces (``BoxMobility.faces``), its Woodbury inverse, a rebuild's
cost in that form (``FACE_PRODUCT_SCALE``, ``FACE_REBUILD_SCALE``) and one direction's
marker-space work in both forms.
"""
from __future__ import annotations

import argparse
import json
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance
from marker_iterations import overrides
from worker import run_worker

ROOT = Path(__file__).resolve().parents[1]
CASES = ("256x64:2000,1024x256:2000,500x100:100,500x100:500,500x100:2000,1000x200:100,1000x200:500,1000x200:2000,"
         "2000x400:500,2000x400:2000,4000x800:640,4000x800:2000")


def worker(spec):
    from clot_petsc import scene as sc
    from clot_petsc.ib import implicit
    from clot_petsc.ib.mobility import BoxMobility
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("thesis_re346_f1e5", spec["overrides"]))
    sim.step()
    imp = sim.integrator.coupling("clot").marker_solve
    fluid, g, n2 = sim.stepper, sim.grid, 2 * imp.n
    rng = np.random.default_rng(1)
    tp = []
    for _ in range(5):
        w = rng.standard_normal(n2)
        t = time.perf_counter()
        imp.apply_N(w, fluid)
        tp.append(time.perf_counter() - t)
    t_proj = float(np.median(tp))
    Ju, Jv = imp._all_columns(imp._X)
    faces = len(np.unique(Ju.indices)) + len(np.unique(Jv.indices))
    box = BoxMobility(g.nx, g.ny, g.hx, g.hy)
    t = time.perf_counter()
    Nk = box.matrix(Ju, Jv)
    t_kernel = time.perf_counter() - t
    t = time.perf_counter()
    box.matrix(Ju, Jv)             # (a rebuild: the box's tables kept)
    t_lookup = time.perf_counter() - t
    imp.N = Nk
    t_inv, rule = {}, {}
    for form, factored in (("maps", False), ("factors", True)):
        t = time.perf_counter()
        imp._make_inverses(factored=factored)
        t_inv[form] = time.perf_counter() - t
        imp._eager = factored   # (the rule's estimate for a rebuild in that form)
        rule[form] = float(imp._rebuild_cost())
        cholesky = imp.inverse_forms == ["cholesky"] if factored else None
    imp._eager = False
    # the same N kept in the markers' faces (J_S P_S J_S^T) and its Woodbury inverse
    t = time.perf_counter()
    face = box.faces(Ju, Jv)
    t_faces = time.perf_counter() - t
    imp.N = face
    t = time.perf_counter()
    imp._make_inverses()
    t_inv["faces"] = time.perf_counter() - t
    rule["faces"] = float(imp._rebuild_cost())
    rel_faces = float(np.linalg.norm(face.toarray() - Nk) / np.linalg.norm(Nk))
    # a direction's marker-space work (the lagged inverse's step) in each form
    t_dir = {}
    for form, setup in (("factors", lambda: (setattr(imp, "N", Nk), imp._make_inverses(True))),
                        ("faces", lambda: (setattr(imp, "N", face), imp._make_inverses()))):
        setup()
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            imp._lagged_step(rng.standard_normal(n2))
            ts.append(time.perf_counter() - t)
        t_dir[form] = float(np.median(ts))
    imp.N = Nk
    rel = t_probe = None
    if n2 * t_proj <= spec["probe_max"]:
        t = time.perf_counter()
        Np = imp._probe_columns(np.arange(n2), fluid)
        t_probe = time.perf_counter() - t
        Np = 0.5 * (Np + Np.T)
        rel = float(np.linalg.norm(Nk - Np) / np.linalg.norm(Np))
    print("RESULT " + json.dumps(dict(
        markers=int(imp.n), points=int(len(imp.marker_positions)), faces=int(faces),
        t_proj=t_proj, t_kernel=t_kernel, t_lookup=t_lookup, t_inv=t_inv,
        cholesky=cholesky, t_probe=t_probe, rel=rel, rule=rule, t_faces=t_faces,
        rel_faces=rel_faces, t_dir=t_dir,
        face_form=bool(faces <= implicit.FACE_FORM_MAX * n2))), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=CASES, help="grid:boundary beads, comma-separated")
    ap.add_argument("--probe-max", type=float, default=120.0,
                    help="probe N only where its 2 n projections take at most this (s)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "mobility.md"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(json.loads(a.worker))
    rows = []
    for case in a.cases.split(","):
        grid, nb = case.split(":")
        spec = dict(overrides=overrides(grid, int(nb), "dense"), probe_max=a.probe_max)
        rows.append(dict(grid=grid, nb=int(nb), **run_worker(__file__, spec, ROOT)))
        print(rows[-1], flush=True)
    L = ["# The markers' mobility N from the projection's lattice Green's function", "",
         f"Made by `bench/mobility.py --cases {a.cases}` on "
         f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit {provenance.commit()}, "
         "1 rank (a shared 2-core machine: times are indicative).  The scene of "
         "marker_iterations.md after one step.  *faces*: the faces the markers' "
         "stencils touch (both families; the look-ups grow as their square); *N from "
         "tables*: the box's tables (FFTs) and the look-ups, *again*: the look-ups alone "
         "(a rebuild: the tables kept); *CA* and *factors*: the lagged inverse in its two "
         "forms (CA = C (I + N C)^{-1}, or the Cholesky factor of C^{-1} + N -- marked "
         "LU where C was not positive definite enough and the LU factors of I + N C were "
         "made instead); *rebuild*: the look-ups and the inverse in projections of the "
         "grid, measured and as the payback rule estimates it "
         "(`ImplicitForce._rebuild_cost`), in each form; *probed*: N by "
         "2 n projections (measured where at most --probe-max s, else 2 n times the "
         "projection); *difference*: |N_tables - N_probed| / |N_probed|.", "",
         "| grid | boundary beads | IB points | faces | projection ms | N from tables s "
         "| again s | CA s | factors s | rebuild with CA: measured / rule "
         "| rebuild with factors: measured / rule | N probed s | difference |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            L.append(f"| {r['grid']} | {r['nb']} | error: {r['error']} | | | | | | | | | "
                     "| |")
            continue
        probed = (f"{r['t_probe']:.1f}" if r["t_probe"] is not None
                  else f"({2 * r['markers'] * r['t_proj']:.0f})")
        diff = f"{r['rel']:.1e}" if r["rel"] is not None else "-"
        def rebuild(form):
            return (f"{(r['t_lookup'] + r['t_inv'][form]) / r['t_proj']:.1f} / "
                    f"{r['rule'][form]:.1f}")
        L.append(f"| {r['grid']} | {r['markers']} | {r['points']} | {r['faces']:,} | "
                 f"{1e3 * r['t_proj']:.1f} | {r['t_kernel']:.2f} | {r['t_lookup']:.2f} | "
                 f"{r['t_inv']['maps']:.2f} | {r['t_inv']['factors']:.2f}"
                 f"{'' if r['cholesky'] else ' (LU)'} | {rebuild('maps')} | "
                 f"{rebuild('factors')} | {probed} | {diff} |")
    L += ["", "## N kept in the markers' faces", "",
          "The same N as J_S P_S J_S^T over the union S of the markers' stencil faces "
          "(`BoxMobility.faces`), its lagged inverse by Woodbury's identity in |S| "
          "unknowns (`clot_petsc.ib.lagged`, the form faces).  *form*: the one the dense mode "
          "takes (faces where |S| <= FACE_FORM_MAX 2 n); *P_S*: its look-ups (tables "
          "kept); *inverse*: J_S^T C and the factorisation; *rebuild*: both in "
          "projections, measured / the rule's; *direction*: one step of the lagged "
          "inverse (the marker-space work of a GMRES direction), with the Cholesky "
          "factors of the bead-space N and with the face-kept one; *difference*: "
          "|N_faces - N| / |N|.", "",
          "| grid | boundary beads | 2 n | faces | form | P_S s | inverse s "
          "| rebuild: measured / rule | direction ms: factors / faces | difference |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            continue
        L.append(f"| {r['grid']} | {r['markers']} | {2 * r['markers']:,} | "
                 f"{r['faces']:,} | {'faces' if r['face_form'] else 'beads'} | "
                 f"{r['t_faces']:.3f} | {r['t_inv']['faces']:.3f} | "
                 f"{(r['t_faces'] + r['t_inv']['faces']) / r['t_proj']:.1f} / "
                 f"{r['rule']['faces']:.1f} | {1e3 * r['t_dir']['factors']:.1f} / "
                 f"{1e3 * r['t_dir']['faces']:.1f} | {r['rel_faces']:.1e} |")
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
