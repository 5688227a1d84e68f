"""The command line with a fault injected: ``python tests/fault_run.py RANK:STEP ARGS...``.

Runs ``python -m clot_petsc ARGS...`` in this process after registering (through
:func:`clot_petsc.schedule.register`) a callback that raises RuntimeError("injected fault
on rank RANK at step STEP") after step STEP on rank RANK of a run's communicator alone,
in every run the command makes (a sweep's cases included).  Tests check with it that an
error on one rank ends the whole MPI job instead of leaving the other ranks waiting.
"""
import sys

from clot_petsc import schedule
from clot_petsc.cli import main


class Fault:
    """Raise after step ``step`` on rank ``rank``; nothing on the other ranks and steps.

    Parameters
    ----------
    rank : int
        The failing rank of the run's communicator (a sweep group's ranks count from 0).
    step : int
        The step to fail after.
    at_rank : int
        This process's rank in the run's communicator.
    """

    def __init__(self, rank, step, at_rank):
        self.rank, self.step, self.at_rank = rank, step, at_rank

    def __call__(self, n):
        if self.at_rank == self.rank and n == self.step:
            raise RuntimeError(f"injected fault on rank {self.rank} at step {n}")


def install(spec):
    """Register the fault ``'RANK:STEP'`` for every later run of this process.

    Parameters
    ----------
    spec : str

    Returns
    -------
    callable
        The registered factory (for :func:`clot_petsc.schedule.unregister`).
    """
    rank, step = (int(x) for x in spec.split(":"))
    return schedule.register(lambda sim, out, first, steps: Fault(rank, step, sim.grid.rank))


if __name__ == "__main__":
    if len(sys.argv) < 2 or ":" not in sys.argv[1]:
        sys.exit("usage: python tests/fault_run.py RANK:STEP [clot_petsc arguments ...]")
    install(sys.argv[1])
    sys.exit(main(sys.argv[2:]))
