"""The frame of the 2-rank check scripts in tests/mpi (run under ``mpiexec -n 2``).

:func:`run` calls the script's checks on every rank, sums their failures over the ranks,
prints ``NAME: OK`` (or the count) on rank 0 and exits 0 or 1; an exception on any rank
aborts the whole job (the other rank would otherwise wait in a collective for ever).
"""
import sys
import traceback

from mpi4py import MPI


def run(name, checks):
    """Run ``checks(comm, log)`` (returns its failure count) as the script ``name``."""
    comm = MPI.COMM_WORLD
    if comm.Get_size() != 2:
        print(f"{name}.py needs exactly 2 ranks", file=sys.stderr)
        sys.exit(2)
    rank = comm.Get_rank()
    try:
        def log(msg):
            print(f"[rank {rank}] {msg}", file=sys.stderr, flush=True)

        total = comm.allreduce(checks(comm, log), op=MPI.SUM)
        if rank == 0:
            print(f"{name}: " + ("OK" if total == 0 else f"{total} failures"))
    except Exception:  # one rank failing alone would leave the other waiting
        traceback.print_exc()
        sys.stderr.flush()
        comm.Abort(3)
    sys.exit(0 if total == 0 else 1)
