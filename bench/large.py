"""Large problems: clots of 1e4 and 1e5 beads, several clots, and the
4000 x 800 grid; set-up time, time per step, GMRES iterations and the peak memory per
rank beside the estimate that `check` prints.

Each case runs in its own process (under run/mpiexec -n P for P > 1): the scene is built
(set-up), one step is taken (it builds the implicit solve: N in the dense mode, the
preconditioner in the Krylov mode, the condensed stiffness, the first SNES Jacobian),
then a case's warm-up steps run untimed (the first steps of a stiff clot from rest on a
fine grid, whose markers move a good part of a cell a step before it settles: the
dense solve then makes N anew every step), then its timed steps (the median; the phases
are their means).  Peak memory is VmHWM of /proc/self/status,
the largest over the ranks.  The machine is a shared 2-core box: timings are noisy.

    .venv/bin/python bench/large.py           # -> docs/benchmarks/large.{md,json}
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance
from worker import peak_memory, timed_steps

ROOT = Path(__file__).resolve().parents[1]
STEPS = 3

DEV = ["flow.inflow=poiseuille", "output.plots=false"]
T1E4_500 = ["domain.nx=500", "domain.ny=100", "clot.n_boundary=180",
            "clot.interior_spacing=0.5"]
T1E4_1000 = ["domain.nx=1000", "domain.ny=200", "clot.n_boundary=288",
             "clot.interior_spacing=0.9"]
T1E5_1000 = ["domain.nx=1000", "domain.ny=200", "clot.n_boundary=500",
             "clot.interior_spacing=0.5"]
G4000 = ["domain.nx=4000", "domain.ny=800", "clot.n_boundary=640", "time.dt=5e-4"]

#: (case, scene, overrides, ranks, PETSc options, timed steps[, warm-up steps])
CASES = [
    ("1e4 beads", "thesis_re346_f1e5", T1E4_500 + ["clot.implicit_solver=dense"], 1, [], STEPS),
    ("1e4 beads", "thesis_re346_f1e5", T1E4_500 + ["clot.implicit_solver=krylov"], 1, [], STEPS),
    ("1e4 beads", "thesis_re346_f1e5", T1E4_1000 + ["clot.implicit_solver=dense"], 1, [],
     STEPS),
    ("1e4 beads", "thesis_re346_f1e5", T1E4_1000 + ["clot.implicit_solver=krylov"], 1, [],
     STEPS),
    ("1e5 beads", "thesis_re346_f1e5", T1E5_1000 + ["clot.implicit_solver=dense"], 1, [],
     2),
    ("1e5 beads", "thesis_re346_f1e5", T1E5_1000 + ["clot.implicit_solver=krylov"], 1, [],
     2),
    ("three clots", "three_clots", [], 1, [], 10),
    ("three clots", "three_clots", [], 2, [], 10),
    ("4000x800", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=krylov"], 1, [], 2),
    ("4000x800", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=krylov"], 2, [], 2),
    ("4000x800", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=dense"], 1, [], 20),
    ("4000x800", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=dense"], 2, [], 20),
    ("4000x800 settled", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=dense"], 1,
     [], 20, 40),
    ("4000x800 settled", "thesis_re346_f1e4", G4000 + ["clot.implicit_solver=dense"], 2,
     [], 20, 40),
]


def worker(spec):
    from mpi4py import MPI
    from clot_petsc import scene as sc
    from clot_petsc.checks import estimates
    from clot_petsc.simulation import Simulation
    comm = MPI.COMM_WORLD
    scene = sc.resolve(spec["scene"], spec["overrides"] + DEV)
    comm.Barrier()
    t0 = time.perf_counter()
    sim = Simulation(scene)
    comm.Barrier()
    construct = time.perf_counter() - t0
    t0 = time.perf_counter()
    sim.step()
    comm.Barrier()
    first = time.perf_counter() - t0
    clot, imp = sim.clot, sim.integrator.coupling("clot").marker_solve
    times, its, ph = timed_steps(sim, spec["warm"], spec["steps"], comm)
    peak = comm.allreduce(peak_memory(), op=MPI.MAX)
    est = estimates(scene, ranks=comm.Get_size())
    if comm.Get_rank() == 0:
        np.save(spec["out"], clot.net.X)
        print("RESULT " + json.dumps(dict(
            beads=int(clot.net.n_beads), boundary=int(len(clot.moving())),
            mode=imp.mode, construct_s=construct, first_step_s=first,
            ms_per_step=float(np.median(times)) * 1e3, gmres_its=float(np.mean(its)),
            phases=ph, peak_mib=peak / 2 ** 20,
            estimate_mib=est["memory_per_rank_bytes"] / 2 ** 20,
            estimated_beads=est.get("beads"))), flush=True)


def run(k, case, scene, overrides, P, petsc, steps, tmp, warm=0):
    out = tmp / f"X_{k}.npy"
    spec = dict(scene=scene, overrides=overrides, steps=steps, warm=warm, out=str(out))
    cmd = [sys.executable, __file__, "--worker", json.dumps(spec)] + petsc
    if P > 1:
        cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(P)] + cmd
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not line:
        raise SystemExit(f"case {k} failed: {p.stderr[-3000:]}")
    r = json.loads(line[0][7:])
    r.update(case=case, scene=scene, overrides=overrides, ranks=P, petsc=petsc, warm=warm,
             grid="x".join(o.split("=")[1] for o in overrides if o.startswith("domain.n"))
             or "250x50", wall_s=time.perf_counter() - t, X=str(out))
    return r


def fluid_and_marker(ph):
    """(fluid, marker) ms a step from a run's phases: 'clot spread' runs inside the
    stepper's 'advection', 'ib projection' inside 'clot implicit': each is counted once,
    as marker work."""
    fluid = sum(ph.get(k, 0) for k in ("advection", "velocity solve", "pressure solve",
                                       "correction")) - ph.get("clot spread", 0)
    return fluid, sum(v for k, v in ph.items() if k.startswith("clot"))


def table(rows):
    head = ["case", "grid", "beads", "boundary beads", "ranks", "marker solve", "set-up s",
            "first step s", "warm-up steps", "ms/step", "GMRES its a step", "fluid ms",
            "marker ms", "peak RSS MiB/rank", "check's estimate", "est./peak"]
    L = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        fluid, marker = fluid_and_marker(r["phases"])
        L.append("| " + " | ".join([
            r["case"], r["grid"], f"{r['beads']:,}", str(r["boundary"]), str(r["ranks"]),
            r["mode"], f"{r['construct_s']:.1f}", f"{r['first_step_s']:.1f}",
            str(r.get("warm", 0)), f"{r['ms_per_step']:.0f}", f"{r['gmres_its']:.1f}",
            f"{fluid:.0f}", f"{marker:.0f}", f"{r['peak_mib']:.0f}", f"{r['estimate_mib']:.0f}",
            f"{r['estimate_mib'] / r['peak_mib']:.2f}"]) + " |")
    return L


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker")
    a, petsc = ap.parse_known_args()
    if a.worker:
        import petsc4py
        petsc4py.init([sys.argv[0]] + petsc)
        return worker(json.loads(a.worker))
    tmp = ROOT / "results" / "large"
    tmp.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    for k, c in enumerate(CASES):
        r = run(k, *c[:6], tmp, *c[6:])
        rows.append(r)
        print({key: v for key, v in r.items() if key not in ("phases", "X")}, flush=True)
    for r in rows:          # 2 ranks against 1 rank, same scene
        base = [b for b in rows if b["ranks"] == 1 and b["scene"] == r["scene"]
                and b["overrides"] == r["overrides"] and b["warm"] == r["warm"]]
        r["max_bead_diff_vs_1rank"] = (float(np.abs(np.load(r["X"]) - np.load(base[0]["X"])).max())
                                       if r["ranks"] > 1 and base else None)
    total = time.perf_counter() - t0
    cpu = provenance.cpu()
    from petsc4py import PETSc
    pv = ".".join(map(str, PETSc.Sys.getVersion()))
    by = {(r["case"], r["grid"], r["ranks"], r["mode"]): r for r in rows}
    diffs = ", ".join(f"{r['case']} {r['grid']}: {r['max_bead_diff_vs_1rank']:.1e}"
                      for r in rows if r.get("max_bead_diff_vs_1rank") is not None)
    L = ["# Large problems: many beads, several clots, 4000 x 800", "",
         f"Made by `bench/large.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC "
         f"({cpu}, 2 cores shared with other work: timings are noisy; PETSc {pv}); "
         f"{total / 60:.1f} min in all.  Command: `.venv/bin/python bench/large.py`.  "
         "Thesis clot (semi-ellipse a = b = 0.25, Re 346) with more beads as listed, "
         "developed Poiseuille inflow.  *set-up*: building the scene (grid, operators, "
         "network); *first step*: the first step, which builds the implicit solve (N or the "
         "preconditioner), the condensed stiffness and the first SNES Jacobian; *ms/step*: "
         "median of the next steps (2-10); *fluid/marker ms*: per step, the stepper's phases "
         "and the clot's (incl. the coupling's projections); *peak RSS*: VmHWM, largest rank; "
         "*check's estimate*: what `python -m clot_petsc check` prints for that scene and "
         "rank count.  Default solvers throughout (the 1e5-bead interior is factorised by "
         "CHOLMOD).  Raw numbers: `large.json`.", ""]
    L += table(rows)
    L += ["", f"1 and 2 ranks give the same beads (largest difference): {diffs}.", ""]
    kd = by.get(("1e4 beads", "1000x200", 1, "dense"))
    kk = by.get(("1e4 beads", "1000x200", 1, "krylov"))
    if kd and kk:
        from clot_petsc.ib.implicit import AUTO_DENSE_MAX
        L += [f"Dense against Krylov at 1000 x 200 with {kd['boundary']} boundary beads: the "
              f"dense mode's first step (N from the projection's tables, its inverse) takes "
              f"{kd['first_step_s']:.1f} s and then {kd['ms_per_step']:.0f} ms a step "
              f"({kd['gmres_its']:.1f} projections); GMRES with the local preconditioner "
              f"needs {kk['gmres_its']:.0f} projections a step ({kk['ms_per_step']:.0f} ms).  "
              f"`clot.implicit_solver = 'auto'` keeps the dense mode up to {AUTO_DENSE_MAX} "
              "boundary beads."]
    for case, when in (("4000x800", "over the first steps"),
                       ("4000x800 settled", "once the clot has settled (after 40 steps)")):
        for P in (1, 2):
            g = by.get((case, "4000x800", P, "dense"))
            if not g:
                continue
            fluid, marker = fluid_and_marker(g["phases"])
            L += ["", f"At 4000 x 800 with {g['boundary']} boundary beads on {P} "
                  f"rank{'s' if P > 1 else ''}, {when}, the dense mode's clot work is "
                  f"{marker / fluid:.2f} times the fluid step's ({marker:.0f} against "
                  f"{fluid:.0f} ms a step)."]
    (ROOT / "docs" / "benchmarks" / "large.json").write_text(
        json.dumps([{k: v for k, v in r.items() if k != "X"} for r in rows], indent=1) + "\n")
    md = ROOT / "docs" / "benchmarks" / "large.md"
    notes = md.read_text().split("<!-- notes -->", 1)[1] if md.exists() and \
        "<!-- notes -->" in md.read_text() else "\n"
    md.write_text("\n".join(L) + "\n\n<!-- notes -->" + notes)
    print("\n".join(L))


if __name__ == "__main__":
    main()
