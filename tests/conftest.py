"""Shared helpers: running a script under mpiexec with the project's launcher."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_mpi(args, n=2, timeout=300, cwd=None, check=True):
    """Run ``python ARGS`` on ``n`` ranks through run/mpiexec; return CompletedProcess."""
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(n), sys.executable] + [str(a) for a in args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          cwd=cwd or ROOT, env=dict(os.environ))
    if check and proc.returncode != 0:
        raise AssertionError(f"mpiexec failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_cli(args, n=None, timeout=300, cwd=None):
    """Run ``python -m clot_petsc ARGS`` serially (n=None) or on n ranks."""
    if n is None:
        return subprocess.run([sys.executable, "-m", "clot_petsc"] + [str(a) for a in args],
                              capture_output=True, text=True, timeout=timeout, cwd=cwd or ROOT)
    return run_mpi(["-m", "clot_petsc"] + list(args), n=n, timeout=timeout, cwd=cwd, check=False)


@pytest.fixture
def mpi():
    return run_mpi
