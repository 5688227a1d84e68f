"""Bad input at the edges: one clear line on stderr, exit 2, nothing written.

One test per class of input that used to get past validation: scene bytes that are not
UTF-8, deep nesting, integers beyond Python's digit limit or a float's range, subnormal
numbers, NUL characters and over-long names, NaN/inf in lists and in keys that took inf,
booleans in number lists, a scene name that leaves the results folder, point files (the
``.npy`` format, beads outside the channel, absurd sizes) and invalid PETSc options.
"""
import contextlib
import io
import json
import os
import time
from types import SimpleNamespace

import numpy as np
import pytest
import tomllib

from clot_petsc import scene as sc
from clot_petsc.errors import SceneError
from conftest import run_cli


def cli(args, cwd=None):
    """``python -m clot_petsc ARGS`` in this process (a refusal happens before anything is
    built, so this costs milliseconds where a subprocess costs a second)."""
    from clot_petsc.cli import main
    out, err, here = io.StringIO(), io.StringIO(), os.getcwd()
    os.chdir(cwd or here)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main([str(a) for a in args])
            except SystemExit as exc:
                rc = exc.code
    finally:
        os.chdir(here)
    return SimpleNamespace(returncode=rc, stdout=out.getvalue(), stderr=err.getvalue())


def refused(p, needle, out=None):
    """Assert the contract of a refusal: exit 2, one line naming ``needle``, no file."""
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    if out is not None:
        assert not out.exists()
    return lines[0]


def _run(tmp_path, *args, sub=False):
    """A 2-step run that is expected to be refused, in this process unless ``sub``."""
    out = tmp_path / "res"
    argv = ["run"] + [str(a) for a in args] + ["--out", out, "time.steps=2"]
    return (run_cli(argv) if sub else cli(argv)), out


def test_scene_bytes_not_utf8_even_in_a_comment(tmp_path):
    f = tmp_path / "s.toml"
    f.write_bytes(b'[scene]\nname = "x"\n# caf\xe9 au lait\n[flow]\nRe = 100.0\n')
    p, out = _run(tmp_path, f, sub=True)
    line = refused(p, "not UTF-8", out)
    assert "line 3" in line and "0xe9" in line


def test_arrays_nested_very_deep(tmp_path):
    for n in (6, 5000):
        f = tmp_path / f"deep{n}.toml"
        f.write_text("[clot]\nvertices = " + "[" * n + "1" + "]" * n + "\n")
        p, out = _run(tmp_path, f)
        refused(p, "nested", out)
    p, out = _run(tmp_path, "channel_quick", "clot.centers=" + "[" * 3000 + "]" * 3000)
    refused(p, "nested too deep", out)


def test_integers_beyond_the_digit_limit_or_a_float(tmp_path):
    f = tmp_path / "huge.toml"
    f.write_text("[time]\nsteps = " + "9" * 5000 + "\n")
    p, out = _run(tmp_path, f)
    refused(p, "4300 digits", out)
    p, out = _run(tmp_path, "channel_quick", "time.steps=" + "9" * 5000)
    refused(p, "4300 digits", out)
    # accepted by the schema's type, then too large for the float every model uses
    for key, needle in (("domain.lx", "1e+30"), ("domain.nx", "2147483647"),
                        ("time.steps", "2147483647"), ("time.steps", "integer")):
        value = "1" + "0" * 400 if needle != "integer" else "1e300"
        p, out = _run(tmp_path, "channel_quick", f"{key}={value}")
        line = refused(p, key, out)
        assert needle in line and len(line) < 300


@pytest.mark.parametrize("override", ["flow.Re=5e-324", "domain.lx=5e-324",
                                      "time.dt=1e-310", "units.mu=2e-308"])
def test_subnormal_numbers_refused_before_a_division(tmp_path, override):
    p, out = _run(tmp_path, "clot_quick", override)
    line = refused(p, override.split("=")[0], out)
    assert "1e-30" in line          # the allowed range is named


def test_nul_characters_and_overlong_names_and_paths(tmp_path):
    for override, key in (('scene.name="a\\u0000b"', "scene.name"),
                          ("scene.name=" + "n" * 300, "scene.name"),
                          ('output.dir="res\\u0000x"', "output.dir"),
                          ("output.dir=" + "d" * 300, "output.dir"),
                          ('clot.points_file="p\\u0000.npy"', "clot.points_file"),
                          ('scene.description="two\\nlines"', "scene.description")):
        p, out = _run(tmp_path, "clot_quick", override)
        refused(p, key, out)
    # a scene argument too long for the file system is a one-line error too
    p = cli(["check", "x" * 5000 + ".toml"])
    refused(p, "scene")


