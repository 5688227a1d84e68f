"""Spreading, interpolation and the implicit coupling's marker sums on 2 ranks agree with
1 rank (child jobs under mpiexec)."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _check_on_two_ranks(script):
    """Run tests/mpi/SCRIPT on 2 ranks; fail with its output unless it says OK."""
    if shutil.which("mpiexec") is None:
        pytest.skip("no mpiexec on PATH")
    cmd = [os.path.join("run", "mpiexec"), "-n", "2", sys.executable,
           os.path.join("tests", "mpi", script)]
    # An explicit env: with env=None the child inherits the C environment, where this
    # process's own MPI_Init (petsc4py imported by other tests) has put singleton
    # OMPI_/PMIX_ variables that make the child mpiexec fail silently; os.environ is the
    # snapshot taken at start-up, without them (user OMPI_MCA_* settings are kept).
    env = dict(os.environ)
    try:
        res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                             timeout=120)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"{script} hung (a rank stuck in a collective?): {exc}")
    assert res.returncode == 0, f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    assert f"{script[:-3]}: OK" in res.stdout


@pytest.mark.mpi
def test_transfer_two_ranks_match_one_rank():
    _check_on_two_ranks("ib_transfer_check.py")


@pytest.mark.mpi
def test_implicit_marker_sums_broadcast_or_summed_as_on_one_rank():
    _check_on_two_ranks("marker_sum_check.py")


@pytest.mark.mpi
def test_mobility_tables_shared_by_two_ranks_give_one_ranks_N():
    _check_on_two_ranks("mobility_ranks_check.py")


@pytest.mark.mpi
def test_probe_projection_on_boxes_two_ranks_is_the_grids():
    _check_on_two_ranks("probe_boxes_check.py")
