"""Restarts that cannot go on are refused with one line and exit 2, nothing written; one
with nothing left to do says so."""
import json
import shutil

import h5py
import pytest

from conftest import run_cli


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A clot_quick run of 20 steps stopped after step 5 (checkpoint at step 5)."""
    out = tmp_path_factory.mktemp("restart") / "r"
    p = run_cli(["run", "clot_quick", "time.steps=20", "output.plots=false", "--quiet",
                 "--stop-after", "5", "--out", out])
    assert p.returncode == 143, p.stderr
    return out


@pytest.fixture
def run_dir(stopped, tmp_path):
    d = tmp_path / "r"
    shutil.copytree(stopped, d)
    return d


def listing(d):
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


def cli(args, capsys=None, n=None):
    """``python -m clot_petsc ARGS``: in this process with ``capsys`` (fast), else on
    ``n`` ranks; (exit status, stderr)."""
    if capsys is None:
        p = run_cli(args, n=n)
        return p.returncode, p.stderr
    from clot_petsc.cli import main
    capsys.readouterr()
    rc = main([str(a) for a in args])
    return rc, capsys.readouterr().err


def refused(d, needle, extra=(), n=None, capsys=None):
    """``run --restart d``: exit 2, one line holding ``needle``, the folder unchanged."""
    before = listing(d)
    rc, err = cli(["run", "--restart", d, "--quiet"] + list(extra), capsys, n)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert needle in lines[0] and lines[0].startswith("clot_petsc: error: restart: "), lines
    assert listing(d) == before
    return lines[0]


def test_truncated_checkpoint(run_dir, capsys):
    ck = run_dir / "checkpoint.h5"
    ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    refused(run_dir, "cannot be read as a checkpoint", capsys=capsys)


def test_corrupted_checkpoint(run_dir, capsys):
    """Bytes overwritten inside a grid array: its checksum catches it."""
    ck = run_dir / "checkpoint.h5"
    with h5py.File(ck) as f:
        offset = f["fluid/grid_u"].id.get_offset()
    data = bytearray(ck.read_bytes())
    data[offset + 100: offset + 164] = b"\x7f" * 64
    ck.write_bytes(bytes(data))
    refused(run_dir, "fails its checksum", capsys=capsys)


def test_corrupted_header(run_dir, capsys):
    ck = run_dir / "checkpoint.h5"
    data = bytearray(ck.read_bytes())
    data[0:8] = b"garbage!"
    ck.write_bytes(bytes(data))
    refused(run_dir, "cannot be read as a checkpoint", capsys=capsys)


def test_foreign_hdf5_file(run_dir, capsys):
    ck = run_dir / "checkpoint.h5"
    ck.unlink()
    with h5py.File(ck, "w") as f:
        f.create_dataset("temperature", data=[1.0, 2.0])
    refused(run_dir, "is not a clot_petsc checkpoint", capsys=capsys)


def test_negative_step_count(run_dir, capsys):
    with h5py.File(run_dir / "checkpoint.h5", "a") as f:
        f["fluid"].attrs["step_count"] = json.dumps(-3)
    refused(run_dir, "step count -3", capsys=capsys)


def test_scene_toml_edited_before_restart(run_dir, capsys):
    toml = run_dir / "scene.toml"
    text = toml.read_text()
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("Re ="))
    lines[i] = "Re = 123.0"
    toml.write_text("\n".join(lines) + "\n")
    msg = refused(run_dir, "was changed after its checkpoint", capsys=capsys)
    assert "flow.Re = 123.0" in msg


def test_scene_toml_may_change_steps_and_output(run_dir, capsys):
    """What a restart may change, it may change in the file too."""
    toml = run_dir / "scene.toml"
    text = toml.read_text().replace("steps = 20", "steps = 8")
    assert text != toml.read_text()
    toml.write_text(text)
    rc, err = cli(["run", "--restart", run_dir, "--quiet"], capsys)
    assert rc == 0, err
    assert json.loads((run_dir / "summary.json").read_text())["steps"] == 8


def test_fewer_steps_than_done(run_dir, capsys):
    refused(run_dir, "time.steps = 3 is fewer than the 5 steps", ["time.steps=3"], capsys=capsys)


def test_as_many_steps_as_done_writes_the_final_results(run_dir, capsys):
    rc, err = cli(["run", "--restart", run_dir, "time.steps=5"], capsys)
    assert rc == 0, err
    assert "nothing left to step" in err
    assert (run_dir / "fields_final.h5").exists()


def test_a_finished_run_is_left_alone(run_dir, capsys):
    assert cli(["run", "--restart", run_dir, "--quiet"], capsys)[0] == 0
    before = listing(run_dir)
    rc, err = cli(["run", "--restart", run_dir, "--quiet"], capsys)
    assert rc == 0 and "finished at step 20 already; nothing to do" in err
    assert listing(run_dir) == before


def test_petsc_options_refused_at_the_first_solve_of_a_restart(run_dir):
    """Options PETSc accepts at set-up and refuses at the restart's first solve: one
    line, exit 2, and the folder as it was (its scene.toml too)."""
    refused(run_dir, "at the first solve", ["time.steps=30", "-pressure_ksp_type", "cg",
                                            "-pressure_pc_type", "none",
                                            "-pressure_ksp_max_it", "1",
                                            "-pressure_ksp_error_if_not_converged"])


@pytest.mark.mpi
def test_bad_checkpoint_on_two_ranks_one_line(run_dir):
    ck = run_dir / "checkpoint.h5"
    ck.write_bytes(ck.read_bytes()[:1000])
    refused(run_dir, "cannot be read as a checkpoint", n=2)
    with h5py.File(ck, "w") as f:
        f.create_dataset("x", data=[1])
    refused(run_dir, "is not a clot_petsc checkpoint", n=2)


def test_diagnostics_that_lost_rows(run_dir, capsys):
    """The checkpoint counts its rows in diagnostics.csv: a file without them is refused
    (one line naming the file and what to do), as is a missing one."""
    diag = run_dir / "diagnostics.csv"
    diag.write_text("".join(diag.read_text().splitlines(True)[:4]))
    msg = refused(run_dir, "holds 3 complete rows, fewer than the 5 its checkpoint counts",
                  capsys=capsys)
    assert str(diag) in msg and "start the run again" in msg
    diag.unlink()
    refused(run_dir, "No such file or directory; its checkpoint counts 5 rows",
            capsys=capsys)
