"""The clot's immersed-boundary markers along its boundary edges (clot/surface.py)."""
import numpy as np
import pytest
from petsc4py import PETSc

from clot_petsc import scene as sc
from clot_petsc.clot import surface, topology
from clot_petsc.simulation import Simulation


def ring(n, r=0.3, c=(1.0, 0.5), jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    a = np.sort(2 * np.pi * np.arange(n) / n + jitter * rng.standard_normal(n))
    X = np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=1)
    edges = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    return np.ascontiguousarray(X), edges


@pytest.mark.parametrize("s", [0.05, 0.013, 1.0])
def test_markers_fill_every_edge_within_the_spacing(s):
    X, edges = ring(12, jitter=0.1)
    lay = surface.layout(X, edges, s)
    Xm = lay.positions(X)
    assert np.array_equal(Xm[:12], X)                  # the beads are markers
    L = np.hypot(*(X[edges[:, 1]] - X[edges[:, 0]]).T)
    assert lay.n == 12 + int((np.maximum(1, np.ceil(L / s)) - 1).sum())
    assert lay.spacing <= s + 1e-15 and lay.spacing == pytest.approx((L / lay.counts).max())
    # every edge point lies on its edge, and consecutive points along it are L / m apart
    E = lay.E.tocsr()
    for r in range(12, lay.n):
        cols = E.indices[E.indptr[r]:E.indptr[r + 1]]
        assert len(cols) == 2
        a, b = sorted(cols, key=lambda c: (c != edges[(edges == c).any(axis=1)][0, 0]))
        t = E[r, b]
        assert 0 < t < 1 and E[r, a] == pytest.approx(1 - t)


def test_forces_and_velocities_are_an_adjoint_pair():
    X, edges = ring(9, jitter=0.2, seed=4)
    lay = surface.layout(X, edges, 0.04)
    rng = np.random.default_rng(1)
    Fb, Um = rng.standard_normal((9, 2)), rng.standard_normal((lay.n, 2))
    Fm, Ub = lay.forces(Fb), lay.velocities(Um)
    # the power the markers do is the beads' power; the total force is kept
    assert np.sum(Fm * Um) == pytest.approx(np.sum(Fb * Ub), rel=1e-13)
    assert np.allclose(Fm.sum(axis=0), Fb.sum(axis=0), rtol=0, atol=1e-13)
    # a uniform flow moves every bead with it
    assert np.allclose(lay.velocities(np.tile([0.3, -0.7], (lay.n, 1))), [0.3, -0.7],
                       rtol=0, atol=1e-14)


def test_a_linear_flow_is_reproduced_up_to_the_boundary_curvature():
    # each bead moves with the weighted mean of its markers' velocities: exact for a
    # linear flow on a straight chain of even edges, off by G (mean marker position -
    # bead) on a curved one, an offset of the order of edge^2 / radius
    G = np.array([[0.4, -1.3], [2.0, 0.1]])
    n = 11
    X = np.ascontiguousarray(np.stack([np.linspace(0.2, 1.2, n), np.full(n, 0.3)], axis=1))
    edges = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1)
    lay = surface.layout(X, edges, 0.013)
    inner = slice(1, n - 1)       # (the chain's two ends have one edge each)
    got = lay.velocities(lay.positions(X) @ G.T)
    assert np.allclose(got[inner], (X @ G.T)[inner], rtol=0, atol=1e-13)
    X, edges = ring(16, r=0.3)
    lay = surface.layout(X, edges, 0.02)
    offset = lay.velocities(lay.positions(X)) - X
    edge = 2 * 0.3 * np.sin(np.pi / 16)
    assert 0 < np.abs(offset).max() < edge ** 2 / 0.3


