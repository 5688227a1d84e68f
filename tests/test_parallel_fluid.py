"""The same flow on 1 and on 2 ranks (mpiexec -n 2)."""
import pytest

from conftest import ROOT, run_mpi


@pytest.mark.mpi
def test_two_ranks_equal_one_rank_all_solvers():
    proc = run_mpi([ROOT / "tests" / "mpi" / "fluid_ranks_check.py"], n=2, timeout=300)
    assert "OK" in proc.stdout


@pytest.mark.mpi
@pytest.mark.parametrize("n", [2, 3])
def test_fast_solver_parallel_paths_equal_one_rank(n):
    """The partition (spike) and transpose paths of the fast solver: exact solves (residual
    1e-11) equal to the one-rank solve, on 2 ranks and on 3 (a middle rank)."""
    proc = run_mpi([ROOT / "tests" / "mpi" / "fastsolve_ranks_check.py"], n=n, timeout=300)
    assert "OK" in proc.stdout, proc.stdout
