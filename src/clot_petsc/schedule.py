"""What the time loop does between steps, as small callbacks on a :class:`Schedule`.

After each step the loop calls :meth:`Schedule.after_step`, which calls every registered
callback in order with the number of the step just done.  A callback is any callable
``callback(n)`` that returns ``None`` or a :class:`Stop`; it decides on its own cadence
(every k steps, at given steps, at the last step -- :class:`Cadence` spells these) and does
nothing on the other steps.  A :class:`Stop` ends the run after this step: the callbacks
after the one that asked are not called, and the loop does what the stop's kind asks
(:attr:`Stop.signal` set: interrupted, a checkpoint is already written; otherwise ended
early, the reason goes to ``summary.json`` as ``ended_early``).

One class per concern, each built from plain values and a simulation object that needs
only the few methods that class calls (so that each is tested alone with a fake):

* :class:`Warnings` -- the simulation's ``pending_warnings()``, logged once each;
* :class:`Signals` -- SIGTERM/SIGINT on any rank, agreed among the ranks (at least every
  0.2 s of steps, or after every step where a step is longer), then a checkpoint and a
  stop;
* :class:`Checkpoints` -- ``output.checkpoint``;
* :class:`HealthCheck` -- :meth:`Simulation.check_health` every 10 steps, keeps the CFL;
* :class:`FieldOutput` -- ``output.interval`` and ``output.snapshots``;
* :class:`EarlyStop` -- the simulation's ``stop_reason()`` (``clot.stop_at_emboli``);
* :class:`Progress` -- the progress line every ``output.progress`` steps.

:func:`build` puts them together in that order for a run, followed by the callbacks of
the factories given to :func:`register`: the public hook for code outside the package
(tests/fault_run.py injects a failing callback through it).
"""
from __future__ import annotations

import contextlib
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

from .io.console import log

#: the most steps between two agreements of the ranks on whether a signal arrived
SIGNAL_EVERY = 10

#: how often (steps) the flow's health is checked
HEALTH_EVERY = 10


@dataclass(frozen=True)
class Stop:
    """A callback's request to end the run after the current step.

    Parameters
    ----------
    reason : str
        Why, in words (``ended_early`` in ``summary.json`` for a stop without a signal).
    signal : int
        The signal number that interrupted the run, 0 for an early end.
    """

    reason: str
    signal: int = 0


@dataclass(frozen=True)
class Cadence:
    """On which steps something is due: every ``every`` steps, at the steps in ``at``,
    and at step ``last``.

    Parameters
    ----------
    every : int
        Period in steps; 0 for none.
    at : frozenset of int
        Single steps.
    last : int or None
        The run's last step, or None.
    """

    every: int = 0
    at: frozenset = field(default_factory=frozenset)
    last: int | None = None

    def due(self, n):
        """Whether step ``n`` is one of the cadence's steps.

        Parameters
        ----------
        n : int

        Returns
        -------
        bool
        """
        return bool(self.every and n % self.every == 0) or n in self.at or n == self.last


class Schedule:
    """Callbacks called in order after each step; the first :class:`Stop` ends the run.

    Parameters
    ----------
    callbacks : iterable of callable, optional
        ``callback(n) -> Stop | None``, called in this order.

    Attributes
    ----------
    callbacks : list of callable
    stopped : Stop or None
        The stop that ended the run, once one did.
    """

    def __init__(self, callbacks=()):
        self.callbacks = list(callbacks)
        self.stopped = None

    def add(self, callback):
        """Append ``callback`` (called after those already there); return it."""
        self.callbacks.append(callback)
        return callback

    def after_step(self, n):
        """Call the callbacks for step ``n`` (just done) until one asks to stop.

        Parameters
        ----------
        n : int
            The step just done.

        Returns
        -------
        Stop or None
            The stop request (also kept in :attr:`stopped`), None to go on.
        """
        for callback in self.callbacks:
            stop = callback(n)
            if stop is not None:
                self.stopped = stop
                return stop
        return None


