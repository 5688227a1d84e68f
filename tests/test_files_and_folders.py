"""Results folders and the file system: every problem is one line, and nothing is lost.

A path that cannot be a folder, a folder that holds an earlier run or is in use by a
running job: exit 2 before anything is written.  A disk that fills during the run: exit 1
with one line on every rank count, no torn or temporary file left, the last checkpoint
intact.  The full disk and the read-only folder are real: a small tmpfs (skipped where
this process may not mount one).
"""
import os
import signal
import subprocess
import sys
import time

import h5py
import pytest

from conftest import ROOT, run_cli

SIGNALS = ROOT / "tests" / "test_signals.py"   # run as a script: slow steps (see there)


def cli(args, capsys):
    """``python -m clot_petsc ARGS`` in this process; (exit status, stderr lines)."""
    from clot_petsc.cli import main
    capsys.readouterr()
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err.strip().splitlines()


def one_line(lines, needle):
    assert len(lines) == 1 and needle in lines[0], lines
    return lines[0]


@pytest.fixture
def mount(tmp_path):
    """``mount(options)``: a fresh tmpfs with those options; unmounted afterwards."""
    made = []

    def make(options):
        d = tmp_path / f"mnt{len(made)}"
        d.mkdir()
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(d)],
                           capture_output=True, text=True)
        if p.returncode:
            pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
        made.append(d)
        return d
    yield make
    for d in made:
        subprocess.run(["umount", "-l", str(d)], capture_output=True)


# --------------------------------------------------------------------------- paths
def test_out_is_a_file_or_under_a_file(tmp_path, capsys):
    f = tmp_path / "notes.txt"
    f.write_text("mine\n")
    rc, lines = cli(["run", "channel_quick", "--out", f], capsys)
    assert rc == 2 and one_line(lines, "is a file, not a folder")
    rc, lines = cli(["run", "channel_quick", "--out", f / "sub" / "r"], capsys)
    assert rc == 2 and one_line(lines, f"{f} is a file, so no folder can be made in it")
    assert f.read_text() == "mine\n" and sorted(os.listdir(tmp_path)) == ["notes.txt"]


def test_read_only_folder(mount, capsys):
    ro = mount("ro,size=64k")
    rc, lines = cli(["run", "channel_quick", "--out", ro / "r"], capsys)
    assert rc == 2 and one_line(lines, "cannot write there (Read-only file system)")
    rc, lines = cli(["run", "channel_quick", "--out", ro], capsys)
    assert rc == 2 and one_line(lines, "cannot write there (Read-only file system)")
    assert os.listdir(ro) == []


def test_disk_full_before_the_run_leaves_no_folder(mount, capsys):
    """A disk with no room even for the lock file's line: one line, exit 2, and the
    folders the run would have made are not left behind."""
    disk = mount("size=64k")
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        with pytest.raises(OSError):
            while True:
                os.write(fd, b"x" * 4096)
    finally:
        os.close(fd)
    rc, lines = cli(["run", "channel_quick", "--quiet", "--out", disk / "a" / "b"], capsys)
    assert rc == 2 and one_line(lines, "No space left on device")
    assert sorted(os.listdir(disk)) == ["filler"]


@pytest.mark.mpi
def test_unusable_folder_on_two_ranks_is_one_line(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("mine\n")
    p = run_cli(["run", "channel_quick", "--out", f / "r"], n=2)
    assert p.returncode == 2 and one_line(p.stderr.strip().splitlines(), "is a file")


# --------------------------------------------------------------------------- full disk
@pytest.mark.parametrize("ranks", [None, pytest.param(2, marks=pytest.mark.mpi)])
def test_full_disk_stops_with_one_line_and_keeps_the_checkpoint(mount, ranks):
    disk = mount("size=600k")
    out = disk / "r"
    p = run_cli(["run", "clot_quick", "time.steps=60", "output.interval=2",
                 "output.checkpoint=3", "output.plots=false", "--quiet", "--out", out],
                n=ranks, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 1, p.stderr
    line = one_line(lines, "No space left on device")
    assert line.startswith("clot_petsc: cannot write: "), line
    names = os.listdir(out)
    assert not [n for n in names if n.endswith(".tmp")], names   # no torn temporary
    assert "fields_final.h5" not in names
    for name in names:                                          # whatever is there is whole
        if name.endswith(".h5"):
            with h5py.File(out / name, "r") as f:
                assert len(f.keys()) > 0
    assert "checkpoint.h5" in names


# --------------------------------------------------------------------------- reuse
def test_reused_folder_is_refused_then_overwritten_on_request(tmp_path, capsys):
    out = tmp_path / "r"
    args = ["run", "channel_quick", "time.steps=4", "output.interval=2", "--quiet",
            "--out", out]
    assert cli(args, capsys)[0] == 0
    (out / "notes.txt").write_text("mine\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, lines = cli(["run", "channel_quick", "time.steps=3", "--quiet", "--out", out], capsys)
    line = one_line(lines, "already holds a run")
    assert rc == 2 and "--overwrite" in line and "--restart" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    rc, _ = cli(["run", "channel_quick", "time.steps=3", "--quiet", "--overwrite",
                 "--out", out], capsys)
    assert rc == 0
    names = sorted(os.listdir(out))
    assert "fields_000002.h5" not in names            # the earlier run's files are gone
    assert (out / "notes.txt").read_text() == "mine\n"  # the user's are not
    xdmf = (out / "results.xdmf").read_text()
    assert "fields_000002" not in xdmf and xdmf.count("<Time ") == 1


def test_folder_in_use_by_a_running_job(tmp_path, capsys):
    """A run holds its folder: a second run into it (with --overwrite or not) and a sweep
    case of the same name are refused or left to it; the first run is unharmed."""
    sw = tmp_path / "sw"
    out = sw / "clot_quick__steps-3"
    proc = subprocess.Popen([sys.executable, str(SIGNALS), "0.3", "run", "clot_quick",
                             "time.steps=400", "output.plots=false", "--quiet", "--out",
                             str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while not (out / "scene.toml").exists() and time.time() < deadline:
            time.sleep(0.05)
        for extra in ([], ["--overwrite"]):
            rc, lines = cli(["run", "channel_quick", "--quiet", "--out", out] + extra, capsys)
            line = one_line(lines, "is in use by another run (pid ")
            assert rc == 2 and f"pid {proc.pid} " in line
        from clot_petsc.sweep import run_sweep
        rows = run_sweep(["clot_quick"], ["time.steps=3"], ["output.plots=false"], sw, 0)
        assert rows[0]["stopped"] == "in use by another job"
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert (out / "checkpoint.h5").exists()


def test_only_the_final_fields_file_carries_the_diagnostics(tmp_path, capsys):
    """The time series is in diagnostics.csv as the run goes; a copy of it in every
    fields file would make a long run's output grow with the square of its steps.  The
    intermediate files carry the clot's state and its events, fields_final.h5 the whole
    series (every row of diagnostics.csv)."""
    out = tmp_path / "run"
    rc, err = cli(["run", "clot_quick", "time.steps=20", "output.interval=10",
                   "output.plots=false", "--out", out, "--quiet"], capsys)
    assert rc == 0, err
    with h5py.File(out / "fields_000010.h5") as f:
        assert "diagnostics" not in f and {"beads", "bonds", "events_json"} <= set(f)
    rows = (out / "diagnostics.csv").read_text().splitlines()
    with h5py.File(out / "fields_final.h5") as f:
        assert f["diagnostics"].shape == (20, len(rows[0].split(","))) and len(rows) == 21
        assert [c.decode() for c in f["diagnostics_columns"]] == rows[0].split(",")
