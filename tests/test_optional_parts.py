"""Each optional part a scene can switch on changes the result when on and is absent
(nothing built, nothing computed) when off: pulsatile driving and tension-only bonds.
Lysis and Brownian forces have their own files."""
import numpy as np

from clot_petsc import scene as sc
from clot_petsc.fluid.inflow import ChannelSeries, SteadyProfile
from clot_petsc.simulation import Simulation


def run(overrides, steps=40):
    sim = Simulation(sc.resolve("clot_quick", overrides))
    for _ in range(steps):
        sim.step()
    return sim


def test_pulsatile_driving_changes_a_clot_run():
    steady = run(["flow.inflow=startup_poiseuille"])
    pulse = run(["flow.inflow=pulsatile", "flow.pulse_amplitude=0.8",
                 "flow.pulse_frequency=5.0"])
    assert isinstance(steady.inflow, ChannelSeries) and steady.inflow.A2 == 0.0
    assert pulse.inflow.A2 > 0
    fs = np.array([r["force_x"] for r in steady.clot.history])
    fp = np.array([r["force_x"] for r in pulse.clot.history])
    assert np.abs(fp - fs).max() > 0.05 * np.abs(fs).max()


def test_tension_only_bonds_change_a_clot_run():
    both = run(["flow.inflow=poiseuille"])
    tension = run(["flow.inflow=poiseuille", "clot.tension_only=true"])
    assert not both.clot.law.tension_only and tension.clot.law.tension_only
    assert not np.allclose(both.clot.net.X, tension.clot.net.X)
    for sim in (both, tension):
        assert all(r["snes_residual"] <= r["snes_tolerance"] for r in sim.clot.history)


def test_flow_only_scene_has_steady_inflow_and_no_bodies():
    sim = Simulation(sc.resolve("channel_quick", ["flow.inflow=poiseuille"]))
    assert isinstance(sim.inflow, SteadyProfile)
    assert sim.clot is None and sim.obstacle is None and sim.bodies == []
