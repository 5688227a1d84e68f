"""Checkpoint and restart: interrupted runs continue to exactly the uninterrupted result."""
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import ROOT, run_cli


def same_results(a, b):
    with h5py.File(a / "fields_final.h5") as fa, h5py.File(b / "fields_final.h5") as fb:
        for k in ("u", "v", "p", "beads", "bond_alive"):
            assert np.array_equal(fa[k][...], fb[k][...]), k
    assert (a / "diagnostics.csv").read_text() == (b / "diagnostics.csv").read_text()
    assert (a / "events.json").read_text() == (b / "events.json").read_text()


@pytest.mark.parametrize("ranks", [None, 2])
def test_stop_and_restart_equals_uninterrupted(tmp_path, ranks):
    args = ["run", "clot_quick", "time.steps=40", "output.plots=false", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    p = run_cli(args + ["--out", full], n=ranks)
    assert p.returncode == 0, p.stderr
    p = run_cli(args + ["--out", part, "--stop-after", "17"], n=ranks)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert (part / "checkpoint.h5").exists() and not (part / "fields_final.h5").exists()
    p = run_cli(["run", "--restart", part, "--quiet"], n=ranks)
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def test_restart_right_after_a_snap_equals_uninterrupted(tmp_path):
    """A checkpoint written in the step a bond snapped: the next step must still rebuild
    the condensed stiffness (its staleness is part of the state)."""
    import json
    args = ["run", "clot_quick", "time.steps=300", "output.plots=false", "--quiet",
            "domain.nx=50", "domain.ny=10", "clot.n_boundary=30", "time.dt=5e-3",
            "clot.stiffness_factor=1e-2", "flow.inflow=poiseuille"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    snaps = [e["step"] for e in json.loads((full / "events.json").read_text())
             if e["event"] == "snap" and 100 <= e["step"] <= 280]
    assert snaps, "the scene no longer snaps bonds between steps 100 and 280"
    p = run_cli(args + ["--out", part, "--stop-after", str(snaps[-1])])
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert run_cli(["run", "--restart", part, "--quiet"]).returncode == 0
    same_results(full, part)


@pytest.mark.mpi
def test_sigterm_mid_run_then_restart(tmp_path):
    """A real SIGTERM to mpiexec on 2 ranks, at an arbitrary moment."""
    args = ["run", "clot_quick", "time.steps=2000", "output.plots=false",
            "output.checkpoint=50", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full], n=2).returncode == 0
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", "2", sys.executable, "-m", "clot_petsc"] \
        + args + ["--out", str(part)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    deadline = time.time() + 60
    while not (part / "checkpoint.h5").exists() and time.time() < deadline:
        time.sleep(0.05)  # wait until the run is well under way
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert not (part / "fields_final.h5").exists(), "the run finished before the signal"
    p = run_cli(["run", "--restart", part, "--quiet"], n=2)
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def test_restart_refusals(tmp_path):
    out = tmp_path / "r"
    p = run_cli(["run", "clot_quick", "time.steps=20", "--out", out, "--quiet",
                 "--stop-after", "5", "output.plots=false"])
    assert p.returncode == 128 + signal.SIGTERM
    p = run_cli(["run", "channel_quick", "--restart", out])
    assert p.returncode == 2 and "another scene" in p.stderr
    p = run_cli(["run", "--restart", out, "flow.Re=5"])
    assert p.returncode == 2 and "cannot change on a restart" in p.stderr
    p = run_cli(["run", "--restart", tmp_path])
    assert p.returncode == 2 and "not a run that can be continued" in p.stderr
    p = run_cli(["run", "--restart", out, "time.steps=30", "--quiet"])
    assert p.returncode == 0, p.stderr


def test_restart_with_lysis_equals_uninterrupted(tmp_path):
    args = ["run", "clot_quick", "time.steps=40", "output.plots=false", "--quiet",
            "lysis.rate_per_s=3000", "flow.inflow=poiseuille"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    assert run_cli(args + ["--out", part, "--stop-after", "23"]).returncode == 143
    p = run_cli(["run", "--restart", part, "--quiet"])
    assert p.returncode == 0, p.stderr
    same_results(full, part)
    assert '"lysed"' in (full / "events.json").read_text()


@pytest.mark.parametrize("ranks", [None, 2])
def test_restart_from_an_earlier_checkpoint_drops_the_later_rows(tmp_path, ranks):
    """diagnostics.csv grows by appending at each checkpoint; a restart from an earlier
    checkpoint cuts it back to that checkpoint's rows and ends with the file of a run
    that was never interrupted."""
    import shutil
    args = ["run", "clot_quick", "time.steps=40", "output.plots=false", "--quiet",
            "output.checkpoint=5"]
    full, part = tmp_path / "full", tmp_path / "part"
    p = run_cli(args + ["time.steps=20", "--out", full], n=ranks)
    assert p.returncode == 0, p.stderr
    p = run_cli(args + ["--out", part, "--stop-after", "12"], n=ranks)
    assert p.returncode == 143, p.stderr
    shutil.copy(part / "checkpoint.h5", tmp_path / "at12.h5")
    p = run_cli(["run", "--restart", part, "--quiet", "--stop-after", "16"], n=ranks)
    assert p.returncode == 143, p.stderr
    lines = (part / "diagnostics.csv").read_text().splitlines()
    assert len(lines) == 1 + 28 and lines[-1].startswith("28,")
    shutil.copy(tmp_path / "at12.h5", part / "checkpoint.h5")
    p = run_cli(["run", "--restart", part, "--quiet", "time.steps=20"], n=ranks)
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def test_checkpoint_size_does_not_grow_with_the_steps(tmp_path):
    """The diagnostics are counted in diagnostics.csv, not carried: a checkpoint after 60
    steps is no larger than one after 10 but for a few bytes (the rows in between are
    some 60 kB of JSON)."""
    import json
    size = {}
    for n in (10, 60):
        out = tmp_path / str(n)
        p = run_cli(["run", "clot_quick", "time.steps=80", "output.plots=false", "--quiet",
                     "--out", out, "--stop-after", str(n)])
        assert p.returncode == 143, p.stderr
        with h5py.File(out / "checkpoint.h5") as f:
            assert "history" not in f["clot"].attrs
            assert json.loads(f["clot"].attrs["diagnostics"])["rows"] == n
            assert f["clot"].attrs["events"] == "[]"   # (no snaps: the log stays empty)
        size[n] = (out / "checkpoint.h5").stat().st_size
        assert len((out / "diagnostics.csv").read_text().splitlines()) == 1 + n
    assert abs(size[60] - size[10]) < 500, size


def test_restart_from_a_checkpoint_that_carried_its_diagnostics(tmp_path):
    """A checkpoint of the earlier format (the diagnostics as a JSON attribute, and no
    diagnostics.csv beside it) still continues to the uninterrupted result."""
    import csv
    import json
    args = ["run", "clot_quick", "time.steps=30", "output.plots=false", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    assert run_cli(args + ["--out", part, "--stop-after", "13"]).returncode == 143
    diag = part / "diagnostics.csv"
    with open(diag, newline="") as fh:
        old = [{k: int(v) if v.lstrip("-").isdigit() else float(v) for k, v in r.items()}
               for r in csv.DictReader(fh)]
    diag.unlink()
    with h5py.File(part / "checkpoint.h5", "a") as f:
        f.attrs["format"] = "clot_petsc checkpoint 1"
        del f["clot"].attrs["diagnostics"]
        f["clot"].attrs["history"] = json.dumps(old)
    p = run_cli(["run", "--restart", part, "--quiet"])
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def test_obstacle_restart_equals_uninterrupted(tmp_path):
    """obstacle.csv is appended at each checkpoint as diagnostics.csv is; a restart from
    the checkpoint of step 18 with the file at step 21 cuts it back to 18 rows."""
    args = ["run", "obstacle_cylinder", "domain.nx=100", "domain.ny=20", "time.steps=30",
            "output.checkpoint=7", "output.plots=false", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    assert run_cli(args + ["--out", part, "--stop-after", "17"]).returncode == 143
    with h5py.File(part / "checkpoint.h5") as f:
        assert "history" not in f["obstacle"].attrs
    import shutil
    assert run_cli(["run", "--restart", part, "--quiet", "--stop-after", "1"]).returncode \
        == 143
    shutil.copy(part / "checkpoint.h5", tmp_path / "at18.h5")
    assert run_cli(["run", "--restart", part, "--quiet", "--stop-after", "3"]).returncode \
        == 143
    assert len((part / "obstacle.csv").read_text().splitlines()) == 1 + 21
    shutil.copy(tmp_path / "at18.h5", part / "checkpoint.h5")
    p = run_cli(["run", "--restart", part, "--quiet"])
    assert p.returncode == 0, p.stderr
    with h5py.File(full / "fields_final.h5") as fa, h5py.File(part / "fields_final.h5") as fb:
        for k in ("u", "v", "p"):
            assert np.array_equal(fa[k][...], fb[k][...]), k
    assert (full / "obstacle.csv").read_text() == (part / "obstacle.csv").read_text()
