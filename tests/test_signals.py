"""Signals: the ranks agree on a signal by time, so even slow steps stop with a checkpoint
inside mpiexec's grace; and a sweep stopped between cases or while drawing keeps its word.

Run as a script, ``python tests/test_signals.py SECONDS ARGS...`` runs
``python -m clot_petsc ARGS...`` with every step made ``SECONDS`` slower (a callback
registered through :func:`clot_petsc.schedule.register` sleeps), which stands in for a
big grid.
"""
import os
import json
import signal
import subprocess
import sys
import time

import pytest

from clot_petsc.schedule import SIGNAL_EVERY

from conftest import ROOT, run_cli

HERE = os.path.abspath(__file__)


class FakeComm:
    """Two ranks by hand: ``allreduce`` returns the MAX with ``other()``'s value."""

    def __init__(self, other):
        self.other, self.calls = other, []

    def Get_size(self):
        return 2

    def allreduce(self, value, op=None):
        self.calls.append(value)
        return max(value, self.other())


class Sim:
    def __init__(self):
        self.saved = 0

    def save_checkpoint(self, out):
        self.saved += 1


def _agreement_steps(step_seconds, steps=40):
    """The steps after which one rank (alone) agrees, with steps of ``step_seconds``."""
    from clot_petsc import schedule as sch
    now = [0.0]
    comm = FakeComm(lambda: 0)
    cb = sch.Signals(Sim(), "/nonexistent", [], comm, 0, steps, start=1,
                     clock=lambda: now[0])
    agreed = []
    for n in range(1, steps + 1):
        now[0] += step_seconds
        before = len(comm.calls)
        assert cb(n) is None
        if len(comm.calls) > before:
            agreed.append(n)
    return agreed


def test_slow_steps_agree_every_step_fast_steps_every_ten():
    assert _agreement_steps(0.5) == list(range(1, 41))
    assert _agreement_steps(0.001) == [1, 11, 21, 31, 40]
    # 1/16 s a step: 3 steps fit in the 0.2 s window
    assert _agreement_steps(0.0625, 20) == [1, 4, 7, 10, 13, 16, 19, 20]


def test_ranks_with_different_clocks_agree_at_the_same_steps(tmp_path):
    """Rank 1's clock runs 30 % fast; a signal reaches rank 0 alone during step 6: both
    reduce at the same steps (the reduced time decides) and stop after the same step."""
    from clot_petsc import schedule as sch
    now = {0: 0.0, 1: 0.0}
    caught = {0: [], 1: []}
    pending = {0: [], 1: []}   # what each rank contributes to the reduction in flight

    class Comm(FakeComm):
        def __init__(self, r):
            super().__init__(lambda: max(pending[1 - r]) if pending[1 - r] else 0)
            self.r = r

        def allreduce(self, value, op=None):
            pending[self.r].append(value)
            return super().allreduce(value, op)

    comms = {r: Comm(r) for r in (0, 1)}
    sims = {r: Sim() for r in (0, 1)}
    cbs = {r: sch.Signals(sims[r], tmp_path, caught[r], comms[r], 0, 50, start=1,
                          clock=lambda r=r: now[r]) for r in (0, 1)}
    stops = {}
    for n in range(1, 51):
        if n == 6:
            caught[0].append(signal.SIGTERM)
        for r in (0, 1):
            now[r] += 0.06 * (1.3 if r else 1.0)
        # both ranks contribute before either reads (a reduction waits for all)
        calls = {r: len(comms[r].calls) for r in (0, 1)}
        due = {r: n >= cbs[r].next or n == 50 for r in (0, 1)}
        assert due[0] == due[1], n
        for r in (0, 1):
            if due[r]:
                sig = caught[r][-1] if caught[r] else 0
                el = now[r] - cbs[r].t_since
                pending[r].append(sig + el / (1 + el))
        res = {r: cbs[r](n) for r in (0, 1)}
        for r in (0, 1):
            pending[r].clear()
            if res[r] is not None:
                stops[r] = (res[r].signal, n)
        assert all(len(comms[r].calls) - calls[r] == int(due[r]) for r in (0, 1))
        if stops:
            break
    assert stops[0] == stops[1] and stops[0][0] == signal.SIGTERM
    assert stops[0][1] <= 8 and sims[0].saved == sims[1].saved == 1


def test_nested_catch_signals_record_in_every_block():
    from clot_petsc import schedule as sch
    before = signal.getsignal(signal.SIGTERM)
    with sch.catch_signals() as outer:
        with sch.catch_signals() as inner:
            signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)
        assert inner == [signal.SIGTERM] and outer == [signal.SIGTERM, signal.SIGINT]
    assert signal.getsignal(signal.SIGTERM) is before