@pytest.mark.parametrize("override", [
    "clot.vertices=[[0.8, 0.0], [1.0, nan], [1.2, 0.0]]",
    "clot.vertices=[[0.8, 0.0], [inf, 0.3], [1.2, 0.0]]",
    "clot.centers=[1.0, nan]",
    "lysis.rate_per_s=inf", "lysis.stretch_factor=inf", "clot.interior_spacing=inf",
    "flow.pulse_amplitude=inf", "clot.snap_ratio=nan"])
def test_nan_and_inf_in_lists_and_in_keys_that_took_inf(tmp_path, override):
    p, out = _run(tmp_path, "clot_quick", "clot.shape=polygon", override)
    refused(p, override.split("=")[0], out)


def test_booleans_in_number_lists(tmp_path):
    for override in ("output.snapshots=[100, true]", "clot.centers=[1.0, true]",
                     "clot.vertices=[[0.8, 0], [1.0, true], [1.2, 0]]"):
        p, out = _run(tmp_path, "clot_quick", override)
        refused(p, override.split("=")[0], out)


def test_resolved_scene_writes_toml_that_reads_back():
    """Every built-in scene, and strings with quotes, backslashes, unicode: to_toml reads
    back to the same scene (a run can always be restarted from its scene.toml)."""
    for name, _ in sc.builtin_scenes():
        s = sc.resolve(name)
        assert tomllib.loads(sc.to_toml(s)) == s, name
    s = sc.resolve("clot_quick", ['scene.description="a \\"q\\" \\\\ back, \u00e9\u4e2d"',
                                  "clot.shape=polygon",
                                  "clot.vertices=[[0.8, 0], [1, 0.3], [1.2, 0]]",
                                  "output.snapshots=[10, 20]"])
    assert tomllib.loads(sc.to_toml(s)) == s
    # the round trip is part of validation: a value TOML cannot hold is refused
    s["scene"]["description"] = "\ud800"
    with pytest.raises(SceneError, match="TOML"):
        sc.validate(s)


def test_scene_name_cannot_walk_out_of_the_results_folder(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    for name in ("../..", "..", "a/../../b", "/etc"):
        p = cli(["run", "channel_quick", f'scene.name="{name}"', "time.steps=2"], cwd=work)
        refused(p, "scene.name")
    p = cli(["run", "channel_quick", 'output.dir="../escape"', "time.steps=2"], cwd=work)
    refused(p, "output.dir")
    assert not any(work.iterdir()) and sorted(tmp_path.iterdir()) == [work]


def _beads(dx=0.0, dy=0.0):
    rows = [(0.8 + 0.05 * k, 0.0, 2) for k in range(9)]
    rows += [(1 + 0.2 * np.cos(t), 0.2 * np.sin(t), 1) for t in np.linspace(0.1, 3.04, 20)]
    rows += [(0.9 + 0.2 * k / 3, 0.08, 0) for k in range(4)]
    return np.array(rows) + [dx, dy, 0]


def test_points_file_npy_and_text_are_read(tmp_path):
    np.save(tmp_path / "b.npy", _beads())
    np.savetxt(tmp_path / "b.csv", _beads(), delimiter=",", header="x,y,kind", comments="")
    for f in ("b.npy", "b.csv"):
        p = cli(["check", "clot_quick", "clot.shape=points",
                 f"clot.points_file={tmp_path / f}"])
        assert p.returncode == 0, p.stderr
        assert "about 33 beads" in p.stdout
    out = tmp_path / "run"
    p = run_cli(["run", "clot_quick", "clot.shape=points", f"clot.points_file={tmp_path}/b.npy",
                 "time.steps=2", "output.plots=false", "--quiet", "--out", out])
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "summary.json").read_text())["steps"] == 2


@pytest.mark.parametrize("dx,dy,needle", [(4.0, 0, "outflow"), (-0.75, 0, "inflow"),
                                          (0, -0.01, "below the wall"),
                                          (0, 0.8, "upper wall")])
def test_beads_outside_the_channel_refused_before_anything_is_written(tmp_path, dx, dy,
                                                                      needle):
    np.save(tmp_path / "b.npy", _beads(dx, dy))
    p, out = _run(tmp_path, "clot_quick", "clot.shape=points",
                  f"clot.points_file={tmp_path}/b.npy")
    refused(p, needle, out)
    p = cli(["check", "clot_quick", "clot.shape=points", f"clot.points_file={tmp_path}/b.npy"])
    refused(p, needle)


def test_markers_per_edge_out_of_range_refused():
    for bad in ("0", "65", "2.5"):
        p = cli(["check", "clot_quick", f"clot.markers_per_edge={bad}"])
        refused(p, "clot.markers_per_edge")
    for bad in ("-0.01", "inf"):
        p = cli(["check", "clot_quick", f"clot.snap_length={bad}"])
        refused(p, "clot.snap_length")