def test_an_edge_to_a_fixed_point_closes_the_chain_and_stays_adjoint():
    # a chain of moving beads whose two ends are tied to fixed points (wall anchors):
    # the points on those edges lie on them, follow the moving end only, and the pair
    # F_m = W F_b, U_b = W^T U_m keeps the power and the total force
    n = 6
    X = np.ascontiguousarray(np.stack([np.linspace(0.3, 0.8, n),
                                       0.05 + 0.1 * np.sin(np.linspace(0.2, 2.9, n))], axis=1))
    fixed = np.array([[0.3, 0.0], [0.8, 0.0]])
    edges = np.array([[i, i + 1] for i in range(n - 1)] + [[0, n], [n - 1, n + 1]])
    s = 0.01
    lay = surface.layout(X, edges, s, fixed=fixed)
    Xm = lay.positions(X)
    assert np.array_equal(Xm[:n], X)
    P = np.vstack([X, fixed])
    for e, (i, j) in enumerate(edges):
        a, b = P[i], P[j]
        L = np.hypot(*(b - a))
        m = int(np.ceil(L / s))
        assert lay.counts[e] == m
        pts = a + np.outer(np.arange(1, m) / m, b - a)
        found = [np.hypot(*(Xm - q).T).min() for q in pts]
        assert max(found, default=0.0) < 1e-14      # every point of the edge is there
    # the fixed points' shares do not move with the beads
    dX = np.random.default_rng(3).standard_normal(X.shape) * 1e-3
    moved = lay.positions(X + dX) - Xm
    assert np.allclose(moved, lay.E @ dX, rtol=0, atol=1e-15)
    near = np.flatnonzero(Xm[:, 1] < 0.01)
    assert len(near) and np.all(np.abs(moved[near]) < np.abs(dX).max())
    rng = np.random.default_rng(2)
    Fb, Um = rng.standard_normal((n, 2)), rng.standard_normal((lay.n, 2))
    assert np.sum(lay.forces(Fb) * Um) == pytest.approx(np.sum(Fb * lay.velocities(Um)),
                                                        rel=1e-13)
    assert np.allclose(lay.forces(Fb).sum(axis=0), Fb.sum(axis=0), rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="two fixed ends"):
        surface.layout(X, np.array([[n, n + 1]]), s, fixed=fixed)


def test_the_clot_surface_reaches_the_wall_at_its_feet():
    # the last moving bead of each foot sits above the wall; on a grid fine enough that
    # the gap to the wall exceeds the spacing, the foot edge to the anchor carries points
    # down to the wall: no slot between the surface and the wall wider than the spacing
    sim = clot_sim("domain.nx=400", "domain.ny=80", "clot.marker_spacing=0.25")
    model = sim.clot
    lay = model.marker_layout()
    X = model.markers()
    s = 0.25 * sim.grid.hy
    foot = lay.edges[lay.edges[:, 1] >= len(X)]
    assert len(foot) >= 2                       # an anchored edge at each foot
    low = lay.positions(X)[:, 1].min()
    assert low <= s + 1e-12
    assert X[:, 1].min() > s                    # (the beads alone would leave a slot)


def test_a_grid_that_does_not_resolve_the_feet_says_so():
    # the foot bond (a boundary bead to its wall anchor) is half a bead spacing long: its
    # length in cells is measured from the network, and below the bound the run's log
    # gets a note, once, naming the grid that would resolve it (a note, not a warning:
    # stderr under --quiet, or of a run refused at its first solve, stays one line)
    from clot_petsc.clot.model import FOOT_CELLS_MIN
    for ny, noted in ((20, True), (400, False)):
        sim = clot_sim(f"domain.nx={5 * ny}", f"domain.ny={ny}")
        net = sim.clot.net
        k = net.kind[net.bonds]
        foot = ((k == 1).any(axis=1) & (k == 2).any(axis=1))
        cells = sim.clot.foot_cells()
        assert cells == pytest.approx(net.L0[foot].min() / sim.grid.hy, rel=1e-12)
        assert (cells < FOOT_CELLS_MIN) == noted
        notes = sim.resolution_notes()
        assert len(notes) == int(noted) and not sim.pending_warnings()
        assert sim.pending_notes() == notes and sim.pending_notes() == []   # (once)
        if noted:
            assert f"{cells:.2f} grid cells" in notes[0]
            # the grid it names resolves the foot, one cell row fewer does not
            need = int(notes[0].split("domain.ny >= ")[1].split(",")[0])
            assert need * cells / ny >= FOOT_CELLS_MIN > (need - 1) * cells / ny
        # the figure is the clot's as built: its feet snapping later does not change it
        net.alive[foot] = False
        assert sim.clot.summary()["foot_cells"] == pytest.approx(cells)
        assert len(net.foot_bonds()) == 0


