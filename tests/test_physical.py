"""Scenes in physical units: the derived dimensionless view, its twin, the lattice map."""
import math
from pathlib import Path

import numpy as np
import pytest

from clot_petsc import physical as ph
from clot_petsc import scene as sc
from clot_petsc.errors import SceneError
from clot_petsc.units import Scales

PHYS, TWIN = "physical_clot_quick", "physical_clot_quick_dimensionless"
#: keys only a physical scene carries (at their defaults in the twin)
PHYS_KEYS = set(ph.PHYSICAL_ONLY) | {("vessel", "height_mm"), ("time", "cfl"),
                                      ("flow", "harmonics")} | \
    {("blood", k) for k in sc.SCHEMA["blood"]}


def solver_keys(scene):
    return {(s, k): v for s, t in scene.items() for k, v in t.items()
            if (s, k) not in PHYS_KEYS and s not in ("scene", "vessel", "blood")}


def test_twin_resolves_to_the_same_dimensionless_scene():
    a, b = sc.resolve(PHYS), sc.resolve(TWIN)
    ka, kb = solver_keys(a), solver_keys(b)
    diff = [k for k in ka if ka[k] != kb[k]]
    assert not diff, [(k, ka[k], kb[k]) for k in diff]


def test_derived_numbers_follow_from_the_physical_ones():
    s = sc.resolve(PHYS)
    H, U, rho, mu = 6e-3, 0.2, 1060.0, 3.5e-3
    E, etaE = 1000.0, 350.0
    assert s["flow"]["Re"] == pytest.approx(rho * U * H / mu, rel=1e-11)
    assert (s["domain"]["lx"], s["domain"]["ly"]) == (5.0, 1.0)
    assert (s["clot"]["cx"], s["clot"]["a"], s["clot"]["b"]) == (1.0, 0.3, 0.3)
    # what the clot builder computes from the resolved [units] and factor
    u = s["units"]
    sc_ = Scales.from_reynolds(s["flow"]["Re"], rho=u["rho"], mu=u["mu"], D=u["D"], Q=u["Q"],
                               kappa=u["kappa"], eta=u["eta"])
    assert sc_.L == pytest.approx(H, rel=1e-11) and sc_.U == pytest.approx(U, rel=1e-11)
    f = s["clot"]["stiffness_factor"]
    assert sc_.kappa_star(f) == pytest.approx(math.sqrt(3) / 2 * E / (rho * U * U), rel=1e-10)
    assert sc_.eta_star(f) == pytest.approx(math.sqrt(3) / 2 * etaE / (rho * U * H), rel=1e-10)
    # time: 5 ms at CFL 0.1 of the Poiseuille peak 1.5 U on h = H / 20
    T = H / U
    assert s["time"]["steps"] * s["time"]["dt"] * T == pytest.approx(0.005, rel=1e-10)
    assert s["time"]["dt"] * 1.5 / 0.05 <= 0.1 * (1 + 1e-9)
    # the default depth is the boundary bead spacing; the factor is 1 m / depth
    ds = sc.boundary_spacing(s["clot"]) * H
    assert f == pytest.approx(1.0 / ds, rel=1e-11)


def test_depth_cancels_for_a_continuum_modulus_but_not_for_bond_constants():
    a = sc.resolve(PHYS, ["vessel.depth_um=20"])
    b = sc.resolve(PHYS, ["vessel.depth_um=40"])
    ks = [Scales.from_reynolds(s["flow"]["Re"], **{k: s["units"][k] for k in
                                                    ("rho", "mu", "D", "Q", "kappa", "eta")})
          .kappa_star(s["clot"]["stiffness_factor"]) for s in (a, b)]
    assert ks[0] == pytest.approx(ks[1], rel=1e-10)
    assert b["units"]["kappa"] == pytest.approx(2 * a["units"]["kappa"], rel=1e-10)
    bond = ["clot.modulus_Pa=0", "clot.viscosity_Pa_s=0", "clot.bond_stiffness_N_m=0.013",
            "clot.bond_viscosity_N_s_m=4.6e-3"]
    c = sc.resolve(PHYS, bond + ["vessel.depth_um=20"])
    d = sc.resolve(PHYS, bond + ["vessel.depth_um=40"])
    assert c["clot"]["stiffness_factor"] == pytest.approx(2 * d["clot"]["stiffness_factor"])
    assert c["units"]["kappa"] == d["units"]["kappa"] == 0.013


def test_thesis_factor_is_a_depth():
    """The thesis's factor 1e4-1e5 on its fibre constants = a depth of 100-10 um, and
    the moduli those kappa* stand for are clot-like (150 Pa - 1.5 kPa at Re 346)."""
    for name, depth_um, E in (("thesis_re346_f1e4", 100, 150.1), ("thesis_re346_f1e5", 10,
                                                                      1501)):
        text = ph.describe(sc.resolve(name))
        assert f"d = 1 m / factor = {depth_um:g} um" in text
        assert f"E = 2 kappa* rho U^2 / sqrt(3) = {E:.4g} Pa" in text


