"""Named phases: a PETSc log stage (for -log_view) that also sums wall time per phase."""
from __future__ import annotations

import time

from petsc4py import PETSc

_STAGES = {}


class Phase:
    """Context manager: push/pop the PETSc stage ``name``, add elapsed seconds to timers."""

    __slots__ = ("stage", "name", "timers", "_t")

    def __init__(self, name, timers):
        if name not in _STAGES:
            _STAGES[name] = PETSc.Log.Stage(name)
        self.stage, self.name, self.timers = _STAGES[name], name, timers

    def __enter__(self):
        self.stage.push()
        self._t = time.perf_counter()

    def __exit__(self, *exc):
        self.timers[self.name] = self.timers.get(self.name, 0.0) + time.perf_counter() - self._t
        self.stage.pop()


def phases(timers, *names):
    """A dict name -> Phase sharing one timers dict."""
    return {n: Phase(n, timers) for n in names}
