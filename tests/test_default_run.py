"""The default scene (`make run`): it resolves, is physical, and a tiny run of it (a
coarser grid, a few steps) writes the wall-shear-stress and adhesion outputs."""
import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from clot_petsc import physical
from clot_petsc import scene as sc
from clot_petsc.cli import DEFAULT_SCENE
from conftest import ROOT, run_cli

TINY = ["domain.nx=100", "domain.ny=20", "clot.n_boundary=40", "time.steps=12",
        "output.interval=6", "output.progress=0"]


def test_default_scene_is_physical_and_the_makefile_runs_it():
    s = sc.resolve(DEFAULT_SCENE)
    assert physical.is_physical(s) and s["clot"]["enabled"]
    assert s["clot"]["modulus_Pa"] > 0 and s["clot"]["viscosity_Pa_s"] > 0
    assert 1.0 <= s["vessel"]["height_mm"] <= 10.0
    assert s["clot"]["stop_at_emboli"] >= 1
    make = (ROOT / "Makefile").read_text()
    assert re.search(rf"^SCENE \?= {DEFAULT_SCENE}$", make, re.M)
    assert "--gif" in make


def test_tiny_default_run_writes_wall_shear_stress_and_adhesion(tmp_path):
    out = tmp_path / "run"
    p = run_cli(["run", DEFAULT_SCENE, *TINY, "--out", out, "--quiet"])
    assert p.returncode == 0, p.stderr
    for name in ("wall_shear_stress.png", "wall_shear_stress.csv", "adhesion.png",
                 "stress.png"):
        assert (out / name).stat().st_size > 0, name
    with open(out / "diagnostics.csv") as f:
        rows = list(csv.DictReader(f))
    s = sc.resolve(DEFAULT_SCENE, TINY)
    rho, U, H = (s["blood"]["density_kg_m3"], s["flow"]["mean_velocity_m_s"],
                 s["vessel"]["height_mm"] * 1e-3)
    last = rows[-1]
    assert float(last["adhesion_x_N_per_m"]) == pytest.approx(
        float(last["adhesion_x"]) * rho * U * U * H, rel=1e-9)
    assert float(last["adhesion_x_N_per_m"]) > 0      # the flow pushes the clot downstream
    for c in ("transmitted_x", "transmitted_y", "wall_load_x", "wall_load_y"):
        assert float(last[c + "_N_per_m"]) == pytest.approx(
            float(last[c]) * rho * U * U * H, rel=1e-9)
    # the wall load is its three parts, and summary.json has its peak
    for c in "xy":
        assert float(last[f"wall_load_{c}"]) == pytest.approx(
            sum(float(last[f"{k}_{c}"]) for k in ("adhesion", "enclosed", "image")),
            rel=1e-12)
    peak = max(np.hypot(float(r["wall_load_x_N_per_m"]), float(r["wall_load_y_N_per_m"]))
               for r in rows)
    summary = json.loads((out / "summary.json").read_text())["clot"]
    assert summary["max_wall_load_N_per_m"] == pytest.approx(peak, rel=1e-12)
    with open(out / "wall_shear_stress.csv") as f:
        w = [r for r in csv.DictReader(f) if int(r["step"]) == 12]
    # at the inflow the profile is Poiseuille's, 6 mu U / H on both walls, in Pa, as the
    # estimator 2 u_0 / h reads the imposed parabola there: h / 2 low (tests/
    # test_wall_shear.py checks the developed flow against Poiseuille)
    tau = 6 * s["blood"]["viscosity_Pa_s"] * U / H * (1 - 0.5 / s["domain"]["ny"])
    assert float(w[0]["tau_lower_Pa"]) == pytest.approx(tau, rel=0.02)
    assert float(w[0]["tau_upper_Pa"]) == pytest.approx(tau, rel=0.02)
    assert np.isclose(float(w[-1]["x_mm"]), s["vessel"]["length_mm"])


def test_the_documented_default_run_sheds_a_true_embolus():
    """docs/default_run.md (bench/default_run.py, from a `make run`) records at least one
    embolus, and each is a piece of clot: several beads and at least the scene's smallest
    embolus size, which is above what any single bead of the network holds."""
    text = (ROOT / "docs" / "default_run.md").read_text()
    row = re.search(r"^\| emboli formed \| (\d+) \(beads each: ([\d, ]+); area each: "
                    r"([\d.e, -]+) mm\^2\) \|$", text, re.M)
    assert row, "docs/default_run.md has no 'emboli formed' row with beads and areas"
    n = int(row.group(1))
    beads = [int(b) for b in row.group(2).split(",")]
    areas = [float(a) for a in row.group(3).split(",")]
    assert n >= 1 and len(beads) == len(areas) == n
    s = sc.resolve(DEFAULT_SCENE)
    min_mm2 = s["clot"]["embolus_min_area_mm2"]
    assert min_mm2 == pytest.approx(0.031416)        # the physical default, not lowered
    assert all(b >= 2 for b in beads), beads
    assert all(a >= min_mm2 * (1 - 5e-3) for a in areas), areas   # 3 significant digits
    assert re.search(r"^\| first embolus .*\| step \d+, t = [\d.]+ ms \|$", text, re.M)