def test_the_run_log_carries_the_note_and_quiet_hides_it(tmp_path):
    from conftest import run_cli
    args = ["run", "clot_quick", "clot.n_boundary=24", "clot.marker_spacing=0.5",
            "clot.markers_per_edge=1", "time.steps=2"]
    p = run_cli(args + ["--out", tmp_path / "a"])
    assert p.returncode == 0 and "note: the clot's shortest foot bond" in p.stderr
    p = run_cli(args + ["--out", tmp_path / "b", "--quiet"])
    assert p.returncode == 0 and "foot bond" not in p.stderr


def clot_sim(*extra):
    # (one interval per edge at least: the cell bound alone, unless a test sets it)
    return Simulation(sc.resolve("clot_quick", ["clot.n_boundary=24", "clot.marker_spacing=0.5",
                                                "clot.markers_per_edge=1", *extra]))


def test_the_coupling_spreads_and_interpolates_through_the_layout_adjointly():
    sim = clot_sim()
    g = sim.grid
    ms = sim.integrator.coupling("clot").marker_solve
    X = sim.clot.markers().copy()
    lay = sim.clot.marker_layout(X)
    assert lay.n > len(X) and lay.spacing <= 0.5 * g.hx + 1e-12
    ms.follow(X, layout=lay)
    rng = np.random.default_rng(7)
    F = rng.standard_normal((len(X), 2))
    fu, fv = g.create_vec(), g.create_vec()
    fu.set(0.0), fv.set(0.0)
    ms.spread_force(F, fu, fv, 1.0)
    u, v = g.create_vec(), g.create_vec()
    g.owned_array(u)[...] = rng.standard_normal(g.owned_array(u).shape)
    g.owned_array(v)[...] = rng.standard_normal(g.owned_array(v).shape)
    g.owned_array(v)[-1] = 0.0                 # (the dummy v row)
    lhs = (fu.dot(u) + fv.dot(v)) * g.hx * g.hy
    rhs = float(np.sum(F.reshape(-1) * ms.interpolate(u, v)))
    assert lhs == pytest.approx(rhs, rel=1e-12)


def test_network_keeps_its_resolution_and_the_markers_follow_the_grid():
    beads, markers = [], []
    for nx, ny in ((100, 20), (200, 40)):
        sim = clot_sim(f"domain.nx={nx}", f"domain.ny={ny}")
        beads.append(sim.clot.net.X.copy())
        lay = sim.clot.marker_layout()
        markers.append(lay.n)
        assert lay.spacing <= 0.5 * sim.grid.hx + 1e-12
    assert np.array_equal(beads[0], beads[1])       # the same clot on both grids
    assert markers[1] > 1.8 * markers[0] - len(sim.clot.markers())