def _slow_run(out, seconds, n=None, env=None, steps=400):
    """Start a clot_quick run whose steps take ``seconds`` more; return (Popen, cmd)."""
    args = [HERE, str(seconds), "run", "clot_quick", f"time.steps={steps}",
            "output.plots=false", "--quiet", "--out", str(out)]
    cmd = [sys.executable] + args
    if n:
        cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(n)] + cmd
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, **(env or {})))


def _wait_for(path, timeout=60):
    deadline = time.time() + timeout
    while not path.exists() and time.time() < deadline:
        time.sleep(0.05)
    assert path.exists(), f"{path} never appeared"


@pytest.mark.mpi
def test_sigterm_to_mpiexec_during_slow_steps_writes_a_checkpoint(tmp_path):
    """Steps of 0.4 s: ten of them (the old agreement period) outlast mpiexec's grace.
    The grace is set to 2 s here whatever the machine's default."""
    out = tmp_path / "r"
    proc = _slow_run(out, 0.4, n=2, env={"OMPI_MCA_odls_base_sigkill_timeout": "2"})
    _wait_for(out / "scene.toml")
    time.sleep(1.5)            # a few slow steps under way
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    # OpenMPI's mpiexec exits 1 once it has been signalled, whatever the ranks return
    assert proc.returncode == 1, err
    assert "stopped by signal 15 after step" in err and "run --restart" in err, err
    assert (out / "checkpoint.h5").exists() and not (out / "fields_final.h5").exists()
    assert '"interrupted": 15' in (out / "summary.json").read_text()
    p = run_cli(["run", "--restart", out, "time.steps=12", "--quiet"], n=2)
    assert p.returncode == 0, p.stderr


def test_sigterm_to_a_serial_run_during_slow_steps_exits_143(tmp_path):
    out = tmp_path / "r"
    proc = _slow_run(out, 0.4)
    _wait_for(out / "scene.toml")
    time.sleep(1.0)            # (a few 0.4 s steps: far from the tenth)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert (out / "checkpoint.h5").exists()
    # slow steps agree on signals every step: the run stops at once, not at the next
    # multiple of SIGNAL_EVERY as fast steps do
    steps = json.loads((out / "summary.json").read_text())["steps"]
    assert steps < SIGNAL_EVERY, steps


# --------------------------------------------------------------------------- sweeps
def test_signal_between_cases_ends_the_sweep(tmp_path, monkeypatch):
    """A signal that arrives while a case writes its last files (after its run has
    agreed for the last time) stops the sweep before the next case: 128 + signal."""
    from clot_petsc.sweep import interrupted_signal, run_sweep
    ran = []

    class FakeSim:
        def __init__(self, scene, comm=None):
            self.steps = scene["time"]["steps"]

        def run(self, d):
            ran.append(self.steps)
            if self.steps == 2:
                signal.raise_signal(signal.SIGTERM)   # during the final writes
            return {"steps": self.steps, "t": 0.0, "interrupted": None}
    monkeypatch.setattr("clot_petsc.simulation.Simulation", FakeSim)
    monkeypatch.setattr("clot_petsc.sweep.tabulate", lambda out, rows: None)
    rows = run_sweep(["channel_quick"], ["time.steps=1,2,3,4"], [], tmp_path, 0)
    assert ran == [1, 2] and interrupted_signal(rows) == signal.SIGTERM
    assert rows[2]["stopped"].startswith("interrupted by signal 15 before it ran")
    assert rows[3]["stopped"] == "not run yet"


def test_sweep_makes_the_figures_a_killed_case_did_not(tmp_path):
    """A case killed while drawing its figures is finished (its summary.json is there)
    with ``figures.pending``; the resubmitted sweep draws them and runs nothing."""
    out = tmp_path / "sw"
    args = ["sweep", "channel_quick", "--vary", "time.steps=4", "--out", out, "--quiet"]
    assert run_cli(args).returncode == 0
    case = out / "channel_quick__steps-4"
    assert not (case / "figures.pending").exists()
    figures = sorted(p.name for p in case.glob("*.png"))
    assert figures
    for name in figures:
        (case / name).unlink()
    (case / "figures.pending").write_text("")          # as a kill while drawing leaves it
    summary = (case / "summary.json").read_text()
    p = run_cli(args)
    assert p.returncode == 0, p.stderr
    assert sorted(p.name for p in case.glob("*.png")) == figures
    assert not (case / "figures.pending").exists()
    assert (case / "summary.json").read_text() == summary   # not run again


if __name__ == "__main__":
    # every step made slower by ``seconds`` (as a big grid would make it)
    seconds = float(sys.argv[1])
    from clot_petsc.cli import main
    from clot_petsc.simulation import Simulation
    fast = Simulation.step

    def slow(self):
        time.sleep(seconds)
        fast(self)
    Simulation.step = slow
    sys.exit(main(sys.argv[2:]))
