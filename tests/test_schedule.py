"""The run loop's schedule: each callback alone on a fake simulation, then the whole."""
import logging
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest

from clot_petsc import schedule as sch


class FakeSim:
    """The few methods the callbacks call, recording what they were asked to do."""

    def __init__(self, cfl=0.25, reason_at=None, warnings=None, extra="", notes=None):
        self.calls = []
        self.stepper = SimpleNamespace(t=0.0)
        self.cfl, self.reason_at, self.extra = cfl, reason_at, extra
        self.warnings = dict(warnings or {})  # step -> lines handed out at that step
        self.notes = dict(notes or {})        # (the same, for notes)
        self.n = 0

    def save_checkpoint(self, out):
        self.calls.append(("checkpoint", Path(out)))

    def check_health(self):
        self.calls.append(("health",))
        return self.cfl

    def write(self, path):
        self.calls.append(("write", Path(path).name))

    def stop_reason(self):
        return "enough" if self.reason_at is not None and self.n >= self.reason_at else None

    def pending_warnings(self):
        return self.warnings.pop(self.n, [])

    def pending_notes(self):
        return self.notes.pop(self.n, [])

    def progress_text(self):
        return self.extra


class FakeComm:
    """A communicator whose other ranks hold the value ``others()`` returns."""

    def __init__(self, size=1, others=lambda: 0):
        self.size, self.others, self.reductions = size, others, 0

    def Get_size(self):
        return self.size

    def allreduce(self, value, op=None):
        self.reductions += 1
        return max(value, self.others())


@pytest.fixture
def logged():
    """The clot_petsc log lines (level name, text) emitted during the test."""
    lines = []

    class Keep(logging.Handler):
        def emit(self, record):
            lines.append((record.levelname, record.getMessage()))
    log = logging.getLogger("clot_petsc")
    h, level = Keep(), log.level
    log.addHandler(h)
    log.setLevel(logging.INFO)
    yield lines
    log.removeHandler(h)
    log.setLevel(level)


def drive(callback, sim, first, steps):
    """Call ``callback`` after steps first+1..steps like the loop; return (stop, step)."""
    for n in range(first + 1, steps + 1):
        sim.n = n
        stop = callback(n)
        if stop is not None:
            return stop, n
    return None, steps


# --------------------------------------------------------------------------- Cadence
def test_cadence_every_at_and_last():
    c = sch.Cadence(every=4, at=frozenset({3, 9}), last=10)
    assert [n for n in range(1, 13) if c.due(n)] == [3, 4, 8, 9, 10, 12]
    assert not any(sch.Cadence().due(n) for n in range(1, 50))


# --------------------------------------------------------------------------- Schedule
def test_schedule_calls_in_order_and_the_first_stop_ends_the_step():
    seen = []
    sched = sch.Schedule([lambda n: seen.append(("a", n))])
    sched.add(lambda n: sch.Stop("b says") if n == 2 else seen.append(("b", n)))
    sched.add(lambda n: seen.append(("c", n)))
    assert sched.after_step(1) is None and sched.stopped is None
    stop = sched.after_step(2)
    assert stop == sch.Stop("b says") and sched.stopped is stop and stop.signal == 0
    assert seen == [("a", 1), ("b", 1), ("c", 1), ("a", 2)]


# --------------------------------------------------------------------------- Signals
def test_signal_acted_on_only_at_agreement_steps(tmp_path, logged):
    sim, caught, comm = FakeSim(), [], FakeComm()
    cb = sch.Signals(sim, tmp_path, caught, comm, first=0, steps=100)
    assert drive(cb, sim, 0, 12)[0] is None
    caught.append(signal.SIGINT)  # arrives during step 13
    stop, n = drive(cb, sim, 12, 100)
    assert n == sch.SIGNAL_EVERY * 2 and stop.signal == signal.SIGINT == 2
    assert sim.calls == [("checkpoint", tmp_path)]
    assert logged == [("WARNING", f"clot_petsc: stopped by signal 2 after step 20; "
                                  f"checkpoint written; continue with: run --restart {tmp_path}")]
    assert comm.reductions == 0  # a single rank never communicates


def test_signal_at_the_last_step_is_seen(tmp_path):
    sim = FakeSim()
    cb = sch.Signals(sim, tmp_path, [signal.SIGTERM], FakeComm(), first=0, steps=7)
    stop, n = drive(cb, sim, 0, 7)
    assert n == 7 and stop.signal == signal.SIGTERM


