"""The command line: runs, outputs, PETSc options, and one-line errors for bad input."""
import json

import h5py
import numpy as np
import pytest

from clot_petsc import scene as sc
from conftest import run_cli, same_on_one_and_two_ranks


def test_scenes_lists_builtins():
    p = run_cli(["scenes"])
    assert p.returncode == 0
    for name, _ in sc.builtin_scenes():
        assert name in p.stdout


@pytest.mark.parametrize("name", [n for n, _ in sc.builtin_scenes()])
def test_check_every_builtin_scene(name):
    p = run_cli(["check", name])
    assert p.returncode == 0, p.stderr
    assert "[domain]" in p.stdout and "advective CFL" in p.stdout


def test_run_writes_fields_and_summary(tmp_path):
    out = tmp_path / "r"
    p = run_cli(["run", "channel_quick", "time.steps=20", "--out", out, "--quiet"])
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == 20 and s["max_divergence"] < 1e-10
    with h5py.File(out / "fields_final.h5") as f:
        assert f["u"].shape == (12, 60) and f.attrs["step"] == 20
        assert "time.steps" not in f.attrs["scene"] and "steps = 20" in f.attrs["scene"]
    assert "steps = 20" in (out / "scene.toml").read_text()


def test_petsc_options_reach_the_solvers(tmp_path):
    p = run_cli(["run", "channel_quick", "time.steps=3", "--out", tmp_path / "r",
                 "-pressure_ksp_type", "cg", "-pressure_pc_type", "jacobi",
                 "-pressure_ksp_view"])
    assert p.returncode == 0, p.stderr
    assert "type: cg" in p.stdout and "type: jacobi" in p.stdout


@pytest.mark.mpi
def test_two_ranks_write_the_same_fields_as_one(tmp_path):
    args = ["run", "channel_quick", "time.steps=30", "--quiet", "time.scheme=ab2cn"]
    p1 = run_cli(args + ["--out", tmp_path / "one"])
    p2 = run_cli(args + ["--out", tmp_path / "two"], n=2)
    assert p1.returncode == 0 and p2.returncode == 0, p2.stderr
    with h5py.File(tmp_path / "one" / "fields_final.h5") as a, \
            h5py.File(tmp_path / "two" / "fields_final.h5") as b:
        for k in ("u", "v", "p", "u_cell", "v_cell"):
            assert np.allclose(a[k][...], b[k][...], rtol=0, atol=1e-12), k


BAD = [
    (["domain.nx=0"], "domain.nx"),
    (["domain.nx=-5"], "domain.nx"),
    (["flow.Re=0"], "flow.Re"),
    (["flow.Re=-100"], "flow.Re"),
    (["time.dt=0"], "time.dt"),
    (["time.dt=-1e-3"], "time.dt"),
    (["domain.lx=0"], "domain.lx"),
    (["domain.lx=-2"], "domain.lx"),
    (["flow.inflow=parabolic"], "flow.inflow"),
    (["flow.Rey=100"], "did you mean 'Re'"),
    (["flwo.Re=100"], "did you mean 'flow'"),
    (["time.steps=1.5"], "time.steps"),
    (["time.scheme=rk4"], "time.scheme"),
    (["clot.embolus_min_area=-1"], "clot.embolus_min_area"),
]


@pytest.mark.parametrize("overrides,needle", BAD)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, overrides, needle):
    out = tmp_path / "res"
    p = run_cli(["run", "channel_quick", "--out", out] + overrides)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists()


def test_bad_scene_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[domain]\nnx = 10\nlx = \n")
    p = run_cli(["run", bad, "--out", tmp_path / "r"])
    assert p.returncode == 2 and "malformed TOML" in p.stderr
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("[domain]\nnxx = 10\n")
    p = run_cli(["run", unknown, "--out", tmp_path / "r"])
    assert p.returncode == 2 and "did you mean 'nx'" in p.stderr
    assert not (tmp_path / "r").exists()
    p = run_cli(["run", "no_such_scene"])
    assert p.returncode == 2 and "no such file or built-in scene" in p.stderr


def test_split_petsc_args():
    from clot_petsc.cli import split_petsc_args
    ours, petsc = split_petsc_args(["run", "x", "-log_view", "-ksp_rtol", "1e-3",
                                    "flow.Re=5", "--quiet", "-a", "-5"])
    assert ours == ["run", "x", "flow.Re=5", "--quiet"]
    assert petsc == ["-log_view", "-ksp_rtol", "1e-3", "-a", "-5"]


@pytest.mark.mpi
def test_bad_input_on_two_ranks_exits_2():
    p = run_cli(["run", "channel_quick", "flow.Re=-1"], n=2)
    assert p.returncode == 2 and p.stderr.count("flow.Re") == 1