# --------------------------------------------------------------------------- signals
# the lists of the catch_signals blocks now open, outermost first: a signal is recorded
# in all of them, so a sweep around its cases' runs sees a signal that came while a run
# was writing its last files
_catching = []
_previous = {}


@contextlib.contextmanager
def catch_signals(signals=(signal.SIGTERM, signal.SIGINT)):
    """Record SIGTERM and SIGINT instead of dying of them, for as long as the block runs.

    Blocks may nest; a signal is recorded in the list of every open block, and the
    handlers from before the outermost block come back when it ends.

    Yields
    ------
    list of int
        The signal numbers caught so far, oldest first (read by :class:`Signals`).
    """
    caught = []

    def record(signum, frame):
        for lst in _catching:
            lst.append(signum)
    if not _catching:
        _previous.clear()
        _previous.update({sig: signal.signal(sig, record) for sig in signals})
    _catching.append(caught)
    try:
        yield caught
    finally:
        del _catching[next(i for i, lst in enumerate(_catching) if lst is caught)]
        if not _catching:
            for sig, handler in _previous.items():
                signal.signal(sig, handler)
            _previous.clear()


#: the longest time (s) between two agreements on signals, where steps allow
AGREE_SECONDS = 0.2


class Signals:
    """Stop every rank alike once a signal reached any of them: write a checkpoint, log
    how to continue, and ask for a stop that carries the signal.

    A signal may reach the ranks at different steps, so they agree (one allreduce, MAX)
    before acting on it.  How often is set by time, because mpiexec kills the ranks
    about a second after it forwards a SIGTERM (OpenMPI's ``odls_base_sigkill_timeout``):
    at each agreement the ranks also agree on the wall time per step since the previous
    one, and the next agreement comes after as many steps as fit in ``window`` seconds
    -- at least 1, at most ``every``.  Slow steps thus agree after every step; fast steps
    (about 1 ms) every ``every`` steps, which keeps a synchronisation of the ranks out of
    most steps.  Every rank computes the same number from the same reduced values, so
    the ranks always call the allreduce at the same steps.  The last step always agrees.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``save_checkpoint(out)``.
    out : pathlib.Path
        The results directory.
    caught : list of int
        Signals caught on this rank (see :func:`catch_signals`).
    comm : mpi4py communicator
        The run's ranks; needs ``Get_size()`` and ``allreduce(value, op=...)``.
    first, steps : int
        Step count at the start and the last step of the run.
    stop_after : int or None
        Behave as if SIGTERM arrived once this many steps are done (for tests).
    every : int
        The most steps between agreements.
    start : int or None
        Steps before the first agreement (default ``every``: fast steps are assumed
        until measured; a run passes 1 to measure after its first step).
    window : float
        Seconds that steps between agreements may take, where a step is shorter.
    clock : callable
        Seconds (:func:`time.perf_counter`).
    """

    def __init__(self, sim, out, caught, comm, first, steps, stop_after=None,
                 every=SIGNAL_EVERY, start=None, window=AGREE_SECONDS,
                 clock=time.perf_counter):
        self.sim, self.out, self.caught, self.comm = sim, Path(out), caught, comm
        self.first, self.steps, self.stop_after = first, steps, stop_after
        self.every, self.window, self.clock = max(1, every), window, clock
        self.next = first + (self.every if start is None else max(1, start))
        self.since, self.t_since = first, clock()

    def _agree(self, n):
        """The signal (0 for none) agreed by the ranks after step ``n``; sets the step of
        the next agreement."""
        sig = self.caught[-1] if self.caught else 0
        elapsed = max(0.0, self.clock() - self.t_since)
        if self.comm.Get_size() > 1:
            from mpi4py import MPI
            # one reduction carries both: the integer part is the signal, the fraction
            # encodes seconds (s / (1 + s) < 1); MAX gives every rank the same pair
            v = self.comm.allreduce(sig + elapsed / (1.0 + elapsed), op=MPI.MAX)
            sig = int(math.floor(v))
            frac = v - sig
            elapsed = frac / (1.0 - frac) if frac < 1.0 else math.inf
        per_step = elapsed / max(1, n - self.since)
        k = self.every if per_step <= 0 else int(min(self.every,
                                                      max(1, self.window / per_step)))
        self.next = n + k
        self.since, self.t_since = n, self.clock()
        return sig

    def __call__(self, n):
        sig = self._agree(n) if (n >= self.next or n == self.steps) else 0
        if self.stop_after is not None and n - self.first >= self.stop_after:
            sig = sig or signal.SIGTERM
        if not sig:
            return None
        self.sim.save_checkpoint(self.out)
        log.warning(f"clot_petsc: stopped by signal {sig} after step {n}; "
                    f"checkpoint written; continue with: run --restart {self.out}")
        return Stop(f"signal {int(sig)}", signal=int(sig))


