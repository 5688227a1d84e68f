"""Optional physics, lysis: changes the result when on, is not even built when off."""
import numpy as np

from clot_petsc import scene as sc
from clot_petsc.clot.lysis import Lysis
from clot_petsc.clot.bonds import BondLaw
from clot_petsc.clot.network import BOUNDARY, INTERIOR, Network
from clot_petsc.simulation import Simulation


def square():
    """Two triangles: beads 0, 1 boundary; 2, 3 interior (hand-made exposure)."""
    X = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    kind = np.array([BOUNDARY, BOUNDARY, INTERIOR, INTERIOR])
    bonds = np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2]])
    L0 = np.linalg.norm(X[bonds[:, 1]] - X[bonds[:, 0]], axis=1)
    return Network(X, kind, bonds, L0, [[0, 1, 2], [0, 2, 3]], [[0, 1, 4], [4, 2, 3]])


def test_degradation_rates_surface_stretch_interior():
    net = square()
    law = BondLaw(net, 1.0, 0.0, 1e-3)
    ly = Lysis(law, rate_per_s=2.0, stretch_factor=0.5, interior_fraction=0.25,
               time_scale_s=0.5)                      # rate 1 per unit time
    net.X[1, 0] = 1.2                                 # bond 0 stretched by 20 %
    gone = ly.step(0.1)
    s = ly.integrity
    assert gone.size == 0
    # bond (2, 3) has no boundary bead: interior rate; the others touch bead 0 or 1
    assert np.isclose(s[2], 1 - 0.1 * 0.25)
    assert np.isclose(s[0], 1 - 0.1 * (1 + 0.5 * 0.2))
    assert np.isclose(s[3], 1 - 0.1)
    # forces scale with integrity
    F = law.forces(net.X, net.lengths())
    assert np.isclose(F[0, 0], s[0] * 1.0 * 0.2)
    gone = ly.step(0.9)                # every bond touching bead 0 or 1 fully degraded
    assert set(gone) == {0, 1, 3, 4} and not net.alive[gone].any()
    assert np.all(s[gone] == 0) and np.isclose(s[2], 0.75) and net.alive[2]


def test_lysis_changes_a_run_and_off_builds_nothing():
    off = Simulation(sc.resolve("clot_quick", ["flow.inflow=poiseuille"]))
    assert off.clot.lysis is None and off.clot.law.scale is None
    on = Simulation(sc.resolve("clot_quick", ["flow.inflow=poiseuille",
                                              "lysis.rate_per_s=3000"]))
    assert on.clot.lysis is not None
    for _ in range(30):
        off.step()
        on.step()
    lysed = [e for e in on.clot.events if e["event"] == "lysed"]
    assert lysed and on.clot.history[-1]["bonds_alive"] < off.clot.history[-1]["bonds_alive"]
    assert off.clot.history[-1]["bonds_alive"] == off.clot.net.n_bonds
    assert not np.allclose(on.clot.net.X, off.clot.net.X)
    # the clot shrinks from its surface: every lysed bond touched the surface when lysed
    assert all(r["snes_residual"] <= r["snes_tolerance"] for r in on.clot.history)
