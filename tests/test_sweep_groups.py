"""sweep --groups: cases side by side on sub-communicators, with the results of a sweep
that runs them one after another; a blow-up is a row, an exception ends the whole job."""
import csv
import os
import subprocess
import sys

import pytest

from conftest import ROOT, run_cli
from test_sweep_detachment import TINY

pytestmark = pytest.mark.mpi

EXACT = ("case", "steps", "stopped", "detached", "first_snap_step", "first_embolus_step",
         "emboli", "emboli_beads", "bonds", "seed", "factor")


def _rows(out):
    return list(csv.DictReader(open(out / "sweep.csv")))


def test_groups_give_the_rows_of_a_sequential_sweep(tmp_path):
    """4 cases on 2 groups of 1 rank (group 0 runs cases 0 and 2) against the same sweep
    on 1 rank (identical files) and, for seed 0, on 2 ranks in one group (equal rows)."""
    args = ["sweep", "clot_quick", "--vary", "clot.stiffness_factor=1e-2,1e5", "--quiet"] + TINY
    p = run_cli(args + ["--vary", "clot.seed=0,1", "--out", tmp_path / "g2", "--groups", "2"],
                n=2)
    assert p.returncode == 0, p.stderr
    p = run_cli(args + ["--vary", "clot.seed=0,1", "--out", tmp_path / "serial"])
    assert p.returncode == 0, p.stderr
    # two ranks a case are slow on a loaded 2-core machine: the seed-0 half only
    p = run_cli(args + ["--vary", "clot.seed=0", "--out", tmp_path / "g1", "--groups", "1"],
                n=2)
    assert p.returncode == 0, p.stderr
    g2, g1 = _rows(tmp_path / "g2"), _rows(tmp_path / "g1")
    assert len(g2) == 4 and [r["detached"] for r in g2] == ["True", "True", "False", "False"]
    g2 = [r for r in g2 if r["seed"] == "0"]
    assert [r["case"] for r in g2] == [r["case"] for r in g1] and len(g1) == 2
    for a, b in zip(g2, g1):  # 1 rank a case against 2 ranks a case
        for k in EXACT:
            assert a[k] == b[k], (a["case"], k)
        for k in ("max_stretch", "first_embolus_s", "first_snap_s", "t_phys_end_s"):
            if a[k] != "":
                assert float(a[k]) == pytest.approx(float(b[k]), rel=1e-9), (a["case"], k)
    # each group ran its cases on one rank, as a serial sweep does: the same files
    for name in ("sweep.csv", "detachment.csv"):
        assert (tmp_path / "g2" / name).read_text() == (tmp_path / "serial" / name).read_text()
    for r in g2:
        d = (tmp_path / "g2" / r["case"] / "diagnostics.csv").read_text()
        assert d == (tmp_path / "serial" / r["case"] / "diagnostics.csv").read_text()
    for name in ("detachment.md", "detachment_map.png", "sweep_panels.png"):
        assert (tmp_path / "g2" / name).stat().st_size > 0


def test_groups_blow_up_is_a_row_and_resume_keeps_finished(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "clot_quick", "--vary", "clot.coupling=implicit,explicit",
            "time.steps=40", "--out", out, "--quiet", "--groups", "2"]
    p = run_cli(args, n=2)
    assert p.returncode == 0, p.stderr
    by = {r["coupling"]: r for r in _rows(out)}
    assert by["implicit"]["stopped"] == "" and by["implicit"]["steps"] == "40"
    assert "blown up" in by["explicit"]["stopped"] or "equilibrium" in by["explicit"]["stopped"]
    done = out / "clot_quick__coupling-implicit" / "summary.json"
    stamp = done.stat().st_mtime_ns
    p = run_cli(args, n=2)
    assert p.returncode == 0, p.stderr
    assert done.stat().st_mtime_ns == stamp


def test_exception_in_one_group_ends_the_job(tmp_path):
    """Group 1's case raises at its last step (40) while group 0 has finished its 3-step
    case and waits to gather the rows: the whole job must end, not hang.  (At its step
    10 the fault sometimes came before group 0 had written its summary: a race between
    7 steps and group 0's final writes, lost once on a fresh clone.)"""
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", "2", sys.executable,
           str(ROOT / "tests" / "fault_run.py"), "0:40",
           "sweep", "clot_quick", "--vary", "time.steps=3,40", "--groups", "2", "--quiet",
           "--out", str(tmp_path / "sw")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ), cwd=ROOT)
    assert p.returncode != 0
    assert "injected fault on rank 0 at step 40" in p.stderr
    assert (tmp_path / "sw" / "clot_quick__steps-3" / "summary.json").exists()
    assert not (tmp_path / "sw" / "sweep.csv").exists()


def test_groups_on_two_ranks_refuses_three(tmp_path):
    p = run_cli(["sweep", "clot_quick", "--groups", "3", "--out", tmp_path / "sw"], n=2)
    assert p.returncode == 2 and p.stderr.count("more groups than the job's 2 rank") == 1
    assert not (tmp_path / "sw").exists()
