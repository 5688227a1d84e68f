"""Run one benchmark case in its own process and read its result.

A case's worker prints one line ``RESULT {json}`` on stdout; :func:`run_worker` starts
``script --worker SPEC`` (the spec as JSON) and returns the parsed result, or a dict
with the last line of the worker's stderr as ``error`` where it failed.  Each case in its
own process keeps one case's memory and PETSc state out of the next one's timing.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time


def run_worker(script, spec, cwd, python=None):
    """The result dict of ``script --worker json(spec)`` run in ``cwd`` (by the Python
    ``python``: this one's by default)."""
    p = subprocess.run([python or sys.executable, str(script), "--worker", json.dumps(spec)],
                       capture_output=True, text=True, cwd=cwd)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not line:
        return dict(error=(p.stderr.strip().splitlines() or ["?"])[-1])
    return json.loads(line[0][7:])


def peak_memory():
    """This process's peak resident memory in bytes (VmHWM of /proc/self/status)."""
    for ln in open("/proc/self/status"):
        if ln.startswith("VmHWM"):
            return int(ln.split()[1]) * 1024
    return 0


def timed_steps(sim, warm, steps, comm):
    """Run ``warm`` steps of a simulation untimed, then ``steps`` timed ones (each ended
    by a barrier of ``comm``); (step times s, the marker solve's iterations a step,
    phases ms a step: the stepper's, the integrator's and the marker solve's)."""
    imp = sim.integrator.coupling("clot").marker_solve
    for _ in range(warm):
        sim.step()
    for timers in (sim.stepper.timers, sim.integrator.timers, imp.timers):
        timers.clear()
    times, its = [], []
    for _ in range(steps):
        t = time.perf_counter()
        sim.step()
        comm.Barrier()
        times.append(time.perf_counter() - t)
        its.append(imp.iterations)
    ph = {k: v / steps * 1e3 for k, v in {**sim.stepper.timers, **sim.integrator.timers,
                                           **imp.timers}.items()}
    return times, its, ph
