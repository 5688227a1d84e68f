"""Spreading and interpolation on 2 ranks agree with 1 rank (child job under mpiexec)."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.mpi
def test_transfer_two_ranks_match_one_rank():
    if shutil.which("mpiexec") is None:
        pytest.skip("no mpiexec on PATH")
    cmd = [os.path.join("run", "mpiexec"), "-n", "2", sys.executable,
           os.path.join("tests", "mpi", "ib_transfer_check.py")]
    # An explicit env: with env=None the child inherits the C environment, where this
    # process's own MPI_Init (petsc4py imported by other tests) has put singleton
    # OMPI_/PMIX_ variables that make the child mpiexec fail silently; os.environ is the
    # snapshot taken at start-up, without them (user OMPI_MCA_* settings are kept).
    env = dict(os.environ)
    try:
        res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                             timeout=120)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"ib_transfer_check.py hung (a rank stuck in a collective?): {exc}")
    assert res.returncode == 0, f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    assert "ib_transfer_check: OK" in res.stdout
