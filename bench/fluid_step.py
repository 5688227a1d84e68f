#!/usr/bin/env python
"""Benchmark of the flow-only fluid step (no clot) of the thesis channel.

Channel lx = 5, ly = 1, Re = 346, dt = 1e-3, start-up Poiseuille inflow, upwind 0, solver
rtol 1e-10 (the scene defaults).  For every configuration (grid size, scheme, pressure and
velocity solver family, 1 or 2 MPI ranks) a *worker* process builds the grid and the
:class:`~clot_petsc.fluid.stepper.Stepper`, runs warm-up steps, then times each
``stepper.step()`` with ``time.perf_counter`` (an MPI barrier before each step; on 2 ranks
a step's time is the slower rank's) and prints one JSON line.

Usage
-----
    .venv/bin/python bench/fluid_step.py            # everything (several minutes)
    .venv/bin/python bench/fluid_step.py --quick    # 250x50 and 500x100 only
    .venv/bin/python bench/fluid_step.py --sizes 250x50,1000x200 --ranks 1
    .venv/bin/python bench/fluid_step.py --sizes 250x50 --combos fft:fft --schemes chorin \\
        --repeat-check --repeats 3                  # reruns, compared with the stored CSV

The driver (the default mode) launches the workers one after another, serially for 1 rank
and through ``run/mpiexec -n 2`` for 2, collects their JSON lines and writes
``docs/benchmarks/fluid_step.md`` and ``docs/benchmarks/fluid_step.csv``; it also runs one
2000x400 default (fft, fft, chorin) worker on 1 rank with ``-log_view`` and stores PETSc's
report in ``docs/benchmarks/fluid_step_logview_2000x400.txt``.  ``--repeat-check`` writes
none of these: it replaces only the "Repeatability" section of the Markdown file.

Worker mode (``--worker``) is what the driver runs; it can be run by hand too:
    .venv/bin/python bench/fluid_step.py --worker --nx 250 --ny 50 --pressure fft \\
        --velocity fft --scheme chorin --steps 100
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUTDIR = ROOT / "docs" / "benchmarks"
MD_PATH, CSV_PATH = OUTDIR / "fluid_step.md", OUTDIR / "fluid_step.csv"
LOGVIEW_PATH = OUTDIR / "fluid_step_logview_2000x400.txt"
MPIEXEC = ROOT / "run" / "mpiexec"

# the thesis channel
LX, LY, RE, DT = 5.0, 1.0, 346.0, 1e-3
INFLOW = "startup_poiseuille"

SIZES = ((250, 50), (500, 100), (1000, 200), (2000, 400))
QUICK_SIZES = ((250, 50), (500, 100))
COMBOS = (("fft", "fft"), ("direct", "fft"), ("amg", "fft"), ("amg", "jacobi"))
AB2CN_SIZES = ((250, 50), (2000, 400))
#: Seibold's MATLAB code under Octave 7.3, flow only, 1 process, ms per step (the *vs Octave*
#: reference of docs/benchmarks/fluid_step.md)
OCTAVE_MS = {(250, 50): 3.9, (500, 100): 26.0, (1000, 200): 174.0, (2000, 400): 842.0}
WARMUP = 5
#: timed steps per size; slow (iterative-pressure) configurations get fewer at 2000x400
STEPS = {(250, 50): 200, (500, 100): 100, (1000, 200): 40, (2000, 400): 20}
SLOW_STEPS_2000 = 12
WORKER_TIMEOUT_S = 420
JSON_TAG = "FLUID_STEP_JSON "
PHASES = ("advection", "velocity solve", "pressure solve", "correction")
#: the pressure-solver table compares these families (with the fft velocity solver)
PRESSURE_FAMILIES = ("fft", "direct", "amg")


# ====================================================================== worker
def worker(args):
    import petsc4py
    petsc_argv = [sys.argv[0]] + (["-log_view"] if args.log_view else [])
    petsc4py.init(petsc_argv)
    from petsc4py import PETSc
    from mpi4py import MPI
    import numpy as np
    import scipy

    from clot_petsc.fluid.inflow import make_inflow
    from clot_petsc.fluid.solvers import make_ksp
    from clot_petsc.fluid.stepper import Stepper
    from clot_petsc.grid import MACGrid

    comm = PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    rank, size = mpi.Get_rank(), mpi.Get_size()

    class TimedKSP:
        """Proxy of a KSP that accumulates the wall time of ``solve`` alone."""

        def __init__(self, ksp):
            self._ksp, self.seconds, self.calls = ksp, 0.0, 0

        def solve(self, b, x):
            t = time.perf_counter()
            self._ksp.solve(b, x)
            self.seconds += time.perf_counter() - t
            self.calls += 1

        def reset(self):
            self.seconds, self.calls = 0.0, 0

        def __getattr__(self, name):
            return getattr(self._ksp, name)

    def max_all(x):
        return mpi.allreduce(x, op=MPI.MAX)

    grid = MACGrid(LX, LY, args.nx, args.ny, comm=comm)
    inflow = make_inflow(INFLOW, RE, LY)
    mpi.Barrier()
    t = time.perf_counter()
    st = Stepper(grid, RE, DT, inflow, scheme=args.scheme, pressure_solver=args.pressure,
                 velocity_solver=args.velocity, rtol=args.rtol)
    setup_s = max_all(time.perf_counter() - t)

    pressure_setup_s = None
    if args.pressure_setup:  # a second pressure KSP alone: its set-up (factorisation, AMG)
        mpi.Barrier()
        t = time.perf_counter()
        ksp = make_ksp(grid, st.Lp, st.op_p, "pressure_", args.pressure, args.rtol)
        pressure_setup_s = max_all(time.perf_counter() - t)
        ksp.destroy()

    timed = {k: TimedKSP(getattr(st, "ksp_" + k)) for k in ("u", "v", "p")}
    for k, proxy in timed.items():
        setattr(st, "ksp_" + k, proxy)

    for _ in range(args.warmup):
        st.step()
    st.timers.clear()  # the phases hold this dict: clear it in place
    for proxy in timed.values():
        proxy.reset()
    its = {"u": 0, "v": 0, "p": 0}
    times = np.empty(args.steps)
    for n in range(args.steps):
        mpi.Barrier()
        t = time.perf_counter()
        st.step()
        times[n] = time.perf_counter() - t
        for k in its:
            its[k] += st.iterations[k]
    step_times = np.empty_like(times)
    mpi.Allreduce(times, step_times, op=MPI.MAX)  # a step is done when its slowest rank is

    # phases: mean over ranks of each rank's own accumulated wall time
    phases = {name: mpi.allreduce(st.timers.get(name, 0.0), op=MPI.SUM) / size / args.steps
              for name in PHASES}
    solve_ms = {k: max_all(p.seconds) / max(p.calls, 1) * 1e3 for k, p in timed.items()}
    umax = st.u.norm(PETSc.NormType.INFINITY)
    vmax = st.v.norm(PETSc.NormType.INFINITY)
    ms = step_times * 1e3
    q25, q50, q75 = (float(x) for x in np.percentile(ms, [25, 50, 75]))
    res = {
        "nx": args.nx, "ny": args.ny, "cells": args.nx * args.ny, "scheme": args.scheme,
        "pressure": args.pressure, "velocity": args.velocity, "ranks": size,
        "warmup": args.warmup, "steps": args.steps, "rtol": args.rtol,
        "setup_s": setup_s, "pressure_setup_s": pressure_setup_s,
        "median_ms": float(np.median(ms)), "q25_ms": q25, "q75_ms": q75,
        "min_ms": float(ms.min()), "max_ms": float(ms.max()), "mean_ms": float(ms.mean()),
        "phase_ms": {k: v * 1e3 for k, v in phases.items()},
        "ksp_solve_ms": solve_ms,
        "its_per_solve": {k: its[k] / args.steps for k in its},
        "t_end": st.t, "umax": umax, "vmax": vmax,
        "petsc": "%d.%d.%d" % PETSc.Sys.getVersion(), "petsc4py": petsc4py.__version__,
        "numpy": np.__version__, "scipy": scipy.__version__,
        "mpi": MPI.Get_library_version().replace("\x00", "").split(",")[0].strip(),
        "pressure_pc": st.ksp_p.getPC().getType(),
        "pressure_factor": (st.ksp_p.getPC().getFactorSolverType()
                            if args.pressure == "direct" else None),
    }
    if rank == 0:
        print(JSON_TAG + json.dumps(res), flush=True)


# ====================================================================== driver
def parse_sizes(text):
    out = []
    for item in text.split(","):
        nx, ny = item.lower().split("x")
        out.append((int(nx), int(ny)))
    return tuple(out)


def parse_combos(text):
    return tuple(tuple(c.split(":")) for c in text.split(","))


def machine_info():
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {"cpu": model, "cores": os.cpu_count(), "usable_cores": usable,
            "os": platform.platform(), "python": platform.python_version()}


def loadavg():
    try:
        return Path("/proc/loadavg").read_text().split()[:3]
    except OSError:
        return ["?"] * 3


def worker_env():
    env = dict(os.environ)
    # one thread per process on both rank counts: 1 rank means 1 core
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    src = str(ROOT / "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def run_worker(cfg, steps, ranks, log_view=False, pressure_setup=False):
    """Run one worker; return (result dict, its whole stdout)."""
    nx, ny, scheme, pfam, vfam = cfg
    cmd = [sys.executable, str(ROOT / "bench" / "fluid_step.py"), "--worker", "--nx", str(nx),
           "--ny", str(ny), "--pressure", pfam, "--velocity", vfam, "--scheme", scheme,
           "--steps", str(steps), "--warmup", str(WARMUP)]
    if log_view:
        cmd.append("--log-view")
    if pressure_setup:
        cmd.append("--pressure-setup")
    if ranks > 1:
        cmd = [str(MPIEXEC), "-n", str(ranks)] + cmd
    t = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=worker_env(), capture_output=True, text=True,
                          timeout=WORKER_TIMEOUT_S)
    wall = time.perf_counter() - t
    res = None
    for line in proc.stdout.splitlines():
        if line.startswith(JSON_TAG):
            res = json.loads(line[len(JSON_TAG):])
    if proc.returncode != 0 or res is None:
        sys.stderr.write(proc.stdout[-3000:] + proc.stderr[-3000:])
        raise RuntimeError(f"worker failed (rc {proc.returncode}): {shlex.join(cmd)}")
    res["worker_wall_s"] = wall
    return res, proc.stdout


def steps_for(nx, ny, pfam, vfam, override):
    if override:
        return override
    if (nx, ny) == (2000, 400) and pfam == "amg":
        return SLOW_STEPS_2000
    return STEPS.get((nx, ny), 20)


def key(r):
    return (r["nx"], r["ny"], r["scheme"], r["pressure"], r["velocity"])


def derive(results):
    """Add per-cell cost, growth vs the smallest size, speedups (2 vs 1 rank, vs Octave)."""
    by = {(key(r), r["ranks"]): r for r in results}
    smallest = {}
    for r in results:
        r["ns_per_cell_step"] = r["median_ms"] * 1e6 / r["cells"]
        r["ms_per_cell_step"] = r["median_ms"] / r["cells"]
        k = (r["scheme"], r["pressure"], r["velocity"], r["ranks"])
        if k not in smallest or r["cells"] < smallest[k]["cells"]:
            smallest[k] = r
    for r in results:
        base = smallest[(r["scheme"], r["pressure"], r["velocity"], r["ranks"])]
        r["growth_vs_smallest"] = r["ms_per_cell_step"] / base["ms_per_cell_step"]
        r["growth_base"] = f'{base["nx"]}x{base["ny"]}'
        one = by.get((key(r), 1))
        r["speedup_2v1"] = (one["median_ms"] / r["median_ms"]
                            if r["ranks"] == 2 and one is not None else None)
        octave = OCTAVE_MS.get((r["nx"], r["ny"]))
        r["octave_ms"] = octave
        r["speedup_vs_octave"] = octave / r["median_ms"] if octave else None
    return results


def f(x, fmt="{:.3g}", none="–"):
    return none if x is None else fmt.format(x)


def ms(x):
    if x is None:
        return "–"
    return f"{x:.3f}" if x < 1 else (f"{x:.2f}" if x < 10 else (f"{x:.1f}" if x < 100 else f"{x:.0f}"))


def its_text(r):
    i = r["its_per_solve"]
    if r["pressure"] != "amg" and r["velocity"] != "jacobi":
        return "direct"
    return "/".join(f"{i[k]:.1f}" for k in ("u", "v", "p"))


def step_table(results, scheme):
    rows = [r for r in results if r["scheme"] == scheme]
    if not rows:
        return ""
    out = ["| cells | p solver | u,v solver | ranks | steps | set-up s | **median ms/step** "
           "| IQR ms | advection | velocity solve | pressure solve | correction "
           "| its u/v/p | ns/cell-step | growth | 2 vs 1 rank | vs Octave |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ph = r["phase_ms"]
        out.append(
            f'| {r["nx"]}x{r["ny"]} | {r["pressure"]} | {r["velocity"]} | {r["ranks"]} '
            f'| {r["steps"]} | {r["setup_s"]:.3g} | **{ms(r["median_ms"])}** '
            f'| {ms(r["q25_ms"])}–{ms(r["q75_ms"])} '
            f'| {ms(ph["advection"])} | {ms(ph["velocity solve"])} | {ms(ph["pressure solve"])} '
            f'| {ms(ph["correction"])} | {its_text(r)} | {r["ns_per_cell_step"]:.0f} '
            f'| {r["growth_vs_smallest"]:.2f} | {f(r["speedup_2v1"], "{:.2f}x")} '
            f'| {f(r["speedup_vs_octave"], "{:.1f}x")} |')
    return "\n".join(out)


def pressure_table(results):
    rows = [r for r in results if r["scheme"] == "chorin" and r["velocity"] == "fft"
            and r["pressure"] in PRESSURE_FAMILIES]
    if not rows:
        return ""
    out = ["| cells | ranks | family (PC) | pressure set-up ms | KSPSolve ms per solve "
           "| 'pressure solve' phase ms | CG its | share of step |",
           "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["cells"], r["ranks"],
                                         PRESSURE_FAMILIES.index(r["pressure"]))):
        pc = {"fft": "fast transform, PCPYTHON", "amg": "CG + hypre BoomerAMG"}.get(
            r["pressure"], f'{r["pressure_pc"]}, {r["pressure_factor"]}')
        its = f'{r["its_per_solve"]["p"]:.1f}' if r["pressure"] == "amg" else "–"
        ps = r["pressure_setup_s"]
        out.append(
            f'| {r["nx"]}x{r["ny"]} | {r["ranks"]} | {r["pressure"]} ({pc}) '
            f'| {ms(ps * 1e3) if ps is not None else "–"} | {ms(r["ksp_solve_ms"]["p"])} '
            f'| {ms(r["phase_ms"]["pressure solve"])} | {its} '
            f'| {100 * r["phase_ms"]["pressure solve"] / r["mean_ms"]:.0f}% |')
    return "\n".join(out)


def fastest_table(results):
    groups = {}
    for r in results:
        groups.setdefault((r["scheme"], r["cells"], r["nx"], r["ny"], r["ranks"]), []).append(r)
    out = ["| scheme | cells | ranks | fastest (p, u/v) | median ms | next | next ms |",
           "|---|---|---|---|---|---|---|"]
    for (scheme, _, nx, ny, ranks), rs in sorted(groups.items(), key=lambda kv: (
            kv[0][0] != "chorin", kv[0][1], kv[0][4])):
        rs = sorted(rs, key=lambda r: r["median_ms"])
        nxt = rs[1] if len(rs) > 1 else None
        out.append(f'| {scheme} | {nx}x{ny} | {ranks} | {rs[0]["pressure"]}, {rs[0]["velocity"]} '
                   f'| {ms(rs[0]["median_ms"])} '
                   f'| {(nxt["pressure"] + ", " + nxt["velocity"]) if nxt else "–"} '
                   f'| {ms(nxt["median_ms"]) if nxt else "–"} |')
    return "\n".join(out)


def targets(results):
    def get(nx, ny, ranks, p="fft", v="fft", scheme="chorin"):
        for r in results:
            if (r["nx"], r["ny"], r["ranks"], r["pressure"], r["velocity"], r["scheme"]) == \
                    (nx, ny, ranks, p, v, scheme):
                return r
        return None

    lines = []
    r = get(250, 50, 1)
    if r:
        ok = r["median_ms"] <= 1.0
        lines.append(f'- (a) 250x50, 1 rank, default solvers: median {ms(r["median_ms"])} ms/step '
                     f'(target <= 1.0 ms): **{"met" if ok else "missed"}**.')
    r = get(2000, 400, 1)
    if r:
        ok = r["median_ms"] <= 100.0
        lines.append(f'- (b) 2000x400, 1 rank, default solvers: median {ms(r["median_ms"])} ms/step '
                     f'(target <= 100 ms): **{"met" if ok else "missed"}**.')
    r = get(2000, 400, 2)
    if r and r["speedup_2v1"] is not None:
        ok = r["speedup_2v1"] >= 1.7
        lines.append(f'- (c) 2000x400, default solvers, 2 ranks vs 1: {r["speedup_2v1"]:.2f}x '
                     f'(target >= 1.7x): **{"met" if ok else "missed"}**.')
    growth = [(x["nx"], x["ny"], x["ranks"], x["ns_per_cell_step"], x["growth_vs_smallest"])
              for x in results if (x["scheme"], x["pressure"], x["velocity"]) ==
              ("chorin", "fft", "fft")]
    if len(growth) > 1:
        txt = "; ".join(f"{nx}x{ny} {rk}r {ns:.0f} ns ({g:.2f})" for nx, ny, rk, ns, g in growth)
        one = [g for _, _, rk, _, g in growth if rk == 1]
        worst = max(one) if one else max(g for *_, g in growth)
        ok = worst <= 1.5
        lines.append(f"- (d) cost per cell-step, default solvers (growth vs the smallest size "
                     f"in brackets; 1.00 = linear in cells): {txt}. Largest 1-rank growth "
                     f"{worst:.2f} over a {growth[-1][0] * growth[-1][1] // (growth[0][0] * growth[0][1])}x "
                     f"range of cells (criterion <= 1.5): "
                     f"**{'near-linear' if ok else 'not near-linear'}**.")
    return "\n".join(lines)


def write_csv(results, path):
    cols = ["nx", "ny", "cells", "scheme", "pressure", "velocity", "ranks", "warmup", "steps",
            "setup_s", "pressure_setup_s", "median_ms", "q25_ms", "q75_ms", "min_ms", "max_ms",
            "mean_ms"]
    cols += [f"phase_{p.replace(' ', '_')}_ms" for p in PHASES]
    cols += ["ksp_u_ms", "ksp_v_ms", "ksp_p_ms", "its_u", "its_v", "its_p",
             "ms_per_cell_step", "growth_vs_smallest", "speedup_2v1", "octave_ms",
             "speedup_vs_octave", "umax", "vmax", "worker_wall_s"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in results:
            flat = dict(r)
            for p in PHASES:
                flat[f"phase_{p.replace(' ', '_')}_ms"] = r["phase_ms"][p]
            for k in ("u", "v", "p"):
                flat[f"ksp_{k}_ms"] = r["ksp_solve_ms"][k]
                flat[f"its_{k}"] = r["its_per_solve"][k]
            w.writerow(["" if flat.get(c) is None else
                        (f"{flat[c]:.6g}" if isinstance(flat[c], float) else flat[c])
                        for c in cols])


def sanity(results):
    """Every solver combination must give the same flow (to the solver tolerance)."""
    lines, groups = [], {}
    for r in results:
        groups.setdefault((r["nx"], r["ny"], r["scheme"], r["steps"]), []).append(r)
    worst = 0.0
    for rs in groups.values():
        ref = rs[0]["umax"]
        worst = max(worst, max(abs(r["umax"] - ref) / ref for r in rs))
    lines.append(f"Sanity: max|u| after the timed steps agrees across solver families and rank "
                 f"counts to {worst:.1e} relative (same size, scheme and number of steps).")
    return "\n".join(lines)


REPEAT_BEGIN, REPEAT_END = "<!-- repeat-check begin -->", "<!-- repeat-check end -->"


def markdown(results, info, command, started, total_s, load0, load1, logview_note):
    w = results[0]
    md = [
        "# Fluid step benchmark (flow only, no clot)",
        "",
        f"Generated by `bench/fluid_step.py` on {started}. Command: `{command}` "
        f"(total {total_s / 60:.1f} min).",
        "",
        f"- Machine: {info['cpu']}, {info['cores']} cores ({info['usable_cores']} usable), "
        f"{info['os']}; Python {info['python']}.",
        f"- PETSc {w['petsc']}, petsc4py {w['petsc4py']}, numpy {w['numpy']}, "
        f"scipy {w['scipy']}, {w['mpi']}.",
        f"- Load average before / after: {' '.join(load0)} / {' '.join(load1)}.",
        "- **Figures are medians on a shared 2-core machine** (another developer may be using "
        "a core): read them as ratios, expect a few tens of percent of noise, more on 2 ranks, "
        "which need both cores. Identical reruns minutes apart have differed by up to about "
        "2x, with every phase slower by the same factor (the host, not the code): see "
        "*Repeatability* at the end.",
        "",
        "Problem: thesis channel lx = 5, ly = 1, Re = 346, dt = 1e-3, start-up Poiseuille "
        "inflow (`make_inflow('startup_poiseuille', 346, 1.0)`), upwind 0, iterative rtol "
        f"{w['rtol']:g} (true residual), fluid starting at rest. Each configuration runs in its "
        f"own process: `Stepper` construction (timed as *set-up*), {WARMUP} warm-up steps, then "
        "the timed steps; each step is timed with `time.perf_counter` around `stepper.step()` "
        "after an MPI barrier, and on 2 ranks a step's time is the slower rank's. One thread "
        "per process (OMP/OPENBLAS_NUM_THREADS=1), 2 ranks via `run/mpiexec -n 2`, grid split "
        "along x.",
        "",
        "Columns: *median ms/step* and its inter-quartile range over the timed steps; the "
        "four phases are the mean ms per step of `stepper.timers` (the PETSc log stages of the "
        "same names; mean over ranks); *its u/v/p* = CG iterations per solve (\"direct\" where "
        "all three solves are exact: fft or Cholesky); *ns/cell-step* = median / cells; "
        "*growth* = ns/cell-step relative to the same configuration at the smallest size "
        "(1.00 = cost linear in cells); *2 vs 1 rank* = 1-rank median / 2-rank median; "
        "*vs Octave* = Seibold's MATLAB code under Octave 7.3 (flow step, 1 process: "
        + ", ".join(f"{OCTAVE_MS[s]:g} ms at {s[0]}x{s[1]}" for s in SIZES)
        + ") / this median.",
        "",
        "## Chorin (first order, the thesis scheme)",
        "",
        step_table(results, "chorin"),
        "",
    ]
    t = step_table(results, "ab2cn")
    if t:
        md += ["## AB2/CN (second order, incremental pressure)", "", t, ""]
    md += [
        "## Pressure Poisson solve alone",
        "",
        "Chorin, velocity by fft. *Pressure set-up* = building a second pressure KSP alone "
        "(`make_ksp`: the Cholesky / MUMPS factorisation, BoomerAMG set-up, or the transform "
        "tables); *KSPSolve* = wall time of `ksp.solve` alone per call (slower rank); the "
        "*phase* adds the divergence right-hand side.",
        "",
        pressure_table(results),
        "",
        "## Fastest solver combination per size and rank count",
        "",
        fastest_table(results),
        "",
        "## Targets",
        "",
        targets(results),
        "",
        sanity(results),
        "",
    ]
    if logview_note:
        md += [logview_note, ""]
    md += [REPEAT_BEGIN, REPEAT_END, ""]
    return "\n".join(md)


def repeat_section(results, command, started):
    """Compare a rerun (possibly several repeats per configuration) with the stored CSV."""
    stored = {}
    if CSV_PATH.exists():
        with open(CSV_PATH) as fh:
            for row in csv.DictReader(fh):
                stored[(int(row["nx"]), int(row["ny"]), row["scheme"], row["pressure"],
                        row["velocity"], int(row["ranks"]))] = row
    groups = {}
    for r in results:
        groups.setdefault(key(r) + (r["ranks"],), []).append(r)
    lines = ["## Repeatability", "",
             f"Rerun on {started}: `{command}`. Each rerun is a fresh worker process; the "
             "spread between reruns (minutes apart) is the machine's, not the code's.", "",
             "| configuration | ranks | full run median ms (IQR) | rerun medians ms "
             "| rerun min–max | max/min |", "|---|---|---|---|---|---|"]
    for k, rs in groups.items():
        r = rs[0]
        s = stored.get(k)
        name = f'{r["nx"]}x{r["ny"]} {r["scheme"]} {r["pressure"]}/{r["velocity"]}'
        meds = [x["median_ms"] for x in rs]
        if s:
            old_med = float(s["median_ms"])
            old = f'{ms(old_med)} ({ms(float(s["q25_ms"]))}–{ms(float(s["q75_ms"]))})'
            allm = meds + [old_med]
        else:
            old, allm = "–", meds
        lines.append(f'| {name} | {r["ranks"]} | {old} | {", ".join(ms(m) for m in meds)} '
                     f'| {ms(min(meds))}–{ms(max(meds))} | {max(allm) / min(allm):.2f} '
                     f'(incl. full run) |')
    return "\n".join(lines)


def driver(args):
    sizes = parse_sizes(args.sizes) if args.sizes else (QUICK_SIZES if args.quick else SIZES)
    combos = parse_combos(args.combos) if args.combos else COMBOS
    schemes = tuple(args.schemes.split(","))
    ranks_list = tuple(int(x) for x in args.ranks.split(","))
    ab2cn_sizes = parse_sizes(args.ab2cn_sizes) if args.ab2cn_sizes else AB2CN_SIZES
    command = shlex.join(["python", "bench/fluid_step.py"] + sys.argv[1:])
    started = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    info = machine_info()
    load0 = loadavg()
    t_start = time.perf_counter()

    configs = []
    for nx, ny in sizes:
        for scheme in schemes:
            if scheme != "chorin" and (nx, ny) not in ab2cn_sizes:
                continue
            for pfam, vfam in combos:
                configs.append((nx, ny, scheme, pfam, vfam))
    results = []
    repeats = args.repeats if args.repeat_check else 1
    for cfg in configs:
        nx, ny, scheme, pfam, vfam = cfg
        steps = steps_for(nx, ny, pfam, vfam, args.steps)
        for ranks in [n for _ in range(repeats) for n in ranks_list]:
            pset = (scheme == "chorin" and vfam == "fft" and not args.repeat_check)
            res, _ = run_worker(cfg, steps, ranks, pressure_setup=pset)
            results.append(res)
            print(f"{nx}x{ny} {scheme:6s} p={pfam:6s} uv={vfam:6s} ranks={ranks}: "
                  f"median {res['median_ms']:.3f} ms/step (IQR {res['q25_ms']:.3f}-"
                  f"{res['q75_ms']:.3f}), set-up {res['setup_s']:.3f} s, "
                  f"worker {res['worker_wall_s']:.1f} s", flush=True)
    derive(results)

    if args.repeat_check:
        section = repeat_section(results, command, started)
        print(section)
        if MD_PATH.exists() and not args.no_write:
            text = MD_PATH.read_text()
            if REPEAT_BEGIN in text and REPEAT_END in text:
                head, rest = text.split(REPEAT_BEGIN, 1)
                _, tail = rest.split(REPEAT_END, 1)
                MD_PATH.write_text(head + REPEAT_BEGIN + "\n" + section + "\n" + REPEAT_END + tail)
                print(f"updated the repeatability section of {MD_PATH}")
        return

    logview_note = ""
    if not args.no_logview and not args.no_write:
        cfg = (2000, 400, "chorin", "fft", "fft")
        steps = steps_for(2000, 400, "fft", "fft", args.steps)
        res, out = run_worker(cfg, steps, 1, log_view=True)
        report = "\n".join(l for l in out.splitlines() if not l.startswith(JSON_TAG))
        OUTDIR.mkdir(parents=True, exist_ok=True)
        LOGVIEW_PATH.write_text(
            f"# PETSc -log_view of one 2000x400 chorin run, pressure fft, velocity fft, 1 rank\n"
            f"# {WARMUP} warm-up + {steps} timed steps; median {res['median_ms']:.1f} ms/step "
            f"in this (logged) run; {started}\n"
            f"# command: python bench/fluid_step.py --worker --nx 2000 --ny 400 --pressure fft "
            f"--velocity fft --scheme chorin --steps {steps} --warmup {WARMUP} --log-view\n\n"
            + report + "\n")
        logview_note = (f"PETSc `-log_view` of one 2000x400 default run on 1 rank (with the "
                        f"stages advection, velocity solve, pressure solve, correction): "
                        f"[fluid_step_logview_2000x400.txt](fluid_step_logview_2000x400.txt) "
                        f"(median {res['median_ms']:.1f} ms/step in that run).")
        print(f"wrote {LOGVIEW_PATH}")

    total_s = time.perf_counter() - t_start
    md = markdown(results, info, command, started, total_s, load0, loadavg(), logview_note)
    if args.no_write:
        print(md)
        return
    OUTDIR.mkdir(parents=True, exist_ok=True)
    MD_PATH.write_text(md)
    write_csv(results, CSV_PATH)
    print(f"wrote {MD_PATH} and {CSV_PATH} ({total_s / 60:.1f} min)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worker", action="store_true", help="run one configuration, print JSON")
    ap.add_argument("--nx", type=int, default=250)
    ap.add_argument("--ny", type=int, default=50)
    ap.add_argument("--pressure", default="fft")
    ap.add_argument("--velocity", default="fft")
    ap.add_argument("--scheme", default="chorin")
    ap.add_argument("--steps", type=int, default=None,
                    help="timed steps (driver default: by size, see STEPS)")
    ap.add_argument("--warmup", type=int, default=WARMUP)
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--log-view", action="store_true", help="worker: pass -log_view to PETSc")
    ap.add_argument("--pressure-setup", action="store_true",
                    help="worker: also time building the pressure KSP alone")
    ap.add_argument("--quick", action="store_true", help="only 250x50 and 500x100")
    ap.add_argument("--sizes", help="comma-separated NXxNY list, e.g. 250x50,2000x400")
    ap.add_argument("--combos", help="comma-separated pressure:velocity list, e.g. fft:fft,amg:jacobi")
    ap.add_argument("--schemes", default="chorin,ab2cn")
    ap.add_argument("--ab2cn-sizes", help="sizes that also run ab2cn (default 250x50,2000x400)")
    ap.add_argument("--ranks", default="1,2", help="rank counts, e.g. 1,2")
    ap.add_argument("--no-logview", action="store_true", help="skip the -log_view run")
    ap.add_argument("--no-write", action="store_true", help="print the Markdown, write nothing")
    ap.add_argument("--repeat-check", action="store_true",
                    help="compare with the stored CSV; update only the Repeatability section")
    ap.add_argument("--repeats", type=int, default=1,
                    help="with --repeat-check: reruns of each configuration")
    args = ap.parse_args(argv)
    if args.worker:
        if args.steps is None:
            args.steps = STEPS.get((args.nx, args.ny), 20)
        worker(args)
    else:
        driver(args)


if __name__ == "__main__":
    main()