@pytest.mark.mpi
def test_clot_straddling_ranks_same_on_two_ranks_as_one(tmp_path):
    """clot_quick with the clot centred on x = 2.5, the boundary between the 2 ranks."""
    args = ["run", "clot_quick", "clot.cx=2.5", "time.steps=25", "flow.inflow=poiseuille",
            "--quiet"]
    a, b = same_on_one_and_two_ranks(tmp_path, args)
    assert a["beads"][:, 0].min() < 2.5 < a["beads"][:, 0].max()
    # the diagnostics time series and event log are in the HDF5 file too
    cols = [c.decode() for c in b["diagnostics_columns"]]
    assert b["diagnostics"].shape == (25, len(cols)) and cols[0] == "step"
    keep = [k for k, c in enumerate(cols) if c != "snes_residual"]  # below tolerance: noise
    # each column to 1e-8 of its size (a component near zero, e.g. force_y, carries the
    # interior equilibrium's SNES tolerance through the force corrections)
    da, db = a["diagnostics"][:, keep], b["diagnostics"][:, keep]
    assert np.all(np.abs(da - db) <= 1e-8 * np.abs(da).max(axis=0) + 1e-12)
    assert bytes(b["events_json"]).decode().startswith("[")
    d1 = (tmp_path / "one" / "diagnostics.csv").read_text().splitlines()
    d2 = (tmp_path / "two" / "diagnostics.csv").read_text().splitlines()
    assert len(d1) == len(d2) == 26


@pytest.mark.parametrize("overrides,needle", [
    (["clot.cx=0.1"], "inflow"),
    (["clot.cx=4.9"], "outflow"),
    (["clot.b=0.99"], "upper wall"),
    (["clot.n_boundary=10", "clot.marker_spacing=0", "clot.markers_per_edge=1"],
     "n_boundary"),
    (["clot.kernel=gauss"], "clot.kernel"),
    (["clot.coupling=semi"], "clot.coupling"),
])
def test_bad_clot_input(tmp_path, overrides, needle):
    out = tmp_path / "res"
    p = run_cli(["run", "clot_quick", "--out", out] + overrides)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists()


def test_flow_only_scene_builds_no_clot_machinery():
    """A flow-only run imports no clot, IB or SNES code (model only what a scene needs)."""
    code = ("import sys; from clot_petsc import scene as sc; "
            "from clot_petsc.simulation import Simulation; "
            "s = Simulation(sc.resolve('channel_quick', ['time.steps=2'])); s.step(); "
            "bad = [m for m in sys.modules if m.startswith(('clot_petsc.clot', "
            "'clot_petsc.ib', 'clot_petsc._bonds', 'clot_petsc._ib'))]; "
            "print('LOADED', bad); assert not bad and s.clot is None")
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


def test_plot_remakes_figures_from_saved_results(tmp_path):
    out = tmp_path / "r"
    p = run_cli(["run", "clot_quick", "time.steps=30", "output.snapshots=[10,20]",
                 "output.plots=false", "--out", out, "--quiet"])
    assert p.returncode == 0, p.stderr
    assert not list(out.glob("*.png"))
    p = run_cli(["plot", out])
    assert p.returncode == 0, p.stderr
    for name in ("snapshots.png", "boundary_speed.png", "bonds_emboli.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert sorted(q.name for q in out.glob("fields_0*.h5")) == ["fields_000010.h5",
                                                                "fields_000020.h5"]
    p = run_cli(["plot", out, "--gif"])
    assert p.returncode == 0 and (out / "clot.gif").read_bytes()[:6] == b"GIF89a"
    p = run_cli(["plot", tmp_path])
    assert p.returncode == 2 and "not a results directory" in p.stderr


def test_xdmf_points_at_existing_datasets(tmp_path):
    """results.xdmf: one time per saved file; every HDF reference resolves with its shape."""
    import xml.etree.ElementTree as ET
    out = tmp_path / "r"
    p = run_cli(["run", "clot_quick", "time.steps=25", "output.snapshots=[10,20]",
                 "output.plots=false", "--out", out, "--quiet"])
    assert p.returncode == 0, p.stderr
    root = ET.parse(out / "results.xdmf").getroot()
    times = [float(t.get("Value")) for t in root.iter("Time")]
    assert times == pytest.approx([0.010, 0.020, 0.025])
    refs = [d for d in root.iter("DataItem") if d.get("Format") == "HDF"]
    assert len(refs) >= 3 * 5
    for d in refs:
        fname, dset = d.text.strip().split(":")
        with h5py.File(out / fname) as f:
            dims = tuple(int(x) for x in d.get("Dimensions").split())
            # (the fluid's attributes are one layer of a 3-D mesh: a leading 1)
            shape = f[dset].shape
            assert dims[len(dims) - len(shape):] == shape and np.prod(dims) == f[dset].size, \
                (fname, dset)
    polylines = [t for t in root.iter("Topology") if t.get("TopologyType") == "Polyline"]
    assert len(polylines) == 3 and int(polylines[0].get("NumberOfElements")) > 100


