"""Optional physics, Brownian forces: sized from k_B T, seeded, off builds nothing."""
import math

import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.clot.brownian import K_BOLTZMANN, Brownian
from clot_petsc.simulation import Simulation
from clot_petsc.units import Scales
from conftest import run_cli


def test_amplitude_from_fluctuation_dissipation():
    s = Scales.from_reynolds(346.0)
    b = Brownian(310.0, 3.5e-6, 1.4e-3, s, 1e-3, seed=1)
    gamma = 6 * math.pi * 1.4e-3 * 3.5e-6
    sigma_N = math.sqrt(2 * K_BOLTZMANN * 310.0 * gamma / (1e-3 * s.T))
    assert b.sigma == pytest.approx(sigma_N / (s.rho * s.U ** 2 * s.L))
    draws = b.sample(200000)
    assert draws.std() == pytest.approx(b.sigma, rel=0.01) and abs(draws.mean()) < 0.01 * b.sigma
    assert b.sigma < 1e-8   # negligible next to bond forces at body temperature


def run(extra, steps=20):
    sim = Simulation(sc.resolve("clot_quick", ["flow.inflow=poiseuille"] + extra))
    for _ in range(steps):
        sim.step()
    return sim


def test_brownian_changes_result_is_seeded_and_off_builds_nothing():
    off = run([])
    assert off.clot.brownian is None
    hot = ["brownian.temperature_K=1e22"]
    a, b = run(hot + ["brownian.seed=3"]), run(hot + ["brownian.seed=3"])
    c = run(hot + ["brownian.seed=4"])
    assert np.array_equal(a.clot.net.X, b.clot.net.X)
    assert not np.allclose(a.clot.net.X, c.clot.net.X)
    assert not np.allclose(a.clot.net.X, off.clot.net.X)


def test_restart_draws_the_same_numbers(tmp_path):
    args = ["run", "clot_quick", "time.steps=30", "output.plots=false", "--quiet",
            "brownian.temperature_K=1e22"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    assert run_cli(args + ["--out", part, "--stop-after", "13"]).returncode == 143
    assert run_cli(["run", "--restart", part, "--quiet"]).returncode == 0
    assert (full / "diagnostics.csv").read_text() == (part / "diagnostics.csv").read_text()
