"""Time one solve of each operator (u, v, p) per solver family on 1 rank.

The operators are the stepper's for the default scene (channel 5 x 1, Re 346, dt 1e-3,
Chorin): u and v are I - dt/Re Lap, p is -Lap with p~ = 0 at the outflow.  Each solve
starts from a zero guess on the same seeded random right-hand side; the time is the
median of a few solves after set-up (KSP built and set up, factorisations done), and
the set-up is timed once.  Iterative families run to rtol 1e-10 on the true residual.

Writes ``docs/benchmarks/solvers.md``.

    .venv/bin/python bench/solvers.py [--sizes 250x50,500x100,1000x200]
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from clot_petsc.fluid import operators as ops
from clot_petsc.fluid.solvers import FAMILIES, make_ksp
from clot_petsc.grid import MACGrid

ROOT = Path(__file__).resolve().parents[1]
LX, LY, RE, DT, RTOL = 5.0, 1.0, 346.0, 1e-3, 1e-10
FIELDS = ("u", "v", "p")


def operators(g):
    nu_dt = DT / RE
    return {"u": (ops.laplacian_u(g, 1.0, -nu_dt, weighted=True), "velocity_"),
            "v": (ops.laplacian_v(g, 1.0, -nu_dt, dummy_diag=1.0), "velocity_"),
            "p": (ops.neg_laplacian_p(g), "pressure_")}


def time_family(g, op, prefix, family, b):
    A = ops.assemble(g, op)
    t0 = time.perf_counter()
    ksp = make_ksp(g, A, op, prefix, family, rtol=RTOL)
    x = g.create_vec()
    ksp.solve(b, x)  # first solve: numeric factorisation / hypre set-up happen here
    setup = time.perf_counter() - t0
    times = []
    # a few solves; fewer when one is slow, so that the whole run stays short
    while len(times) < (5 if setup < 0.3 else 3):
        x.set(0.0)
        t0 = time.perf_counter()
        ksp.solve(b, x)
        times.append(time.perf_counter() - t0)
    r = b.duplicate()
    A.mult(x, r)
    r.axpy(-1.0, b)
    res = r.norm() / b.norm()
    its = ksp.getIterationNumber()
    if ksp.getConvergedReason() < 0:
        raise RuntimeError(f"{family} {prefix} solve diverged ({ksp.getConvergedReason()})")
    for obj in (ksp, A, x, r):
        obj.destroy()
    return dict(ms=1e3 * float(np.median(times)), setup_ms=1e3 * setup, its=its, res=res)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="bench/solvers.py")
    ap.add_argument("--sizes", default="250x50,500x100,1000x200")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "solvers.md"))
    a = ap.parse_args(argv)
    sizes = [tuple(int(n) for n in s.split("x")) for s in a.sizes.split(",")]
    results = {}
    t_all = time.perf_counter()
    for nx, ny in sizes:
        g = MACGrid(LX, LY, nx, ny, comm=PETSc.COMM_SELF)
        rng = np.random.default_rng(0)
        for field, (op, prefix) in operators(g).items():
            b = g.create_vec()
            g.owned_array(b)[...] = rng.standard_normal(g.owned.shape)
            if field == "v":
                g.zero_dummy_v(b)
            g.modified(b)
            for family in FAMILIES:
                r = time_family(g, op, prefix, family, b)
                results[(nx, ny, field, family)] = r
                print(f"{nx}x{ny} {field} {family:7s} {r['ms']:9.3f} ms  set-up "
                      f"{r['setup_ms']:9.1f} ms  its {r['its']:4d}  res {r['res']:.1e}",
                      flush=True)
    write(a.out, sizes, results, time.perf_counter() - t_all, argv)


def write(path, sizes, results, wall, argv):
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cmd = " ".join(["    .venv/bin/python bench/solvers.py"] + list(argv or sys.argv[1:]))
    heads = [f"{nx}x{ny}" for nx, ny in sizes]
    lines = [
        "# One solve per operator and solver family (1 rank)", "",
        f"Made on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC on {platform.node()} "
        f"({cpu}, {PETSc.COMM_WORLD.getSize()} rank; PETSc "
        f"{'.'.join(map(str, PETSc.Sys.getVersion()))}) by", "", cmd, "",
        f"in {wall:.0f} s.  The machine has 2 cores shared with other work: timings are "
        "noisy (a repeat can differ by 20-30 %); compare ratios, not the last digit.", "",
        f"Operators of the default scene (channel {LX:g} x {LY:g}, Re {RE:g}, dt {DT:g}, "
        "Chorin): u and v are I - dt/Re Lap (u with the 1/2-weighted outflow row, v with "
        "its dummy top row), p is -Lap with p~ = 0 at the outflow.  Seeded random "
        "right-hand side, zero first guess; median of 5 solves (3 where the first took "
        f"over 0.3 s) after set-up.  Iterative families: CG to rtol {RTOL:g} on the "
        "true residual.", "",
        "## Milliseconds per solve (CG iterations in brackets)", "",
        "| family | operator | " + " | ".join(heads) + " |",
        "|---|---|" + "---|" * len(sizes)]
    for family in FAMILIES:
        for field in FIELDS:
            cells = []
            for nx, ny in sizes:
                r = results[(nx, ny, field, family)]
                its = f" ({r['its']})" if family not in ("fft", "direct") else ""
                cells.append(f"{r['ms']:.3g}{its}")
            lines.append(f"| {family} | {field} | " + " | ".join(cells) + " |")
    lines += ["", "## Set-up, milliseconds (KSP set-up and the first solve)", "",
              "| family | operator | " + " | ".join(heads) + " |",
              "|---|---|" + "---|" * len(sizes)]
    for family in FAMILIES:
        for field in FIELDS:
            cells = [f"{results[(nx, ny, field, family)]['setup_ms']:.3g}" for nx, ny in sizes]
            lines.append(f"| {family} | {field} | " + " | ".join(cells) + " |")
    worst = max(r["res"] for r in results.values())
    lines += ["", f"Largest relative true residual of any solve: {worst:.1e}.", ""]
    ratio = []
    for nx, ny in sizes:
        p = {f: results[(nx, ny, "p", f)]["ms"] for f in FAMILIES}
        ratio.append(f"{nx}x{ny}: pfmg / amg {p['pfmg'] / p['amg']:.2f}, "
                     f"pfmg / fft {p['pfmg'] / p['fft']:.0f}")
    lines += ["Pressure solve ratios: " + "; ".join(ratio) + ".", ""]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text("\n".join(lines) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
