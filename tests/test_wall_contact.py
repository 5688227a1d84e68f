"""Wall contact: a boundary bead that reaches a no-slip wall stays on it.

A boundary bead moves with the velocity its edges' markers average, which need not vanish
at the wall itself, so without contact a bead pressed against the wall (the downstream
corner of a clot the flow pushes down) went through it until the run stopped with "left
the channel".  The wall stops its wall-normal motion; its motion along the wall is free.
"""
import numpy as np
import pytest

from clot_petsc import _clot_step
from clot_petsc import scene as sc


def test_move_holds_beads_at_the_walls_and_moves_the_rest_as_numpy():
    rng = np.random.default_rng(5)
    X = rng.uniform(0.1, 0.9, (12, 2))
    mv = np.arange(0, 12, 2, dtype=np.int64)
    X0 = X[mv].copy()
    U = rng.standard_normal((6, 2))
    X0[1, 1], U[1, 1] = 0.002, -0.5     # to y = -0.003: below the wall at 0
    X0[3, 1], U[3, 1] = 0.999, 0.3      # to y = 1.002: above the wall at 1
    X0[4, 1], U[4, 1] = 0.0, -0.1       # on the wall, pressed into it
    X1 = np.empty_like(X0)
    assert _clot_step.move_boundary(X, mv, X0, U, 0.01, X1, -0.01, 1.01, -0.01, 1.01,
                                    0.0, 1.0) == -1
    free = X0 + 0.01 * U
    assert np.array_equal(X1[:, 0], free[:, 0])           # along the wall: free
    assert X1[1, 1] == 0.0 and X1[4, 1] == 0.0 and X1[3, 1] == 1.0
    rest = [0, 2, 5]
    assert np.array_equal(X1[rest], free[rest])
    assert np.array_equal(X[mv], X1)


def test_a_bead_far_past_the_wall_still_stops_the_run_with_where_it_went():
    # the wall holds a bead that reached it; one that jumped more than the box's spare
    # cell in a step has blown up, and its unheld position is what is reported
    X = np.full((3, 2), 0.5)
    mv = np.arange(3, dtype=np.int64)
    X0, U = X.copy(), np.zeros((3, 2))
    U[2, 1] = -60.0                              # to y = -0.1
    X1 = np.empty_like(X0)
    before = X.copy()
    assert _clot_step.move_boundary(X, mv, X0, U, 0.01, X1, -0.01, 1.01, -0.01, 1.01,
                                    0.0, 1.0) == 2
    assert X1[2, 1] == pytest.approx(-0.1) and np.array_equal(X, before)


def test_the_model_moves_its_beads_between_the_walls_and_counts_those_on_them():
    from clot_petsc.body import StepRecord
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("clot_quick", ["clot.n_boundary=24"]))
    sim.step()
    clot = sim.clot
    g, mv = clot.grid, clot.moving()
    assert clot.history[-1]["beads_on_wall"] == 0
    X0 = clot.net.X[mv].copy()
    low = X0[:, 1] < 0.5 * g.hy          # the beads within half a cell of the wall
    assert low.any() and not low.all()
    # every bead moved down by half a cell in one step: the low ones reach the wall
    rec = StepRecord(X=X0, F=np.zeros_like(X0), lengths=clot.net.lengths())
    rec.U = np.zeros_like(X0)
    rec.U[:, 1] = -0.5 * g.hy / clot.dt
    clot.move(rec, 2)
    assert np.all(rec.X1[low, 1] == 0.0)
    np.testing.assert_array_equal(rec.X1[~low, 1], X0[~low, 1] - 0.5 * g.hy)
    np.testing.assert_array_equal(clot.net.X[mv], rec.X1)
    rec.F_applied = np.zeros_like(X0)
    clot.record(rec, 2, 2 * clot.dt)
    assert clot.history[-1]["beads_on_wall"] == np.count_nonzero(low)


def test_the_corner_the_flow_presses_down_stays_on_the_wall():
    # a soft 25-bead clot at Re 100: the flow presses its downstream corner bead (0.016
    # above the wall as built) onto the wall, which it reaches near t = 7.7 on 250x50;
    # without contact it went on through the wall
    from clot_petsc.simulation import Simulation
    scene = sc.resolve("thesis_re346_f1e5", [
        "flow.Re=100", "clot.stiffness_factor=100", "clot.n_boundary=25",
        "clot.marker_spacing=0.5", "clot.markers_per_edge=4", "time.dt=2e-3"])
    sim = Simulation(scene)
    clot = sim.clot
    lowest = []
    for _ in range(3950):
        sim.step()
        lowest.append(clot.net.X[clot.moving(), 1].min())
    on_wall = [h["beads_on_wall"] for h in clot.history]
    first = next(k for k, n in enumerate(on_wall) if n > 0)
    assert 3500 < first < 3950                  # it reached the wall, late in the run
    assert min(lowest) == 0.0                   # and stayed on it, not below
    assert all(n >= 1 for n in on_wall[first:])  # pressed against it from then on
    # the wall stops the bead, not its force: the fluid still receives the anchors'
    # adhesion, to the force balance's tolerance, on every step on the wall
    for h in clot.history[first:]:
        load = np.hypot(h["adhesion_x"], h["adhesion_y"])
        gap = np.hypot(h["force_x"] + h["adhesion_x"], h["force_y"] + h["adhesion_y"])
        assert gap <= 1.01 * clot.balance_tol * load
    assert clot.history[-1]["bonds_alive"] == clot.net.n_bonds