def test_bad_point_files(tmp_path):
    bad = {"pickle.npy": None, "nan.npy": np.array([[1.0, np.nan, 0]] * 4),
           "kind.npy": _beads() * [1, 1, 3], "shape.npy": _beads()[:, :2]}
    for name, arr in bad.items():
        if arr is None:
            np.save(tmp_path / name, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        else:
            np.save(tmp_path / name, arr)
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00garbage")
    (tmp_path / "empty.csv").write_bytes(b"")
    for name in list(bad) + ["bin.txt", "empty.csv"]:
        p, out = _run(tmp_path, "clot_quick", "clot.shape=points",
                      f"clot.points_file={tmp_path / name}")
        refused(p, "network:", out)


def test_absurd_sizes_refused_up_front_against_the_memory_estimate(tmp_path):
    t = time.time()
    p, out = _run(tmp_path, "clot_quick", "clot.n_boundary=1e8")
    line = refused(p, "GiB per rank", out)
    assert "available" in line and time.time() - t < 30
    p, out = _run(tmp_path, "channel_quick", "domain.nx=2000000", "domain.ny=2000000")
    refused(p, "memory", out)
    # check reports it and says run would refuse it
    p = cli(["check", "clot_quick", "clot.n_boundary=1e8"])
    assert p.returncode == 0 and "WARNING: memory" in p.stdout


#: the first solve's pressure KSP gives up after one iteration and says so: accepted
#: when the solver is set up, refused at the first solve
FIRST_SOLVE = ["-pressure_ksp_type", "cg", "-pressure_pc_type", "none",
               "-pressure_ksp_max_it", "1", "-pressure_ksp_error_if_not_converged"]


@pytest.mark.parametrize("scene,opts,needle", [
    ("channel_quick", ["-pressure_ksp_type", "nosuch"], "KSP type nosuch"),
    ("channel_quick", ["-velocity_pc_type", "hypre", "-velocity_pc_hypre_type", "xyz"], "xyz"),
    ("channel_quick", ["-pressure_ksp_rtol", "abc"], "abc"),
    # at the solvers' set-up (a direct solver's factorisation package)
    ("channel_quick", ["solver.velocity=direct", "-velocity_pc_factor_mat_solver_type",
                       "nonsense"], "solver type nonsense"),
    ("clot_quick", ["-clot_pc_type", "nonsense"], "PC type nonsense"),
    # the interior beads' SNES factorises steps into the run: tried up front
    ("clot_quick", ["-clot_pc_factor_mat_solver_type", "nonsense"], "solver type nonsense"),
    # at the first solve: the run's files are taken away again
    ("channel_quick", FIRST_SOLVE, "at the first solve"),
])
def test_invalid_petsc_options_one_line(tmp_path, scene, opts, needle):
    p, out = _run(tmp_path, scene, *opts, sub=True)
    refused(p, needle, out)
    assert sorted(tmp_path.iterdir()) == []


def test_petsc_error_at_the_first_solve_leaves_a_folder_as_it_was(tmp_path):
    """A folder that existed (with a file of the user's) is left exactly as it was."""
    out = tmp_path / "res"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    p = run_cli(["run", "channel_quick", "time.steps=2", "--out", out] + FIRST_SOLVE)
    refused(p, "KSPSolve has not converged")
    assert sorted(os.listdir(out)) == ["notes.txt"]


def test_invalid_clot_petsc_option_one_line(tmp_path):
    p, out = _run(tmp_path, "clot_quick", "-clot_snes_type", "nosuch", sub=True)
    refused(p, "-clot_", out)


@pytest.mark.mpi
@pytest.mark.parametrize("args,needle", [
    (["points"], "outflow"),
    (["-pressure_ksp_type", "nosuch"], "KSP type nosuch"),
    (["solver.velocity=direct", "-velocity_pc_factor_mat_solver_type", "nonsense"],
     "solver type nonsense"),
    (["-clot_pc_type", "nonsense"], "PC type nonsense"),
    (FIRST_SOLVE, "at the first solve"),
])
def test_bad_points_and_petsc_options_on_two_ranks(tmp_path, args, needle):
    """On 2 ranks the refusal is exactly one line on stderr too (run/mpiexec silences
    OpenMPI's banner), exit 2, and nothing written: not even the results folder."""
    if args == ["points"]:
        np.save(tmp_path / "b.npy", _beads(4.0, 0))
        args = ["clot.shape=points", f"clot.points_file={tmp_path}/b.npy"]
    out = tmp_path / "res"
    p = run_cli(["run", "clot_quick", "time.steps=2", "--out", out] + args, n=2)
    refused(p, needle, out)
