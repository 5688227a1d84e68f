"""The interior equilibrium's cost per time step: factorisation and Jacobian reuse.

The SNES of clot_petsc.clot.equilibrium on its own (no fluid), on the thesis clot and on
the 7.5k-bead clot of bench/scaling.py (2000x400 spacing, 13,200 unknowns).  Each step
the boundary beads move by a shear that varies in time (not linear in time, so the
extrapolated first guess is not exact), then the interior is brought to equilibrium;
STEPS steps after WARM untimed ones.  Per configuration: mean and median ms per solve,
Newton iterations per solve, Jacobian factorisations, and PETSc's times for one
factorisation and one triangular solve (from the log).

    .venv/bin/python bench/equilibrium.py      # -> docs/benchmarks/equilibrium.md
"""
from __future__ import annotations

import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
WARM, STEPS = 5, 60

#: (label, PETSc options, jacobian lag)
_MUMPS = {"clot_pc_factor_mat_solver_type": "mumps"}
CONFIGS_LARGE = [
    ("MUMPS LU, lag 10", {"clot_pc_type": "lu", **_MUMPS}, 10),
    ("MUMPS LDL^T, lag 10", _MUMPS, 10),
    ("MUMPS LDL^T, lag 30", _MUMPS, 30),
    ("CHOLMOD Cholesky, lag 30 (default)", {}, 30),
    ("CHOLMOD Cholesky, lag 1 (full Newton)", {}, 1),
]
CONFIGS_SMALL = [
    ("PETSc LU, lag 1 (full Newton)", {}, 1),
    ("PETSc LU, lag 10", {}, 10),
    ("PETSc LU, lag 30 (default)", {}, 30),
]


def network(overrides):
    from clot_petsc import scene as sc
    from clot_petsc.clot.build import build_network
    from clot_petsc.units import Scales
    s = sc.resolve("thesis_re346_f1e5", overrides)
    u = s["units"]
    scales = Scales.from_reynolds(s["flow"]["Re"], rho=u["rho"], mu=u["mu"], D=u["D"],
                                  Q=u["Q"], kappa=u["kappa"], eta=u["eta"])
    f = s["clot"]["stiffness_factor"]
    return (build_network(s["clot"]), scales.kappa_star(f), scales.eta_star(f),
            s["time"]["dt"])


def event_time(name):
    from petsc4py import PETSc
    info = PETSc.Log.Event(name).getPerfInfo()
    return info["time"], info["count"]


def run(overrides, opts, lag):
    from petsc4py import PETSc
    from clot_petsc.clot.bonds import BondLaw
    from clot_petsc.clot.equilibrium import Equilibrium
    from clot_petsc.clot.network import BOUNDARY
    net, kappa, eta, dt = network(overrides)
    law = BondLaw(net, kappa, eta, dt)
    o = PETSc.Options()
    for k, v in opts.items():
        o[k] = v
    eq = Equilibrium(law, lag=lag)
    mv = np.flatnonzero(net.kind == BOUNDARY)
    y0 = net.X[mv, 1].copy()
    before = {e: event_time(e) for e in ("MatLUFactorNum", "MatCholFctrNum", "MatSolve")}
    times, its = [], []
    for n in range(WARM + STEPS):
        if n == WARM:
            before = {e: event_time(e) for e in before}
        lprev = law.lengths()
        net.X[mv, 0] += 5e-4 * y0 * (1.0 + 0.5 * np.sin(0.3 * n))
        t = time.perf_counter()
        eq.solve(lprev, step=n)
        if n >= WARM:
            times.append(time.perf_counter() - t)
            its.append(eq.iterations)
    d = {e: tuple(a - b for a, b in zip(event_time(e), before[e])) for e in before}
    fac_t = d["MatLUFactorNum"][0] + d["MatCholFctrNum"][0]
    fac_n = d["MatLUFactorNum"][1] + d["MatCholFctrNum"][1]
    for k in opts:
        del o[k]
    pc = eq.snes.getKSP().getPC()
    row = dict(unknowns=eq.N, factor=f"{pc.getFactorSolverType()} {pc.getType()}",
               mean_ms=1e3 * np.mean(times), median_ms=1e3 * np.median(times),
               its=float(np.mean(its)), factorisations=int(fac_n),
               factor_ms=1e3 * fac_t / max(fac_n, 1),
               solve_ms=1e3 * d["MatSolve"][0] / max(d["MatSolve"][1], 1))
    eq.destroy()
    return row


def main():
    from petsc4py import PETSc
    PETSc.Log.begin()
    from scaling import overrides
    cases = [("thesis clot (250x50 spacing)", [], CONFIGS_SMALL),
             ("7.5k-bead clot (2000x400 spacing)", overrides(2000, 400), CONFIGS_LARGE)]
    L = ["# The interior equilibrium: factorisation and Jacobian reuse", "",
         f"Made by `bench/equilibrium.py` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC "
         "(2-core Xeon VM, PETSc 3.18, reference BLAS; timings drift up to 2x between "
         f"minutes).  SNES alone, no fluid: the boundary beads are sheared each step by a "
         f"time-varying amount, the interior solved to the default tolerance; {STEPS} steps "
         f"after {WARM}.  *factor ms* and *solve ms*: PETSc's log, per numeric "
         "factorisation and per triangular solve.", "",
         "| clot | configuration | unknowns | factor | mean ms/step | median ms/step | "
         "Newton its/step | factorisations | factor ms | solve ms |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for name, ov, configs in cases:
        for label, opts, lag in configs:
            r = run(ov, opts, lag)
            L.append(f"| {name} | {label} | {r['unknowns']} | {r['factor']} | "
                     f"{r['mean_ms']:.3g} | {r['median_ms']:.3g} | {r['its']:.2f} | "
                     f"{r['factorisations']} | {r['factor_ms']:.3g} | {r['solve_ms']:.3g} |")
            print(L[-1], flush=True)
    L += ["", "Reading: the Jacobian of the residual -F is symmetric, and positive definite "
          "at a stable equilibrium, so large interiors are factorised by CHOLMOD's "
          "supernodal Cholesky (the default; MUMPS's symmetric-indefinite LDL^T, not its LU, "
          "takes over for good once a Jacobian is not "
          "positive definite).  Reusing a factorisation for 30 Newton iterations instead of "
          "10 costs about one more chord iteration every few steps and saves two thirds of "
          "the factorisations.  The thesis clot is too small for any of this to matter "
          "much (its solves are dominated by per-call overhead)."]
    out = ROOT / "docs" / "benchmarks" / "equilibrium.md"
    out.write_text("\n".join(L) + "\n")
    print("wrote", out)


if __name__ == "__main__":
    main()