# --------------------------------------------------------------------------- output
class Checkpoints:
    """A checkpoint every ``every`` steps, but not at the last step (the final fields and
    records are the run's result there).

    Parameters
    ----------
    sim : Simulation-like
        Needs ``save_checkpoint(out)``.
    out : pathlib.Path
    every : int
        ``output.checkpoint``; 0 for none.
    steps : int
        The run's last step.
    """

    def __init__(self, sim, out, every, steps):
        self.sim, self.out, self.steps = sim, Path(out), steps
        self.cadence = Cadence(every=every)

    def __call__(self, n):
        if self.cadence.due(n) and n < self.steps:
            self.sim.save_checkpoint(self.out)


class HealthCheck:
    """:meth:`Simulation.check_health` every ``every`` steps and at the last step; it
    raises on a blown-up flow and returns the advective CFL, kept here for the progress
    line.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``check_health() -> float``.
    steps : int
        The run's last step.
    every : int

    Attributes
    ----------
    cfl : float
        The CFL of the latest check, 0 before the first.
    """

    def __init__(self, sim, steps, every=HEALTH_EVERY):
        self.sim = sim
        self.cadence = Cadence(every=every, last=steps)
        self.cfl = 0.0

    def __call__(self, n):
        if self.cadence.due(n):
            self.cfl = self.sim.check_health()


class FieldOutput:
    """``fields_NNNNNN.h5`` every ``every`` steps and at the listed steps.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``write(path)``.
    out : pathlib.Path
    every : int
        ``output.interval``; 0 for none.
    snapshots : iterable of int
        ``output.snapshots``.
    """

    def __init__(self, sim, out, every, snapshots=()):
        self.sim, self.out = sim, Path(out)
        self.cadence = Cadence(every=every, at=frozenset(snapshots))

    def __call__(self, n):
        if self.cadence.due(n):
            self.sim.write(self.out / f"fields_{n:06d}.h5")


# --------------------------------------------------------------------------- model
class EarlyStop:
    """End the run once the simulation says its study has what it needs (a detachment
    study needs only the first emboli: ``clot.stop_at_emboli``).  The simulation's
    state is replicated, so every rank decides alike without communicating.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``stop_reason() -> str | None``.
    """

    def __init__(self, sim):
        self.sim = sim

    def __call__(self, n):
        reason = self.sim.stop_reason()
        if reason is None:
            return None
        log.info(f"clot_petsc: step {n}: {reason}; run ends")
        return Stop(reason)


class Warnings:
    """Log the simulation's pending warnings, each prefixed with the step, and its notes.

    ``pending_warnings()`` hands each warning out once a run (a condition such as a
    boundary sparser than a grid cell persists, and repeating it every step would bury
    the log), so this logs each once.  ``pending_notes()`` does the same for notes (what
    the grid does not resolve), logged as information.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``pending_warnings()`` and ``pending_notes()``, each ``-> list of str``.
    """

    def __init__(self, sim):
        self.sim = sim

    def __call__(self, n):
        for text in self.sim.pending_warnings():
            log.warning(f"clot_petsc: step {n}: {text}")
        # (notes on what the grid does not resolve: information, hidden by --quiet)
        for text in self.sim.pending_notes():
            log.info(f"clot_petsc: step {n}: note: {text}")


