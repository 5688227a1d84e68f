"""Rank-aware console output: rank 0 speaks, the others stay quiet unless warning.

Configured by the command line (never at import): ``--quiet`` silences progress lines.
"""
from __future__ import annotations

import logging
import sys

log = logging.getLogger("clot_petsc")


def setup(rank, quiet=False):
    """Route clot_petsc's log to stderr: INFO on rank 0, WARNING elsewhere."""
    log.handlers.clear()
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter(
        "%(message)s" if rank == 0 else f"[rank {rank}] %(levelname)s: %(message)s"))
    log.addHandler(h)
    log.setLevel(logging.WARNING if (quiet or rank != 0) else logging.INFO)
    log.propagate = False
