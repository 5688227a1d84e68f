"""The detachment map: sweep Re x stiffness factor x interior seed, then copy the map.

Runs ``sweep`` on ``--ranks`` ranks split into ``--groups`` groups (each group runs one
case at a time) into ``--out``, then copies ``detachment.md``, ``detachment.csv`` and
``detachment_map.png`` (and the per-run ``sweep.csv`` as ``detachment_runs.csv``) into
``docs/benchmarks/`` (the Markdown file with the command, the
date and the wall time on top).  The default is the thesis case Re 346 / factor 1e5 with
the factor lowered into the range where the clot can break within 10,000 steps:

    .venv/bin/python bench/detachment_map.py                 # 4 x 4 x 3 = 48 runs
    .venv/bin/python bench/detachment_map.py --amplitudes 0,0.5   # x pulsatile amplitude
    .venv/bin/python bench/detachment_map.py --smoke         # 2 x 2 x 1 runs of 20 steps

A killed map resubmitted (the same command) reruns no finished case.  ``--smoke`` checks
the pipeline in about a minute and copies nothing unless ``--docs`` is given.
"""
from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="thesis_re346_f1e5")
    ap.add_argument("--re", default="100,200,346,444", help="flow.Re values")
    ap.add_argument("--factors", default="1,10,100,1000", help="clot.stiffness_factor values")
    ap.add_argument("--seeds", default="0,1,2", help="clot.seed values (interior beads)")
    ap.add_argument("--amplitudes", default=None,
                    help="flow.pulse_amplitude values (pulsatile inflow); default: none")
    ap.add_argument("--steps", type=int, default=10000, help="time.steps of every run")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--groups", type=int, default=2)
    ap.add_argument("--out", default=None, help="sweep folder (default results/detachment_map)")
    ap.add_argument("--docs", default=None,
                    help="where the map is copied (default docs/benchmarks; none for --smoke)")
    ap.add_argument("--smoke", action="store_true",
                    help="2 x 2 x 1 cases of 20 steps into /tmp, to check the pipeline")
    ap.add_argument("extra", nargs="*", help="more scene overrides key=value")
    a = ap.parse_args(argv)
    if a.smoke:
        a.re, a.factors, a.seeds, a.steps = "100,346", "1,1000", "0", 20
        out = Path(a.out or "/tmp/clot_petsc_detachment_smoke")
        docs = Path(a.docs) if a.docs else None
    else:
        out = Path(a.out or ROOT / "results" / "detachment_map")
        docs = Path(a.docs or ROOT / "docs" / "benchmarks")
    vary = [f"flow.Re={a.re}", f"clot.stiffness_factor={a.factors}", f"clot.seed={a.seeds}"]
    overrides = [f"time.steps={a.steps}", "output.progress=1000"] + list(a.extra)
    if a.amplitudes:
        vary.append(f"flow.pulse_amplitude={a.amplitudes}")
        overrides.append("flow.inflow=pulsatile")
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(a.ranks), sys.executable, "-m",
           "clot_petsc", "sweep", a.scene] + sum((["--vary", v] for v in vary), []) \
        + ["--groups", str(a.groups), "--out", str(out)] + overrides
    shown = shlex.join(["run/mpiexec"] + cmd[1:3] + [".venv/bin/python"] + cmd[4:])
    print(shown, flush=True)
    kept = sum(1 for s in out.glob("*/summary.json")
               if not json.loads(s.read_text()).get("interrupted"))
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        print(f"detachment_map: the sweep exited with {p.returncode}; rerun the same command "
              "to continue it", file=sys.stderr)
        return p.returncode
    if not (out / "detachment.md").exists():
        print("detachment_map: the sweep wrote no detachment.md", file=sys.stderr)
        return 1
    if docs is not None:
        docs.mkdir(parents=True, exist_ok=True)
        for name in ("detachment.csv", "detachment_map.png"):
            shutil.copy(out / name, docs / name)
        shutil.copy(out / "sweep.csv", docs / "detachment_runs.csv")  # one row per run
        stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        earlier = (f"; {kept} cases had finished in an earlier run of the sweep and were "
                   "kept" if kept else "")
        head = (f"Made by `bench/detachment_map.py` on {stamp} ({a.ranks} ranks in "
                f"{a.groups} groups, {wall / 60:.1f} min of wall time{earlier}):\n\n"
                f"    {shown}\n\n![detachment map](detachment_map.png)\n\n")
        text = (out / "detachment.md").read_text()
        title, _, rest = text.partition("\n\n")
        (docs / "detachment.md").write_text(f"{title}\n\n{head}{rest}")
        print(f"detachment_map: copied detachment.md, detachment.csv, detachment_map.png "
              f"into {docs}/")
    print(f"detachment_map: {wall:.0f} s; results in {out}/")
    print(shown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
