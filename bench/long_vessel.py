"""Ten clots along a long vessel (the `long_vessel` scene): a step's time and the
marker work each rank does, on 1, 2 and 4 ranks, against the same clots kept as one
group of markers.

    .venv/bin/python bench/long_vessel.py          # -> docs/benchmarks/long_vessel.md
    .venv/bin/python bench/long_vessel.py --grid 2000x50 --steps 5   # a quick look

Each case is a process of its own (under run/mpiexec -n P): the scene is built, its
first step taken (the groups' N, C and inverses made), ``--warm`` steps run untimed, then
``--steps`` timed ones (the median step; phases as means).  Per rank: the groups of
markers it owns (each clot is its own group: they are 4 channel heights apart) and their
boundary beads, its 'ib marker space' time a step (the dense solve's own arithmetic: N,
C's blocks, the lagged inverse made and applied), the bytes of the marker-space
matrices it holds (C's blocks, N's, the inverses'), and its peak memory (VmHWM).
'one group': the same scene with ``GROUP_GAP`` set to infinity (one N, C and inverse
over all 10 clots' markers, on every rank), for comparison.  The beads after the timed
steps are compared with 1 rank's.  4 ranks on this 2-core machine are oversubscribed:
their times are not a speed-up, their per-rank work and memory are the figure.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

import provenance
from large import fluid_and_marker
from worker import peak_memory, timed_steps

ROOT = Path(__file__).resolve().parents[1]


def _bytes(a):
    """Bytes of a marker-space block (dense, face-kept) or an inverse's parts."""
    if a is None:
        return 0
    if isinstance(a, np.ndarray):
        return a.nbytes
    if isinstance(a, (tuple, list)):
        return sum(_bytes(x) for x in a)
    if hasattr(a, "PS"):
        return a.PS.nbytes + a.JS.data.nbytes + a.JS.indices.nbytes
    return 0


def worker(spec):
    from mpi4py import MPI
    from clot_petsc import scene as sc
    from clot_petsc.ib import implicit
    from clot_petsc.markerspace import BlockDiagonal
    from clot_petsc.simulation import Simulation
    comm = MPI.COMM_WORLD
    if spec["one_group"]:
        implicit.GROUP_GAP = np.inf
    nx, ny = spec["grid"].split("x")
    scene = sc.resolve("long_vessel", [f"domain.nx={nx}", f"domain.ny={ny}",
                                       "output.plots=false"])
    sim = Simulation(scene)
    comm.Barrier()
    t0 = time.perf_counter()
    sim.step()
    comm.Barrier()
    first = time.perf_counter() - t0
    imp = sim.integrator.coupling("clot").marker_solve
    times, its, ph = timed_steps(sim, spec["warm"], spec["steps"], comm)
    # this rank's groups, their markers and the marker-space bytes it holds
    if isinstance(imp.C, BlockDiagonal):
        mine = imp.C.owned()
        groups, markers = len(mine), sum(len(i) // 2 for _, i, _ in mine)
        held = sum(_bytes(C) for _, _, C in mine) + sum(_bytes(B) for _, _, B in imp.N.owned())
    else:
        groups, markers = 1, imp.n
        held = _bytes(imp.C) + _bytes(imp.N)
    held += sum(_bytes(inv._parts) for inv in imp._inverses.values())
    mine = dict(rank=comm.Get_rank(), groups=groups, markers=markers,
                marker_ms=ph.get("ib marker space", 0.0), held_mib=held / 2 ** 20,
                peak_mib=peak_memory() / 2 ** 20)
    per_rank = comm.gather(mine, root=0)
    if comm.Get_rank() == 0:
        fluid, clot = fluid_and_marker(ph)
        np.save(spec["out"], sim.clot.net.X)
        print("RESULT " + json.dumps(dict(
            beads=int(sim.clot.net.n_beads), boundary=int(imp.n), first_step_s=first,
            ms_per_step=float(np.median(times)) * 1e3, its=float(np.mean(its)),
            fluid_ms=fluid, clot_ms=clot, per_rank=per_rank)), flush=True)


def run(spec, P):
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(P), sys.executable, __file__,
           "--worker", json.dumps(spec)]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not line:
        raise SystemExit(f"{P} ranks failed: {p.stderr[-3000:]}")
    return json.loads(line[0][7:])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", default="8000x200")
    ap.add_argument("--ranks", default="1,2,4")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warm", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "long_vessel.md"))
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(json.loads(a.worker))
    tmp = Path(tempfile.mkdtemp())
    rows = []
    cases = [(int(P), False) for P in a.ranks.split(",")] + [(1, True)]
    for P, one in cases:
        spec = dict(grid=a.grid, steps=a.steps, warm=a.warm, one_group=one,
                    out=str(tmp / f"X_{P}_{one}.npy"))
        t = time.perf_counter()
        r = run(spec, P)
        r.update(ranks=P, one_group=one, wall_s=time.perf_counter() - t,
                 X=np.load(spec["out"]))
        rows.append(r)
        print({k: v for k, v in r.items() if k != "X"}, flush=True)
    ref = rows[0]["X"]
    L = ["# Ten clots along a long vessel: marker work per rank", "",
         f"Made by `bench/long_vessel.py --grid {a.grid} --ranks {a.ranks} --steps "
         f"{a.steps} --warm {a.warm}` on {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, "
         f"commit {provenance.commit()}, {provenance.cpu()} (2 cores: 4 ranks are "
         "oversubscribed).  The `long_vessel` scene (ten thesis clots 4 apart in a "
         f"40 x 1 vessel, Re 346, factor 1e5) at {a.grid}, after its first step and "
         f"{a.warm} more; *ms/step*: the median of {a.steps} steps; *fluid* and *clot*: "
         "their phases a step (bench/large.py's split); *difference*: the largest bead "
         "position difference from 1 rank's after the same steps.", "",
         "| groups | ranks | boundary beads | first step s | ms/step | marker projections a step "
         "| fluid ms | clot ms | clot / fluid | difference |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        diff = float(np.abs(r["X"] - ref).max())
        L.append(f"| {'one' if r['one_group'] else 'by clot'} | {r['ranks']} | "
                 f"{r['boundary']} | {r['first_step_s']:.1f} | {r['ms_per_step']:.0f} | "
                 f"{r['its']:.1f} | {r['fluid_ms']:.0f} | {r['clot_ms']:.0f} | "
                 f"{r['clot_ms'] / r['fluid_ms']:.2f} | {diff:.1e} |")
    L += ["", "Per rank: the groups of markers it owns, their boundary beads, its 'ib "
          "marker space' time a step, the marker-space matrices it holds, its peak "
          "memory.", "",
          "| groups | ranks | rank | groups owned | boundary beads owned | marker space ms "
          "| marker-space MiB held | peak MiB |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for q in r["per_rank"]:
            L.append(f"| {'one' if r['one_group'] else 'by clot'} | {r['ranks']} | "
                     f"{q['rank']} | {q['groups']} | {q['markers']} | {q['marker_ms']:.1f} "
                     f"| {q['held_mib']:.1f} | {q['peak_mib']:.0f} |")
    Path(a.out).write_text("\n".join(L) + "\n")
    print("\n".join(L))


if __name__ == "__main__":
    main()
