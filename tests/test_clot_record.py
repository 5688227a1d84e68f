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


def reference(clot, X0, X1):
    net = clot.net
    F = clot.law.forces(net.X, clot.lprev)
    L = np.linalg.norm(net.X[net.bonds[:, 1]] - net.X[net.bonds[:, 0]], axis=1)
    frags = topology.fragments(net)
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
        max_stretch=(L / net.L0)[net.alive].max(),
        adhesion_x=F[net.kind == ANCHOR, 0].sum(), adhesion_y=F[net.kind == ANCHOR, 1].sum(),
        area=topology.triangle_areas(net)[tri][anchored].sum(),
        spacing_ratio=L[e].max() / min(g.hx, g.hy))


def test_record_matches_direct_recomputation():
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("clot_quick", ["clot.snap_ratio=1.00003", "clot.stiffness_factor=1",
                                                 "clot.n_boundary=40"]))
    clot = sim.clot
    snapped_steps = 0
    for _ in range(30):
        bonds_before = int(np.count_nonzero(clot.net.alive))
        X0 = clot.net.X[clot.moving()].copy()
        sim.step()
        X1 = clot.net.X[clot._mv]
        h, ref = clot.history[-1], reference(clot, X0, X1)
        for k, v in ref.items():
            assert h[k] == pytest.approx(float(v), rel=1e-12, abs=1e-14), k
        snapped_steps += h["bonds_alive"] < bonds_before
    assert snapped_steps >= 2          # the cache was rebuilt after snaps, and checked
    assert clot.history[-1]["bonds_alive"] < clot.net.n_bonds