def test_markers_per_edge_bounds_the_spacing_by_the_network_as_well_as_the_grid():
    # s = min(marker_spacing h, bead spacing / markers_per_edge): on a coarse grid the
    # network's edges set it, on a fine one the grid; markers_per_edge alone turns the
    # markers on
    from clot_petsc.clot.build import marker_length
    for nx, ny, ms, k in ((100, 20, 0.5, 4), (400, 80, 0.5, 4), (100, 20, 0.0, 3)):
        sim = clot_sim(f"domain.nx={nx}", f"domain.ny={ny}", f"clot.marker_spacing={ms}",
                       f"clot.markers_per_edge={k}")
        c, h = sim.scene["clot"], min(sim.grid.hx, sim.grid.hy)
        ds = sc.boundary_spacing(c)
        assert marker_length(c, h) == pytest.approx(min(([ms * h] if ms else []) + [ds / k]))
        lay = sim.clot.marker_layout()
        assert lay is not None and lay.spacing <= marker_length(c, h) + 1e-15
        X = sim.clot.markers()
        moving = lay.edges[lay.edges[:, 1] < len(X)]
        assert lay.counts[lay.edges[:, 1] < len(X)].min() >= k   # (every rest edge ~ ds)
        assert len(moving)
    assert marker_length(dict(c, marker_spacing=0.0, markers_per_edge=1), h) == 0.0
    # a clot from a points file: its network's median boundary edge is the spacing
    pts = dict(c, shape="points", marker_spacing=0.0, markers_per_edge=4)
    L0 = sim.clot.net.L0[topology.boundary_edges(sim.clot.net)]
    assert marker_length(pts, h, sim.clot.net) == pytest.approx(np.median(L0) / 4)


def test_a_coarse_network_is_refused_without_markers_and_runs_with_them():
    with pytest.raises(sc.SceneError, match="marker_spacing"):
        Simulation(sc.resolve("clot_quick", ["clot.n_boundary=12", "clot.marker_spacing=0",
                                             "clot.markers_per_edge=1"]))
    sim = clot_sim("clot.n_boundary=12", "flow.inflow=poiseuille")
    for _ in range(30):
        sim.step()
    h = sim.clot.history[-1]
    # the markers' largest gap at the end of the step (the step's points per edge, the
    # beads moved since): half a cell, give or take the strain of one step
    assert 0.2 < h["spacing_ratio"] <= 0.5 * 1.01
    # the force on the fluid is the anchors' adhesion (a massless clot) ...
    f = np.hypot(h["force_x"], h["force_y"])
    assert np.hypot(h["force_x"] + h["adhesion_x"], h["force_y"] + h["adhesion_y"]) < 0.02 * f
    # ... and the beads move with the flow through their markers: no marker blew away
    assert np.isfinite(sim.clot.net.X).all() and h["mean_boundary_speed"] < 0.05


@pytest.mark.parametrize("ranks", [None, 2])
def test_restart_with_markers_equals_uninterrupted(tmp_path, ranks):
    import signal
    import h5py
    from conftest import run_cli
    args = ["run", "clot_quick", "time.steps=40", "output.plots=false", "--quiet",
            "clot.n_boundary=24", "clot.marker_spacing=0.5"]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full], n=ranks).returncode == 0
    p = run_cli(args + ["--out", part, "--stop-after", "17"], n=ranks)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert run_cli(["run", "--restart", part, "--quiet"], n=ranks).returncode == 0
    with h5py.File(full / "fields_final.h5") as fa, h5py.File(part / "fields_final.h5") as fb:
        for k in ("u", "v", "p", "beads"):
            assert np.array_equal(fa[k][...], fb[k][...]), k
    assert (full / "diagnostics.csv").read_text() == (part / "diagnostics.csv").read_text()


@pytest.mark.mpi
def test_markers_give_the_same_answer_on_one_and_two_ranks(tmp_path):
    import h5py
    from conftest import run_cli
    args = ["run", "clot_quick", "time.steps=30", "output.plots=false", "--quiet",
            "clot.n_boundary=24", "clot.marker_spacing=0.5"]
    one, two = tmp_path / "one", tmp_path / "two"
    assert run_cli(args + ["--out", one]).returncode == 0
    assert run_cli(args + ["--out", two], n=2).returncode == 0
    with h5py.File(one / "fields_final.h5") as fa, h5py.File(two / "fields_final.h5") as fb:
        A, B = fa["beads"][...], fb["beads"][...]
        assert np.abs(A - B).max() <= 1e-9 * np.abs(A).max()
        for k in ("u", "v"):
            a, b = fa[k][...], fb[k][...]
            assert np.abs(a - b).max() <= 1e-8 * np.abs(a).max(), k
