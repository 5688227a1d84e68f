"""The dense marker solve keeps its lagged inverse across new stiffnesses and marker sets.

Where bonds snap, the condensed stiffness C changes by a few ranks and beads join the
boundary; making the inverse of I + N C anew would cost (2 n)^3 each time.  Kept, it is
still a preconditioner: these tests check that it is the old inverse, embedded in the new
marker set (identity on the new markers), that the stiffness a direction is multiplied by
is the new one, that the answer does not change beyond the solve's tolerance, and that a
restart continues bit for bit from a checkpoint written while the inverse is kept.
"""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.ib import implicit
from clot_petsc.ib.implicit import ImplicitForce
from clot_petsc.simulation import Simulation

#: a soft clot on a coarse grid whose bonds snap from about step 80 on, beads joining its
#: boundary (its inverse is kept from then on: the remake would cost more than a
#: projection of this small grid)
SNAPPING = ["output.plots=false", "domain.nx=50", "domain.ny=10", "clot.n_boundary=30",
            "time.dt=5e-3", "clot.stiffness_factor=1e-2", "flow.inflow=poiseuille"]


def ring(n, r=0.2):
    th = np.linspace(0.0, 2 * np.pi, n + 1)[:-1]
    return np.c_[1.0 + r * np.cos(th), 0.5 + r * np.sin(th)]


def spd(m, seed):
    A = np.random.default_rng(seed).standard_normal((m, m))
    return 50.0 * np.eye(m) + 5.0 * (A @ A.T) / m


def comp(rows):
    return (2 * np.asarray(rows)[:, None] + np.arange(2)).ravel()


@pytest.fixture(scope="module")
def channel():
    sim = Simulation(sc.resolve("channel_quick", []))
    return sim.grid, sim.stepper


def test_kept_inverse_is_the_old_one_embedded(channel, monkeypatch):
    g, fl = channel
    # (so small a set on this grid would be remade at once: keep it all the same)
    monkeypatch.setattr(implicit, "LAG_MIN_COST", 0.0)
    X, ids, K1 = ring(12), np.arange(100, 112), spd(24, 0)
    a = ImplicitForce(g, solver="dense")
    a.prepare(X, K1, 1e-3, fl, ids=ids)
    a._lagged_step(np.ones(24))                  # (the inverse is made at its first use)
    N0, c = a.N.copy(), a.c
    keep = [0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11]   # bead 103 left, 200 and 201 joined
    X2 = np.vstack([X[keep] + 1e-3, [[1.0, 0.45], [1.05, 0.5]]])
    ids2, K2 = np.r_[ids[keep], 200, 201], spd(26, 1)
    a.prepare(X2, K2, 1e-3, fl, ids=ids2)
    assert a.rebuilds == 1 and np.array_equal(a.N, N0)     # neither N nor M made anew
    r = np.random.default_rng(2).standard_normal(26)
    d, Cd = a._lagged_step(r)
    # the old inverse on the components of the beads it knows, the identity on the others
    now, old = comp(range(len(keep))), comp(keep)
    rl = np.zeros(24)
    rl[old] = r[now]
    expect = r.copy()
    expect[now] = np.linalg.solve(np.eye(24) + N0 @ (c * K1), rl)[old]
    assert np.abs(d - expect).max() <= 1e-12 * np.abs(expect).max()
    # ... and the direction's stiffness product with this C, not the inverse's
    assert np.abs(Cd - c * K2 @ d).max() <= 1e-12 * np.abs(Cd).max()
    # a restart makes the same kept inverse: the same bits
    b = ImplicitForce(g, solver="dense")
    b.set_state(a.state(), K2, 1e-3, fl)
    assert not b.stale(X2, K2, ids=ids2)
    db, Cdb = b._lagged_step(r)
    assert np.array_equal(db, d) and np.array_equal(Cdb, Cd)
    # a set that shares too few markers with the inverse's: N and the inverse made anew
    ids3 = np.r_[ids2[:10], np.arange(300, 316)]
    X3 = np.vstack([X2[:10], ring(16, 0.1)])
    a.prepare(X3, spd(52, 3), 1e-3, fl, ids=ids3)
    assert a.rebuilds == 2 and a.N.shape == (52, 52)


def test_small_inverse_is_made_anew(channel):
    # where making the inverse costs less than a projection (a dozen markers on a
    # 64 x 16 grid), a new stiffness remakes it (exact for this C) instead of keeping it
    g, fl = channel
    X, K1, K2 = ring(12), spd(24, 0), spd(24, 1)
    a = ImplicitForce(g, solver="dense")
    a.prepare(X, K1, 1e-3, fl)
    a._lagged_step(np.ones(24))
    a.prepare(X, K2, 1e-3, fl)
    r = np.random.default_rng(2).standard_normal(24)
    d, Cd = a._lagged_step(r)
    expect = np.linalg.solve(np.eye(24) + a.N @ (a.c * K2), r)
    assert np.abs(d - expect).max() <= 1e-12 * np.abs(expect).max()


