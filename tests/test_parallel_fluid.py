"""The same flow on 1 and on 2 ranks (mpiexec -n 2)."""
import pytest

from conftest import ROOT, run_mpi


@pytest.mark.mpi
def test_two_ranks_equal_one_rank_all_solvers():
    proc = run_mpi([ROOT / "tests" / "mpi" / "fluid_ranks_check.py"], n=2, timeout=300)
    assert "OK" in proc.stdout
