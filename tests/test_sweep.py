"""sweep: a grid of cases as one job; blow-ups are results; a rerun keeps finished cases."""
import csv

import pytest

from clot_petsc.errors import SceneError
from clot_petsc.sweep import cases, expand_scenes
from conftest import run_cli


def test_patterns_and_grid():
    assert len(expand_scenes(["thesis_*"])) == 8
    cs = cases(["clot_quick"], ["flow.Re=100,346", "clot.coupling=implicit,explicit"], [])
    assert len(cs) == 4 and cs[0][0] == "clot_quick__Re-100__coupling-implicit"
    assert cs[3][1]["flow"]["Re"] == 346.0 and cs[3][1]["clot"]["coupling"] == "explicit"
    with pytest.raises(SceneError, match="matches no built-in"):
        expand_scenes(["nope_*"])
    with pytest.raises(SceneError, match="flow.Rey"):
        cases(["clot_quick"], ["flow.Rey=1,2"], [])


@pytest.mark.parametrize("ranks", [None, 2])
def test_sweep_runs_tabulates_and_resumes(tmp_path, ranks):
    out = tmp_path / "sw"
    args = ["sweep", "clot_quick", "--vary", "clot.coupling=implicit,explicit",
            "time.steps=40", "--out", out, "--quiet"]
    p = run_cli(args, n=ranks)
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    by = {r["coupling"]: r for r in rows}
    assert by["implicit"]["stopped"] == "" and by["implicit"]["steps"] == "40"
    assert "blown up" in by["explicit"]["stopped"] or "equilibrium" in by["explicit"]["stopped"]
    for name in ("sweep.md", "sweep_panels.png", "sweep_speed.png"):
        assert (out / name).stat().st_size > 0
    done = out / "clot_quick__coupling-implicit" / "summary.json"
    stamp = done.stat().st_mtime_ns
    p = run_cli(args, n=ranks)                # resubmitted: the finished case is kept
    assert p.returncode == 0, p.stderr
    assert done.stat().st_mtime_ns == stamp


def test_sweep_as_array_tasks_then_collect(tmp_path):
    """What a job array does: one case per task, then --collect tabulates them all."""
    out = tmp_path / "sw"
    base = ["sweep", "clot_quick", "--vary", "flow.Re=100,346", "time.steps=10",
            "--out", out, "--quiet"]
    for k in (1, 0):
        p = run_cli(base + ["--case", str(k)])
        assert p.returncode == 0, p.stderr
    assert not (out / "sweep.csv").exists()       # array tasks tabulate nothing
    p = run_cli(base + ["--case", "2"])
    assert p.returncode == 2 and "cases 0..1" in p.stderr
    p = run_cli(base + ["--collect"])
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [r["Re"] for r in rows] == ["100.0", "346.0"] and all(r["steps"] == "10" for r in rows)
    assert [r["detached"] for r in rows] == ["False", "False"]
    cells = list(csv.DictReader(open(out / "detachment.csv")))   # Re varies: the map too
    assert [(c["Re"], c["runs"], c["p_detach"]) for c in cells] == [("100.0", "1", "0.0"),
                                                                    ("346.0", "1", "0.0")]
    assert (out / "detachment_map.png").stat().st_size > 0


def test_signal_and_refused_case_rows(tmp_path, monkeypatch):
    """A case stopped by a signal ends the sweep (exit 128 + signal, the rest 'not run
    yet', nothing of theirs recorded); a case whose build is refused is a stopped row."""
    import clot_petsc.simulation as simulation
    from clot_petsc.sweep import interrupted_signal, run_sweep
    ran = []

    class Fake:
        def __init__(self, scene, comm=None):
            if scene["time"]["steps"] == 1:
                raise ValueError("clot does not fit")
            self.steps = scene["time"]["steps"]

        def run(self, d):
            ran.append(self.steps)
            return {"steps": self.steps, "t": 0.0, "interrupted": 15 if self.steps == 3 else None}
    monkeypatch.setattr(simulation, "Simulation", Fake)
    monkeypatch.setattr("clot_petsc.sweep.tabulate", lambda out, rows: None)
    rows = run_sweep(["channel_quick"], ["time.steps=1,2,3,4"], [], tmp_path, 0)
    assert ran == [2, 3] and interrupted_signal(rows) == 15
    assert [r["stopped"][:14] for r in rows] == ["refused: clot ", "", "interrupted by",
                                                 "not run yet"]
    assert "clot does not fit" in (tmp_path / "channel_quick__steps-1" / "stopped.txt").read_text()
