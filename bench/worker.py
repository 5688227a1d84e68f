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


def run_worker(script, spec, cwd, python=None):
    """The result dict of ``script --worker json(spec)`` run in ``cwd`` (by the Python
    ``python``: this one's by default)."""
    p = subprocess.run([python or sys.executable, str(script), "--worker", json.dumps(spec)],
                       capture_output=True, text=True, cwd=cwd)
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not line:
        return dict(error=(p.stderr.strip().splitlines() or ["?"])[-1])
    return json.loads(line[0][7:])
