"""Run under mpiexec -n 2: the projection of a probe on boxes of cells equals the whole
grid's on 2 ranks, with a box across the boundary between them (ghosted values) and
without (owned values only)."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from petsc4py import PETSc  # noqa: E402

from probe_boxes import compare  # noqa: E402


def main():
    world = PETSc.COMM_WORLD
    assert world.getSize() == 2, "run me on 2 ranks"
    worst = compare(world)
    bad = {k: v for k, v in worst.items() if not v < 1e-12}
    if world.getRank() == 0:
        print("probe_boxes_check:", "OK" if not bad else f"FAILED {bad}", worst)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