def test_equilateral_lattice_modulus_and_poisson_ratio():
    """Affine elasticity of the triangular spring lattice (exact for a Bravais lattice):
    E_2D = 2 k / sqrt(3), nu = 1/3, for every spacing."""
    k = 0.7
    for a in (1.0, 3e-5):
        area = math.sqrt(3) / 2 * a * a          # one bead, three bonds per cell
        n = np.array([[math.cos(t), math.sin(t)] for t in (0, math.pi / 3, 2 * math.pi / 3)])
        C = np.einsum("bi,bj,bk,bl->ijkl", n, n, n, n) * k * a * a / area
        C11, C12 = C[0, 0, 0, 0], C[0, 0, 1, 1]
        E2 = (C11 ** 2 - C12 ** 2) / C11
        assert E2 == pytest.approx(ph.LATTICE_MODULUS_PER_SPRING * k, rel=1e-12)
        assert C12 / C11 == pytest.approx(ph.LATTICE_POISSON, rel=1e-12)
    kb, eb = ph.bond_constants(1000.0, 350.0, 25e-6)
    assert ph.lattice_modulus(kb, 25e-6) == pytest.approx(1000.0)
    assert eb / kb == pytest.approx(0.35)


def test_resolved_physical_scene_reads_back(tmp_path):
    s = sc.resolve(PHYS)
    p = tmp_path / "scene.toml"
    p.write_text(sc.to_toml(s))
    assert sc.resolve(str(p)) == s
    # a restart's time.steps=N overrides the duration
    assert sc.resolve(str(p), ["time.steps=7"])["time"]["steps"] == 7


def test_twin_file_is_what_dimensionless_twin_writes():
    """The shipped twin is the function's output (rewrite it if the physical scene
    changes)."""
    text = sc.to_toml(ph.dimensionless_twin(sc.resolve(PHYS)))
    assert (sc.SCENE_DIR / f"{TWIN}.toml").read_text() == text


@pytest.mark.parametrize("overrides, words", [
    (["flow.Re=100"], "derives it"),
    (["time.cycles=2"], "exactly one of"),
    (["flow.wall_shear_rate_1_s=200"], "not several"),
    (["clot.bond_stiffness_N_m=0.01"], "not both"),
    (["vessel.length_mm=0"], "length"),
])
def test_conflicting_or_missing_physical_keys(overrides, words):
    with pytest.raises(SceneError, match=words):
        sc.resolve(PHYS, overrides)


def test_physical_keys_refused_in_a_dimensionless_scene():
    with pytest.raises(SceneError, match="physical scene"):
        sc.resolve("clot_quick", ["clot.modulus_Pa=1000"])


def test_flow_given_as_rate_or_wall_shear_gives_the_same_scene():
    a = sc.resolve(PHYS)
    b = sc.resolve(PHYS, ["flow.mean_velocity_m_s=0", "flow.flow_rate_mm2_s=1200"])
    c = sc.resolve(PHYS, ["flow.mean_velocity_m_s=0", "flow.wall_shear_rate_1_s=200"])
    assert solver_keys(a) == solver_keys(b) == solver_keys(c)


def test_waveform_scene_in_physical_units():
    s = sc.resolve("carotid_waveform")
    H, U = 6e-3, 0.20284196
    assert s["flow"]["pulse_frequency"] == pytest.approx(1.2 * H / U, rel=1e-6)
    T = H / U
    assert s["time"]["steps"] * s["time"]["dt"] * T == pytest.approx(2.5, rel=1e-7)
    assert "Womersley number" in ph.describe(s)


def test_twin_runs_bit_for_bit():
    from clot_petsc.simulation import Simulation
    out = []
    for name in (PHYS, TWIN):
        sim = Simulation(sc.resolve(name, ["time.steps=3", "output.plots=false"]))
        for _ in range(3):
            sim.step()
        g, st = sim.grid, sim.stepper
        out.append([g.owned_array(st.u).copy(), g.owned_array(st.v).copy(),
                    sim.clot.net.X.copy()])
    for x, y in zip(*out):
        assert np.array_equal(x, y)


def test_every_physical_key_documented_with_unit_and_range():
    text = (Path(__file__).resolve().parents[1] / "docs" / "scenes.md").read_text()
    rows = {line.split("|")[1].strip().strip("`"): line for line in text.splitlines()
            if line.startswith("| `")}
    keys = set(ph.PHYSICAL_ONLY) | {("vessel", "height_mm"), ("flow", "waveform"),
                                     ("flow", "harmonics"), ("time", "cfl")} | \
        {("blood", k) for k in sc.SCHEMA["blood"]}
    for s, k in sorted(keys):
        row = rows.get(f"{s}.{k}")
        assert row is not None, f"{s}.{k} not in docs/scenes.md"
        unit, allowed = [c.strip() for c in row.split("|")[2:4]]
        assert unit and allowed, f"{s}.{k}: unit or range missing"
