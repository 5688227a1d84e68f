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
