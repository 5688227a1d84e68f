"""The per-step clot diagnostics (cached per topology) against a direct recomputation.

ClotModel._record keeps what changes only with the topology (fragment counts, the
anchored triangles, anchors, alive bonds, boundary edges) between snaps.  This test runs
a clot that snaps and fragments within a few steps (snap ratio 1.00003, a soft clot) and recomputes every
recorded quantity from the network's state after each step, the long way.
"""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.clot import topology
from clot_petsc.clot.network import ANCHOR


def reference(clot, X0, X1, rest_area):
    net = clot.net
    F = clot.law.forces(net.X, clot.lprev)
    # the adhesion over the step: with the bonds to an anchor that snapped at its end
    alive = net.alive.copy()
    net.alive[clot._snapped_anchor] = True
    Fs = clot.law.forces(net.X, clot.lprev)
    net.alive[...] = alive
    L = np.linalg.norm(net.X[net.bonds[:, 1]] - net.X[net.bonds[:, 0]], axis=1)
    frags = topology.fragments(net, bead_area=rest_area, min_area=clot.embolus_min_area)
    present = np.bincount(frags.labels[clot.active], minlength=frags.n) > 0
    tri = topology.surviving_triangles(net)
    anchored = frags.anchored[frags.labels[net.triangles[tri, 0]]]
    e = topology.boundary_edges(net)
    g = clot.grid
    return dict(
        mean_boundary_speed=np.linalg.norm((X1 - X0) / clot.dt, axis=1).mean(),
        bonds_alive=np.count_nonzero(net.alive),
        fragments=np.count_nonzero(present),
        emboli=np.count_nonzero(present & frags.embolus),
        debris=np.count_nonzero(present & frags.debris),
        max_stretch=(L / net.L0)[net.alive].max(),
        adhesion_x=Fs[net.kind == ANCHOR, 0].sum(), adhesion_y=Fs[net.kind == ANCHOR, 1].sum(),
        area=topology.triangle_areas(net)[tri][anchored].sum(),
        spacing_ratio=L[e].max() / min(g.hx, g.hy))


def test_record_matches_direct_recomputation():
    from clot_petsc.clot.build import build_network
    from clot_petsc.simulation import Simulation
    # (the beads are the markers: the spacing is the boundary edges' longest; with
    # markers along the edges, tests/test_surface.py checks it)
    scene = sc.resolve("clot_quick", ["clot.snap_ratio=1.00003", "clot.stiffness_factor=1",
                                      "clot.n_boundary=40", "clot.marker_spacing=0",
                                      "clot.markers_per_edge=1"])
    sim = Simulation(scene)
    clot = sim.clot
    # the sizes' bead shares: those of the network as built (its rest state)
    rest_area = topology.bead_areas(build_network(scene["clot"]))
    np.testing.assert_array_equal(clot.bead_area, rest_area)
    snapped_steps = 0
    for _ in range(30):
        bonds_before = int(np.count_nonzero(clot.net.alive))
        mv = clot.moving()
        X0 = clot.net.X[mv].copy()
        sim.step()
        X1 = clot.net.X[mv]
        h, ref = clot.history[-1], reference(clot, X0, X1, rest_area)
        for k, v in ref.items():
            assert h[k] == pytest.approx(float(v), rel=1e-12, abs=1e-14), k
        snapped_steps += h["bonds_alive"] < bonds_before
    assert snapped_steps >= 2          # the cache was rebuilt after snaps, and checked
    assert clot.history[-1]["bonds_alive"] < clot.net.n_bonds


def test_forces_from_the_snap_test_change_nothing(monkeypatch):
    # the next step's spring forces made by the snap test's pass (ClotModel._topology)
    # give the run, bit for bit, that the forces computed at each step's start give
    from clot_petsc.clot.bonds import BondLaw
    from clot_petsc.simulation import Simulation
    over = ["clot.snap_ratio=1.00003", "clot.stiffness_factor=1", "clot.n_boundary=40"]

    def run():
        sim = Simulation(sc.resolve("clot_quick", over))
        for _ in range(20):
            sim.step()
        return sim.clot, sim.stepper.u.getArray().copy()
    fused, u_fused = run()
    snap = BondLaw.snap
    monkeypatch.setattr(BondLaw, "snap", lambda self, X=None, forces_out=None: (
        snap(self, X) if forces_out is None else (snap(self, X), False)))
    plain, u_plain = run()
    assert fused._next_forces is not None and plain._next_forces is None
    assert fused.history[-1]["bonds_alive"] < fused.net.n_bonds      # bonds snapped
    assert np.array_equal(fused.net.X, plain.net.X) and np.array_equal(u_fused, u_plain)
    assert fused.history == plain.history and fused.events == plain.events


def test_embolus_leaving_through_the_outflow_is_dropped():
    # a soft clot near the outflow breaks up at once; the first free piece (embolus or
    # debris) to reach the last cells leaves the model (its beads inactive, its bonds
    # gone, counted, logged by its kind), and the run goes on -- bit for bit as with the
    # spring forces made at each step's start instead of by the snap test's pass
    from clot_petsc.clot.bonds import BondLaw
    from clot_petsc.simulation import Simulation
    over = ["clot.cx=4.6", "clot.a=0.15", "clot.b=0.15", "clot.n_boundary=30",
            "clot.snap_ratio=1.0003", "clot.stiffness_factor=1", "flow.inflow=poiseuille"]

    def run(after=20):
        sim = Simulation(sc.resolve("clot_quick", over))
        clot = sim.clot
        for _ in range(600):
            sim.step()
            if clot.emboli_exited + clot.debris_exited:
                break
        exit_step = sim.stepper.step_count
        for _ in range(after):
            sim.step()
        return clot, exit_step
    clot, exit_step = run()
    exits = [e for e in clot.events if e["event"] in ("embolus_exit", "debris_exit")]
    assert len(exits) == clot.emboli_exited + clot.debris_exited >= 1
    assert clot.debris_exited == sum(e["event"] == "debris_exit" for e in exits)
    assert exits[0]["step"] == exit_step and exits[0]["beads"] > 0
    # each exit is classified by its size against the embolus size
    for e in exits:
        assert (e["area"] >= clot.embolus_min_area) == (e["event"] == "embolus_exit")
    gone = ~clot.active
    assert np.count_nonzero(gone) >= exits[0]["beads"]
    assert not clot.net.alive[np.isin(clot.net.bonds, np.flatnonzero(gone)).any(axis=1)].any()
    assert clot.history[-1]["emboli_exited"] == clot.emboli_exited
    assert clot.history[-1]["debris_exited"] == clot.debris_exited
    snap = BondLaw.snap
    try:
        BondLaw.snap = lambda self, X=None, forces_out=None: (
            snap(self, X) if forces_out is None else (snap(self, X), False))
        plain, _ = run()
    finally:
        BondLaw.snap = snap
    assert np.array_equal(clot.net.X, plain.net.X) and clot.events == plain.events