def run(steps, lag=True, sim=None):
    sim = sim or Simulation(sc.resolve("clot_quick", SNAPPING))
    ms = sim.integrator.coupling("clot").marker_solve
    ms.lag_stiffness = lag
    kept = projections = 0
    for _ in range(steps):
        sim.step()
        kept += ms._lagging and ms._embed is not None
        projections += ms.iterations
    return sim, ms, kept, projections


def test_kept_inverse_changes_the_cost_not_the_answer():
    X0 = Simulation(sc.resolve("clot_quick", SNAPPING)).clot.net.X.copy()
    a, ma, kept, pa = run(300, lag=True)
    b, mb, none, pb = run(300, lag=False)
    assert int((~a.clot.net.alive).sum()) > 20 and a.clot.net.n_beads == len(X0)
    assert kept > 100 and none == 0                 # a new marker set, inverse kept
    assert ma.rebuilds < mb.rebuilds                # fewer inverses made ...
    assert pa <= 1.5 * pb                           # ... for a few more directions
    moved = np.abs(b.clot.net.X - X0).max()
    diff = np.abs(a.clot.net.X - b.clot.net.X).max()
    assert moved > 5 * a.grid.hx and diff < 1e-6 * moved, (diff, moved)
    assert np.array_equal(a.clot.net.alive, b.clot.net.alive)


def test_restart_with_a_kept_inverse_continues_bit_for_bit(tmp_path):
    sim, ms, kept, _ = run(100)
    assert ms._lagging and ms._embed is not None and kept
    sim.save_checkpoint(tmp_path)
    run(30, sim=sim)
    again = Simulation(sc.resolve("clot_quick", SNAPPING))
    again.restore(tmp_path / "checkpoint.h5")
    ms2 = again.integrator.coupling("clot").marker_solve
    assert ms2._lagging and ms2._embed is not None
    run(30, sim=again)
    assert np.array_equal(again.clot.net.X, sim.clot.net.X)
    assert np.array_equal(again.stepper.u.getArray(), sim.stepper.u.getArray())


@pytest.mark.mpi
def test_kept_inverse_same_answer_on_two_ranks(tmp_path):
    # (the CA form's product is split by rows across the ranks: the kept inverse too)
    import h5py
    from conftest import run_cli
    args = ["run", "clot_quick", *SNAPPING, "time.steps=200", "--quiet"]
    out = {}
    for n in (None, 2):
        out[n] = tmp_path / f"r{n}"
        p = run_cli(args + ["--out", out[n]], n=n)
        assert p.returncode == 0, p.stderr
    with h5py.File(out[None] / "fields_final.h5") as a, h5py.File(out[2] / "fields_final.h5") as b:
        assert np.array_equal(a["bond_alive"][...], b["bond_alive"][...])
        assert int((~a["bond_alive"][...].astype(bool)).sum()) > 20
        X1, X2 = a["beads"][...], b["beads"][...]
        assert np.abs(X1 - X2).max() < 1e-9 * np.abs(X1).max()


@pytest.mark.mpi
def test_restart_with_a_kept_inverse_on_two_ranks(tmp_path):
    from conftest import stopped_run_continues
    # (stopped at step 100: the inverse is kept there, in a marker set it was not made
    # for, as test_restart_with_a_kept_inverse_continues_bit_for_bit checks serially)
    stopped_run_continues(["run", "clot_quick", *SNAPPING, "time.steps=160", "--quiet"],
                          tmp_path, 100, n=2)


def test_a_body_breaking_up_stays_in_dense_mode():
    # 'auto' takes GMRES above dense_max markers; a body whose boundary grows past it as
    # it breaks up keeps the dense solve and its kept inverse (up to twice dense_max)
    sim = Simulation(sc.resolve("clot_quick", SNAPPING))
    ms = sim.integrator.coupling("clot").marker_solve
    ms.dense_max = 35                        # (30 boundary beads at the build, 43 later)
    above = 0
    for _ in range(200):
        sim.step()
        assert ms.mode == "dense"
        above += ms.n > ms.dense_max
    assert above > 50 and ms.choose_mode(ms.n) == "krylov"
    # ... but not past AUTO_DENSE_GROWTH times it
    ms.dense_max = 20
    run(40, sim=sim)
    assert ms.mode == "krylov"