def test_ranks_that_disagree_stop_together(tmp_path):
    """Rank 1 caught SIGTERM during step 3, rank 0 nothing: both stop after step 10,
    each having reduced once a SIGNAL_EVERY steps."""
    caught = {0: [], 1: []}
    comms = {r: FakeComm(2, others=lambda r=r: (caught[1 - r] or [0])[-1]) for r in (0, 1)}
    sims = {r: FakeSim() for r in (0, 1)}
    cbs = {r: sch.Signals(sims[r], tmp_path, caught[r], comms[r], first=0, steps=100)
           for r in (0, 1)}
    stops = {}
    for n in range(1, 101):
        if n == 3:
            caught[1].append(signal.SIGTERM)
        for r in (0, 1):
            stops.setdefault(r, None)
            if stops[r] is None:
                s = cbs[r](n)
                stops[r] = (s, n) if s is not None else None
        if all(stops.values()):
            break
    assert stops[0] == stops[1] == (sch.Stop("signal 15", signal=15), 10)
    assert comms[0].reductions == comms[1].reductions == 1
    assert sims[0].calls == sims[1].calls == [("checkpoint", tmp_path)]


def test_stop_after_counts_from_the_restart_step(tmp_path):
    sim = FakeSim()
    cb = sch.Signals(sim, tmp_path, [], FakeComm(), first=30, steps=100, stop_after=17)
    stop, n = drive(cb, sim, 30, 100)
    assert n == 47 and stop.signal == signal.SIGTERM and sim.calls == [("checkpoint", tmp_path)]


def test_catch_signals_records_and_restores():
    before = signal.getsignal(signal.SIGTERM)
    with sch.catch_signals() as caught:
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)
        assert caught == [signal.SIGTERM, signal.SIGINT]
    assert signal.getsignal(signal.SIGTERM) is before


# --------------------------------------------------------------------------- output
def test_checkpoints_every_k_steps_but_not_at_the_last(tmp_path):
    sim = FakeSim()
    drive(sch.Checkpoints(sim, tmp_path, 5, steps=20), sim, 0, 20)
    assert sim.calls == [("checkpoint", tmp_path)] * 3  # 5, 10, 15


def test_health_every_ten_steps_and_at_the_last_keeps_the_cfl():
    sim = FakeSim(cfl=0.4)
    cb = sch.HealthCheck(sim, steps=25)
    assert cb.cfl == 0.0
    checked = []
    for n in range(1, 26):
        before = len(sim.calls)
        cb(n)
        if len(sim.calls) > before:
            checked.append(n)
    assert checked == [10, 20, 25] and cb.cfl == 0.4


def test_field_output_at_interval_and_snapshots(tmp_path):
    sim = FakeSim()
    drive(sch.FieldOutput(sim, tmp_path, 10, snapshots=[3, 20]), sim, 0, 25)
    assert [c[1] for c in sim.calls] == ["fields_000003.h5", "fields_000010.h5",
                                         "fields_000020.h5"]
    sim = FakeSim()
    drive(sch.FieldOutput(sim, tmp_path, 0), sim, 0, 25)
    assert sim.calls == []


# --------------------------------------------------------------------------- model
def test_early_stop_asks_with_the_reason(logged):
    sim = FakeSim(reason_at=6)
    stop, n = drive(sch.EarlyStop(sim), sim, 0, 50)
    assert n == 6 and stop == sch.Stop("enough") and not stop.signal
    assert logged == [("INFO", "clot_petsc: step 6: enough; run ends")]
    sim = FakeSim()
    assert drive(sch.EarlyStop(sim), sim, 0, 50) == (None, 50)


def test_warnings_logged_with_their_step(logged):
    sim = FakeSim(warnings={4: ["beads apart"]}, notes={1: ["feet unresolved"]})
    drive(sch.Warnings(sim), sim, 0, 10)
    assert logged == [("INFO", "clot_petsc: step 1: note: feet unresolved"),
                      ("WARNING", "clot_petsc: step 4: beads apart")]


def test_progress_line_text_and_cadence(logged):
    clock = iter([100.0, 102.0, 103.0, 105.0, 106.0]).__next__
    sim = FakeSim(extra="  t_phys 0.0100 s  bonds 7  emboli 1")
    health = SimpleNamespace(cfl=0.125)
    cb = sch.Progress(sim, 5, first=10, steps=22, health=health, clock=clock)
    sim.stepper.t = 0.25
    assert cb.text(14) == ("step      14  t = 0.2500  t_phys 0.0100 s  bonds 7  emboli 1"
                           "      2.0 steps/s  ETA    4.0 s  CFL 0.125")
    for n in range(11, 23):
        cb(n)
    assert [t.split()[1] for _, t in logged] == ["15", "20", "22"]
    assert logged[-1][1].endswith("ETA    0.0 s  CFL 0.125")
    quiet = FakeSim()
    assert "steps/s" in sch.Progress(quiet, 5, 0, 5).text(5)


