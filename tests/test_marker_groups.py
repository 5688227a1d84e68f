"""Clots far apart in one vessel: the dense marker solve's lagged inverse by groups of
markers (clot_petsc.ib.implicit, GROUP_GAP), the stiffness's pieces and blocks
(clot_petsc.markerspace), and the long-vessel scene on 1, 2 and 3 ranks."""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.clot.network import BOUNDARY
from clot_petsc.markerspace import BlockDiagonal
from clot_petsc.simulation import Simulation
from conftest import restart_continues, run_cli, stopped_run_continues

#: three soft clots 3.5 apart in a 10 x 1 channel (gaps of 2.9 channel heights)
APART = ["domain.lx=10", "domain.nx=200", "clot.centers=[1.0, 4.5, 8.0]",
         "clot.stiffness_factor=1", "flow.inflow=poiseuille", "clot.implicit_rtol=1e-10",
         "output.plots=false"]


def run(steps, overrides=APART):
    sim = Simulation(sc.resolve("clot_quick", overrides))
    imp = sim.integrator.coupling("clot").marker_solve
    its = 0
    for _ in range(steps):
        sim.step()
        its += imp.iterations
    return sim, imp, its


def test_stiffness_pieces_and_their_blocks():
    # the three clots are three pieces of K_eff (no bond joins them, not even through an
    # interior); a block formed from its own columns is K_eff's, and nothing couples two
    # pieces
    sim = Simulation(sc.resolve("clot_quick", APART))
    K = sim.clot.stiffness()
    count, labels = K.bead_components()
    assert count == 3
    # (the moving beads in order: the pieces are the clots, each a run of beads)
    assert np.array_equal(labels, np.sort(labels))
    assert np.count_nonzero(sim.clot.net.kind == BOUNDARY) == len(labels)
    dense = K.toarray()
    for k in range(3):
        m = np.flatnonzero(labels == k)
        idx = np.stack([2 * m, 2 * m + 1], axis=1).ravel()
        assert np.abs(K.block(idx) - dense[np.ix_(idx, idx)]).max() <= 1e-12 * np.abs(dense).max()
        rest = np.setdiff1d(np.arange(len(dense)), idx)
        assert np.abs(dense[np.ix_(idx, rest)]).max() <= 1e-12 * np.abs(dense).max()


def test_block_diagonal_operator():
    rng = np.random.default_rng(2)
    idx = [np.array([0, 3, 4]), np.array([1, 2])]
    blocks = [rng.standard_normal((3, 3)), rng.standard_normal((2, 2))]
    B = BlockDiagonal(blocks, idx)
    A = B.toarray()
    assert A.shape == (5, 5) and A[0, 1] == 0.0 and A[3, 4] == blocks[0][1, 2]
    w = rng.standard_normal(5)
    assert np.allclose(B @ w, A @ w, rtol=0, atol=1e-14)


def test_clots_far_apart_solved_by_groups_give_the_same_clots(monkeypatch):
    # each clot its own group of the lagged inverse (its own N, C and factors): the
    # solve still iterates the whole marker system to clot.implicit_rtol, so the same
    # clots as with one inverse over all markers, in no more directions (the clots'
    # coupling dropped from the preconditioner is ~exp(-2 pi))
    from clot_petsc.ib import implicit
    sim, imp, its = run(40)
    assert len(imp.inverse_forms) == 3 and isinstance(imp.N, BlockDiagonal)
    monkeypatch.setattr(implicit, "GROUP_GAP", np.inf)
    one, imp1, its1 = run(40)
    assert len(imp1.inverse_forms) == 1 and isinstance(imp1.N, np.ndarray)
    X0 = Simulation(sc.resolve("clot_quick", APART)).clot.net.X
    moved = np.abs(one.clot.net.X - X0).max()
    assert moved > 0.1 * one.grid.hx
    assert np.abs(sim.clot.net.X - one.clot.net.X).max() <= 1e-9 * moved
    assert its <= its1 + 2, (its, its1)


def test_clots_close_together_are_one_group():
    # the three_clots scene's clots are 0.75 apart (< GROUP_GAP channel heights): the
    # projection couples them strongly, and they keep one inverse
    ov = [o for o in APART if not o.startswith("clot.centers")]
    sim, imp, _ = run(2, ov + ["clot.centers=[1.0, 2.25, 3.5]"])
    assert len(imp.inverse_forms) == 1


def test_restart_with_groups_continues_bit_for_bit(tmp_path):
    def grouped(sim):
        imp = sim.integrator.coupling("clot").marker_solve
        assert isinstance(imp.N, BlockDiagonal) and len(imp.inverse_forms) == 3
    restart_continues("clot_quick", [o for o in APART if not o.startswith("clot.implicit_rtol")],
                      tmp_path, restored=grouped)


def _final(tmp_path, name, n, args):
    import h5py
    p = run_cli(list(args) + ["--out", tmp_path / name], n=n)
    assert p.returncode == 0, p.stderr
    with h5py.File(tmp_path / name / "fields_final.h5") as f:
        return {k: f[k][...] for k in ("beads", "bond_alive", "u", "v", "p")}