@pytest.mark.mpi
def test_error_on_one_rank_stops_all_ranks(tmp_path):
    """An exception on rank 1 alone must end the job, not leave rank 0 waiting forever."""
    import os
    import subprocess
    import sys
    from conftest import ROOT
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", "2", sys.executable,
           str(ROOT / "tests" / "fault_run.py"), "1:5", "run", "clot_quick",
           "time.steps=2000", "--quiet", "--out", str(tmp_path / "r")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ), cwd=ROOT)
    assert p.returncode != 0
    assert "injected fault on rank 1 at step 5" in p.stderr


@pytest.mark.mpi
def test_blow_up_stops_with_diagnostic_and_keeps_checkpoint(tmp_path):
    """The thesis's explicit coupling at factor 1e5: stop, say where, exit non-zero."""
    out = tmp_path / "r"
    p = run_cli(["run", "clot_quick", "clot.coupling=explicit", "flow.inflow=poiseuille",
                 "time.steps=200", "output.checkpoint=1", "--out", out, "--quiet"], n=2)
    assert p.returncode == 1
    msg = [ln for ln in p.stderr.splitlines() if "run stopped" in ln]
    assert len(msg) == 1 and "step" in msg[0]
    # (where it blows up first: a marker past a wall, or the interior's equilibrium)
    assert any(w in msg[0] for w in ("left the channel", "beyond the grid edge",
                                     "equilibrium failed")), msg[0]
    assert "has blown up" in msg[0] or "equilibrium failed" in msg[0]
    assert (out / "checkpoint.h5").exists() and not (out / "fields_final.h5").exists()
    assert "stopped" in (out / "summary.json").read_text()
    assert (out / "diagnostics.csv").exists()


def test_step_beyond_predicted_limit_is_refused(tmp_path):
    out = tmp_path / "r"
    p = run_cli(["run", "channel_quick", "time.dt=0.1", "--out", out])
    assert p.returncode == 2 and not out.exists()
    assert "advective CFL 1.80 > 1" in p.stderr and "dt <= 0.0556" in p.stderr
    p = run_cli(["run", "channel_quick", "time.dt=0.1", "time.check_stability=false",
                 "time.steps=3", "--out", out, "--quiet"])
    assert p.returncode == 0, p.stderr


def test_explicit_coupling_beyond_limit_warned_with_numbers(tmp_path):
    p = run_cli(["check", "clot_quick", "clot.coupling=explicit"])
    assert p.returncode == 0 and "-> UNSTABLE" in p.stdout
    p = run_cli(["check", "clot_quick", "clot.coupling=explicit", "clot.stiffness_factor=10"])
    assert "-> UNSTABLE" not in p.stdout
    p = run_cli(["run", "clot_quick", "clot.coupling=explicit", "time.steps=1",
                 "--out", tmp_path / "r", "--quiet"])
    assert "beyond its predicted limit" in p.stderr


def test_crank_nicolson_at_a_large_viscous_number_warned_with_numbers(tmp_path):
    over = ["flow.Re=1", "time.dt=0.01", "time.steps=1", "--out", tmp_path / "r", "--quiet"]
    p = run_cli(["run", "clot_quick", "time.scheme=ab2cn", *over])
    assert p.returncode == 0 and "dt / (Re h^2) = 4 > 1" in p.stderr, p.stderr
    p = run_cli(["run", "clot_quick", "time.scheme=chorin", *over[:-3], "--out",
                 tmp_path / "c", "--quiet"])
    assert p.returncode == 0 and "Re h^2" not in p.stderr


@pytest.mark.mpi
def test_many_boundary_beads_split_marker_product_same_on_two_ranks(tmp_path):
    """300 boundary beads (>= SPLIT_FROM): the dense marker-space product is split by rows
    across the ranks and gathered, and the end-of-step velocity interpolated; the clot and
    the flow must still be those of one rank."""
    from clot_petsc.ib.lagged import SPLIT_FROM
    assert 300 >= SPLIT_FROM
    args = ["run", "clot_quick", "clot.cx=2.5", "clot.n_boundary=300", "domain.nx=200",
            "domain.ny=40", "time.steps=6", "flow.inflow=poiseuille", "--quiet"]
    a, _ = same_on_one_and_two_ranks(tmp_path, args)
    assert np.count_nonzero(a["bead_kind"] == 1) >= SPLIT_FROM
