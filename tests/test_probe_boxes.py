"""A probe's projection made on boxes of cells around the markers (its divergence and
its pressure's gradient there, one gradient of the combined pressure for the flow) is
the whole grid's projection, near every boundary (1 rank; 2 ranks in
tests/mpi/probe_boxes_check.py, run by tests/test_ib_parallel.py)."""
import pytest
from petsc4py import PETSc

from probe_boxes import CASES, compare


@pytest.fixture(scope="module")
def worst():
    return compare(PETSc.COMM_SELF)


@pytest.mark.parametrize("case", list(CASES))
def test_box_projection_is_the_grids(worst, case):
    assert worst[case] < 1e-12, worst