# --------------------------------------------------------------------------- assembly
def fake_run_sim(**output):
    o = {"checkpoint": 0, "interval": 0, "snapshots": [], "progress": 0}
    o.update(output)
    sim = FakeSim()
    sim.scene = {"output": o}
    sim.grid = SimpleNamespace(comm=SimpleNamespace(tompi4py=FakeComm), rank=0)
    return sim


def test_build_orders_the_callbacks_and_drops_the_unused(tmp_path):
    kinds = [type(c) for c in sch.build(fake_run_sim(), tmp_path, 0, 10, []).callbacks]
    assert kinds == [sch.Warnings, sch.Signals, sch.HealthCheck, sch.FieldOutput,
                     sch.EarlyStop]
    sched = sch.build(fake_run_sim(checkpoint=5, progress=2), tmp_path, 0, 10, [])
    kinds = [type(c) for c in sched.callbacks]
    assert kinds == [sch.Warnings, sch.Signals, sch.Checkpoints, sch.HealthCheck,
                     sch.FieldOutput, sch.EarlyStop, sch.Progress]
    assert sched.callbacks[-1].health is sched.callbacks[3]


def test_built_schedule_runs_and_stop_after_stops_it(tmp_path):
    sim = fake_run_sim(checkpoint=4, interval=5)
    sched = sch.build(sim, tmp_path, 0, 20, [], stop_after=9)
    for n in range(1, 21):
        sim.n = n
        if sched.after_step(n):
            break
    assert n == 9 and sched.stopped.signal == signal.SIGTERM
    assert sim.calls == [("checkpoint", tmp_path), ("write", "fields_000005.h5"),
                         ("checkpoint", tmp_path), ("checkpoint", tmp_path)]


def test_registered_factories_add_callbacks_to_every_run(tmp_path):
    seen = []

    def factory(sim, out, first, steps):
        return (lambda n: seen.append((sim.grid.rank, n, steps))) if steps > 1 else None
    sch.register(factory)
    try:
        sched = sch.build(fake_run_sim(), tmp_path, 0, 3, [])
        for n in (1, 2, 3):
            sched.after_step(n)
        assert seen == [(0, 1, 3), (0, 2, 3), (0, 3, 3)]
        assert len(sch.build(fake_run_sim(), tmp_path, 0, 1, []).callbacks) == 5
    finally:
        sch.unregister(factory)
    assert len(sch.build(fake_run_sim(), tmp_path, 0, 3, []).callbacks) == 5
    sch.unregister(factory)  # twice is harmless


# --------------------------------------------------------------------------- Simulation
class FakeClot:
    def __init__(self):
        self.asked = []

    def progress_text(self):
        return "  t_phys 0.0123 s  bonds 40  emboli 3"

    def stop_reason(self, emboli=0):
        self.asked.append(emboli)
        return "2 emboli formed (clot.stop_at_emboli)" if emboli == 2 else None

    def pending_warnings(self):
        return ["beads apart"]


def test_simulation_model_questions_go_to_the_clot():
    """The loop asks the simulation; a clot scene's simulation asks its clot (with
    clot.stop_at_emboli), a flow-only one answers nothing."""
    from clot_petsc.simulation import Simulation
    s = SimpleNamespace(clot=FakeClot(), scene={"clot": {"stop_at_emboli": 2}},
                        run_warnings=[])
    assert Simulation.progress_text(s) == "  t_phys 0.0123 s  bonds 40  emboli 3"
    assert Simulation.stop_reason(s) == "2 emboli formed (clot.stop_at_emboli)"
    assert s.clot.asked == [2]
    assert Simulation.pending_warnings(s) == ["beads apart"]
    flow = SimpleNamespace(clot=None, scene={"clot": {"stop_at_emboli": 1}},
                           run_warnings=["CFL 1.2"])
    assert Simulation.progress_text(flow) == ""
    assert Simulation.stop_reason(flow) is None
    assert Simulation.pending_warnings(flow) == ["CFL 1.2"]    # (the run's own, once)
    assert Simulation.pending_warnings(flow) == []