@pytest.mark.mpi
def test_long_vessel_same_on_two_and_three_ranks_as_one(tmp_path):
    # the shipped ten-clot scene at a small size: each rank's subdomain holds some of
    # the clots, the lagged inverse is by clot; 2 and 3 ranks give 1 rank's answer to
    # the solvers' tolerance
    args = ["run", "long_vessel", "domain.nx=800", "domain.ny=20", "time.steps=8",
            "clot.n_boundary=40", "output.plots=false", "--quiet"]
    one = _final(tmp_path, "one", 1, args)
    for n in (2, 3):
        other = _final(tmp_path, f"n{n}", n, args)
        assert np.allclose(other["beads"], one["beads"], rtol=0, atol=1e-11), n
        assert np.array_equal(other["bond_alive"], one["bond_alive"])
        for k, tol in (("u", 1e-9), ("v", 1e-9), ("p", 1e-8)):
            assert np.allclose(other[k], one[k], rtol=0,
                               atol=tol * np.abs(one[k]).max()), (n, k)


@pytest.mark.mpi
def test_long_vessel_restart_on_two_ranks_equals_uninterrupted(tmp_path):
    # each rank checkpoints nothing of its own: the groups' lagged N are gathered from
    # their owners into the checkpoint, and each owner takes its own back
    args = ["run", "long_vessel", "domain.nx=800", "domain.ny=20", "time.steps=12",
            "clot.n_boundary=40", "output.plots=false", "--quiet"]
    stopped_run_continues(args, tmp_path, 5, n=2)


def test_auto_takes_the_dense_solve_by_the_largest_group():
    # 'auto' keeps the dense solve up to dense_max markers: of the largest group, since
    # each group has its own dense matrices -- three clots of 60 boundary beads apart
    # are dense with dense_max 100, one group of 180 would not be
    sim = Simulation(sc.resolve("clot_quick", APART))
    imp = sim.integrator.coupling("clot").marker_solve
    imp.dense_max = 100
    imp._N_at = None                     # (made anew at the next step)
    sim.step()
    assert imp.mode == "dense" and len(imp.inverse_forms) == 3
    ov = [o for o in APART if not o.startswith("clot.centers")]
    close = Simulation(sc.resolve("clot_quick", ov + ["clot.centers=[1.0, 2.25, 3.5]"]))
    imp = close.integrator.coupling("clot").marker_solve
    imp.dense_max = 100
    imp._N_at = None
    close.step()
    assert imp.mode == "krylov"


def test_check_counts_the_groups_and_their_memory():
    # `check`'s estimate: the long vessel's ten clots are ten groups, each its own dense
    # matrices (far less memory than one group over all its markers); three_clots' are
    # one group
    from clot_petsc.checks import estimates, marker_groups
    lv = sc.resolve("long_vessel")
    assert marker_groups(lv["clot"], 1.0) == [1] * 10
    assert marker_groups(sc.resolve("three_clots")["clot"], 1.0) == [3]
    e = estimates(lv, ranks=1)
    assert e["marker_groups"] == 10 and e["implicit_mode"] == "dense"
    one = sc.resolve("long_vessel", ["clot.centers=[2.0, 2.6, 3.2, 3.8, 4.4, 5.0, 5.6, "
                                     "6.2, 6.8, 7.4]"])
    assert marker_groups(one["clot"], 1.0) == [10]
    assert estimates(one, ranks=1)["memory_clot_bytes"] > e["memory_clot_bytes"] + 2 ** 27


def test_pieces_drifting_apart_regroup_and_remake_N():
    # two rings of markers, each its own piece of the stiffness: close together they are
    # one group; moved apart (a new stiffness) they become two, N is made anew by group
    # and the lagged step is the block-diagonal inverse
    from clot_petsc.ib.implicit import ImplicitForce
    from clot_petsc.ib.mobility import BoxMobility
    sim = Simulation(sc.resolve("channel_quick", ["domain.lx=12", "domain.nx=240"]))
    g = sim.grid
    th = np.linspace(0.0, 2 * np.pi, 13)[:-1]
    ring = np.c_[0.2 * np.cos(th), 0.5 + 0.2 * np.sin(th)]
    rng = np.random.default_rng(4)

    def stiffness():   # (each ring's beads coupled to each other, not to the other ring)
        B = rng.standard_normal((24, 24))
        K = np.zeros((48, 48))
        K[:24, :24] = K[24:, 24:] = 50.0 * np.eye(24) + 0.1 * (B @ B.T)
        return K
    imp = ImplicitForce(g, solver="dense")
    close = np.vstack([ring + [2.0, 0.0], ring + [2.6, 0.0]])
    imp.prepare(close, stiffness(), 1e-3, sim.stepper)
    assert len(imp.inverse_forms) == 1 and isinstance(imp.N, np.ndarray)
    apart = np.vstack([ring + [2.0, 0.0], ring + [6.0, 0.0]])
    imp.prepare(apart, stiffness(), 1e-3, sim.stepper)
    assert len(imp.inverse_forms) == 2 and isinstance(imp.N, BlockDiagonal)
    Ju, Jv = imp._all_columns(apart)
    box = BoxMobility(g.nx, g.ny, g.hx, g.hy)
    for k, i in enumerate(imp.N.index):
        rows = i[::2] // 2
        assert np.array_equal(imp.N.blocks[k], box.matrix(Ju[rows], Jv[rows]))
    r = rng.standard_normal(48)
    d, Cd = imp._lagged_step(r)
    N, C = imp.N.toarray(), imp.C.toarray()
    assert np.allclose((np.eye(48) + N @ C) @ d, r, rtol=0, atol=1e-10 * np.abs(r).max())
    assert np.allclose(Cd, C @ d, rtol=0, atol=1e-10 * np.abs(Cd).max())
    # the coupling the groups drop is small: the whole channel's N between the rings
    full = box.matrix(Ju, Jv)
    assert np.abs(full[:24, 24:]).max() < 1e-2 * np.abs(full[:24, :24]).max()