class Progress:
    """A progress line every ``every`` steps and at the last step: step, time, the
    simulation's own part (``progress_text()``), speed, time left and the latest CFL.

    Parameters
    ----------
    sim : Simulation-like
        Needs ``stepper.t`` and ``progress_text() -> str``.
    every : int
        ``output.progress``; 0 for no lines.
    first, steps : int
        Step count at the start and the last step of the run.
    health : HealthCheck or None
        Where the latest CFL is read (0 without one).
    clock : callable, optional
        Seconds, for the speed; :func:`time.perf_counter` by default.
    """

    def __init__(self, sim, every, first, steps, health=None, clock=time.perf_counter):
        self.sim, self.first, self.steps, self.health = sim, first, steps, health
        self.cadence = Cadence(every=every, last=steps) if every else Cadence()
        self.clock = clock
        self.t0 = clock()

    def text(self, n):
        """The progress line after step ``n``.

        Parameters
        ----------
        n : int

        Returns
        -------
        str
        """
        el = self.clock() - self.t0
        rate = (n - self.first) / el if el > 0 else float("inf")
        cfl = self.health.cfl if self.health is not None else 0.0
        return (f"step {n:7d}  t = {self.sim.stepper.t:.4f}{self.sim.progress_text()}  "
                f"{rate:7.1f} steps/s  ETA {(self.steps - n) / rate:6.1f} s  CFL {cfl:.3f}")

    def __call__(self, n):
        if self.cadence.due(n):
            log.info(self.text(n))


# --------------------------------------------------------------------------- assembly
_factories = []


def register(factory):
    """Add ``factory`` to those whose callbacks every later run gets, after its own.

    Parameters
    ----------
    factory : callable
        ``factory(sim, out, first, steps) -> callback or None``, called once a run when
        its schedule is built (a sweep builds one per case); None adds nothing.

    Returns
    -------
    callable
        ``factory`` (so that this serves as a decorator).
    """
    _factories.append(factory)
    return factory


def unregister(factory):
    """Remove a factory given to :func:`register` (no error if it is not there)."""
    if factory in _factories:
        _factories.remove(factory)


def build(sim, out, first, steps, caught, stop_after=None, signal_every=SIGNAL_EVERY):
    """The schedule of a run: the built-in callbacks configured from ``sim.scene``'s
    ``[output]`` section, then those of the registered factories.

    Parameters
    ----------
    sim : Simulation
        Needs ``scene``, ``grid.comm`` and the methods the callbacks call.
    out : pathlib.Path
        The results directory.
    first, steps : int
        Step count at the start and the last step of the run.
    caught : list of int
        Signals caught on this rank (see :func:`catch_signals`).
    stop_after : int or None
        See :class:`Signals`.
    signal_every : int
        See :class:`Signals`.

    Returns
    -------
    Schedule
    """
    o = sim.scene["output"]
    sched = Schedule()
    sched.add(Warnings(sim))
    sched.add(Signals(sim, out, caught, sim.grid.comm.tompi4py(), first, steps,
                      stop_after=stop_after, every=signal_every, start=1))
    if o["checkpoint"]:
        sched.add(Checkpoints(sim, out, o["checkpoint"], steps))
    health = sched.add(HealthCheck(sim, steps))
    sched.add(FieldOutput(sim, out, o["interval"], o["snapshots"]))
    sched.add(EarlyStop(sim))
    if o["progress"]:
        sched.add(Progress(sim, o["progress"], first, steps, health=health))
    for factory in list(_factories):
        callback = factory(sim, out, first, steps)
        if callback is not None:
            sched.add(callback)
    return sched
