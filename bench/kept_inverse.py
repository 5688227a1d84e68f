"""A clot breaking up: the dense marker solve's inverse kept across snapped bonds, or made anew.

    .venv/bin/python bench/kept_inverse.py          # -> docs/benchmarks/kept_inverse.md

The 400-bead interior of the network study (``bench/snap_convergence.py``'s case
``500x100|ms=0.5|k=1|nb=400``: 400 boundary beads, one marker per edge, 500 x 100) is run
with the defaults to step ``--start`` (6000: by then its bonds snap in most steps and
interior beads join the boundary, some 2000 boundary beads in all), and its checkpoint is
kept in ``--cache`` (made once; ``--checkpoint FILE`` takes one made already).  From it,
``--steps`` steps are run with the lagged inverse kept across new stiffnesses and marker
sets (the default) and with ``ImplicitForce.lag_stiffness`` off (the inverse made anew at
each: the behaviour before), each in a process of its own, alternately, ``--repeats``
times.  Reported: ms a step (the median over repeats of each run's mean), the steps that
brought a new stiffness, projections a step, the inverses made (rebuilds), the 'ib marker
space' time a step, and the largest difference of the beads' positions between the two
settings after the steps, in grid cells (the solve's tolerance, not the setting, decides
the answer).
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

ROOT = Path(__file__).resolve().parents[1]
KEY = "500x100|ms=0.5|k=1|nb=400|dt=0.001|chorin|ranks=1"


def _simulation():
    import snap_convergence as snap   # (beside this script)
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    c = snap.parse_key(KEY)
    return Simulation(sc.resolve(snap.SCENE, snap._overrides(c) + ["output.plots=false"]))


def make_checkpoint(folder, start):
    """Run the case to step ``start`` with the defaults; its checkpoint in ``folder``."""
    sim = _simulation()
    while len(sim.clot.history) < start:
        sim.step()
    folder.mkdir(parents=True, exist_ok=True)
    sim.save_checkpoint(folder)
    return folder / "checkpoint.h5"


def worker(spec):
    sim = _simulation()
    sim.restore(spec["checkpoint"])
    ms = sim.integrator.coupling("clot").marker_solve
    ms.lag_stiffness = spec["lag"]
    model = sim.clot
    r0, before = ms.rebuilds, dict(sim.integrator.phase_timers())
    projections = new_K = 0
    t0 = time.perf_counter()
    for _ in range(spec["steps"]):
        K = ms._K_at
        sim.step()
        projections += ms.iterations
        new_K += ms._K_at is not K
    wall = time.perf_counter() - t0
    after = sim.integrator.phase_timers()
    n = spec["steps"]
    np.save(spec["beads"], model.net.X)
    return dict(ms=1e3 * wall / n, projections=projections / n, new_K=new_K,
                rebuilds=ms.rebuilds - r0, markers=int(ms.n),
                marker_space_ms=1e3 * (after.get("ib marker space", 0.0)
                                       - before.get("ib marker space", 0.0)) / n,
                step=len(model.history), hx=float(sim.grid.hx))


def run_worker(spec):
    p = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)],
                       capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        raise SystemExit(f"worker failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=int, default=6000, help="step the timed steps start at")
    ap.add_argument("--steps", type=int, default=60, help="timed steps per run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--cache", type=Path, default=ROOT / "bench" / ".kept_inverse",
                    help="folder of the checkpoint made at --start")
    ap.add_argument("--checkpoint", type=Path, help="a checkpoint of the case made already")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks" / "kept_inverse.md")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(json.loads(a.worker))))
        return
    ck = a.checkpoint
    if ck is None:
        ck = a.cache / "checkpoint.h5"
        if not ck.exists():
            print(f"running the case to step {a.start} (once) ...", flush=True)
            make_checkpoint(a.cache, a.start)
    rows = {True: [], False: []}
    beads = {lag: a.cache / f"beads_{int(lag)}.npy" for lag in rows}
    a.cache.mkdir(parents=True, exist_ok=True)
    for rep in range(a.repeats):
        for lag in (True, False):
            r = run_worker(dict(checkpoint=str(ck), lag=lag, steps=a.steps,
                                beads=str(beads[lag])))
            rows[lag].append(r)
            print(f"repeat {rep}: kept={lag}: {r}", flush=True)
    hx = rows[True][0]["hx"]
    diff = float(np.abs(np.load(beads[True]) - np.load(beads[False])).max()) / hx

    def med(lag, k):
        return float(np.median([r[k] for r in rows[lag]]))
    start = rows[True][0]["step"] - a.steps
    lines = [
        "# The lagged inverse kept across snapped bonds: a clot breaking up",
        "",
        f"Made by `bench/kept_inverse.py --start {a.start} --steps {a.steps} --repeats "
        f"{a.repeats}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, commit "
        f"{provenance.commit()}, {provenance.cpu()}, 1 rank (a shared 2-core machine: "
        "times are indicative).",
        "",
        f"The network study's 400-bead interior at 500 x 100 (one marker per edge), steps "
        f"{start + 1} to {start + a.steps} from a checkpoint of step {start}: its bonds "
        f"snap in most steps and beads join its boundary ({rows[True][0]['markers']} "
        "boundary beads at the end).  'kept': the default (the dense solve's inverse kept "
        "across a new stiffness and marker set, rebuilt by the solve's accuracy test); "
        "'made anew': `ImplicitForce.lag_stiffness = False` (made for each new stiffness "
        "or set).  Medians over the repeats of each run's means.",
        "",
        "| inverse | ms / step | steps with a new stiffness | projections / step | "
        "inverses made | ib marker space ms / step |",
        "|---|---|---|---|---|---|",
    ]
    for lag, name in ((True, "kept"), (False, "made anew")):
        lines.append(f"| {name} | {med(lag, 'ms'):.0f} | {med(lag, 'new_K'):.0f} | "
                     f"{med(lag, 'projections'):.2f} | {med(lag, 'rebuilds'):.0f} | "
                     f"{med(lag, 'marker_space_ms'):.0f} |")
    lines += ["", f"Speed-up {med(False, 'ms') / med(True, 'ms'):.1f}x; the beads after the "
              f"steps differ by {diff:.1e} cells between the two (the marker solve's "
              "tolerance).", ""]
    a.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
