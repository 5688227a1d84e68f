"""Large problems: the Krylov marker solve against the dense one, its stability and
restarts, the condensed stiffness held in sparse pieces, the builders, and the memory
estimate of `check` against a measured peak."""
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp

from clot_petsc import scene as sc
from clot_petsc.clot import network as nw
from clot_petsc.clot.network import BOUNDARY, INTERIOR
from clot_petsc.clot.stiffness import BoundaryResponse, material_stiffness
from clot_petsc.markerspace import SparseFactor
from clot_petsc.ib.implicit import ImplicitForce
from clot_petsc.simulation import Simulation
from conftest import ROOT, run_cli


def run(scene, steps, *overrides):
    sim = Simulation(sc.resolve(scene, ["flow.inflow=poiseuille", *overrides]))
    cus = []
    for _ in range(steps):
        sim.step()
        cus.append(sim.integrator.coupling("clot").marker_solve.CU.copy())
    return sim, cus


def test_krylov_equals_dense_on_the_thesis_clot():
    """Same discretisation, two linear solves: equal to the GMRES tolerance."""
    dense, cu_d = run("thesis_re346_f1e5", 15, "clot.implicit_solver=dense",
                      "clot.implicit_rtol=1e-10")
    kry, cu_k = run("thesis_re346_f1e5", 15, "clot.implicit_solver=krylov",
                    "clot.implicit_rtol=1e-10")
    assert dense.integrator.coupling("clot").marker_solve.mode == "dense" and kry.integrator.coupling("clot").marker_solve.mode == "krylov"
    assert kry.integrator.coupling("clot").marker_solve.N is None                    # no N was built
    assert 0 < kry.integrator.coupling("clot").marker_solve.iterations < 200 and kry.integrator.coupling("clot").marker_solve.residual <= 1e-10
    for a, b in zip(cu_d, cu_k):                          # the implicit force, each step
        assert np.abs(a - b).max() <= 1e-7 * np.abs(a).max()
    start = Simulation(sc.resolve("thesis_re346_f1e5")).clot.net.X
    moved = np.abs(dense.clot.net.X - start).max()
    assert moved > 1e-5
    assert np.abs(dense.clot.net.X - kry.clot.net.X).max() <= 1e-7 * moved
    for f in ("u", "v"):
        a, b = getattr(dense.stepper, f).getArray(), getattr(kry.stepper, f).getArray()
        assert np.abs(a - b).max() <= 1e-8 * np.abs(a).max()


def test_krylov_equals_dense_with_force_corrections():
    """A soft clot whose steps often need a force correction (the chord step of the
    end-of-step force): both marker solves correct it alike, to their tolerance."""
    out = {}
    for solver in ("dense", "krylov"):
        sim, _ = run("clot_quick", 40, "clot.stiffness_factor=1",
                     f"clot.implicit_solver={solver}", "clot.implicit_rtol=1e-9")
        h = sim.clot.history
        assert sum(r["force_corrections"] for r in h) >= 10
        err = [np.hypot(r["force_x"] + r["adhesion_x"], r["force_y"] + r["adhesion_y"])
               / np.hypot(r["force_x"], r["force_y"]) for r in h]
        assert max(err) <= sim.clot.balance_tol + 1e-9
        out[solver] = sim.clot.net.X.copy()
    start = Simulation(sc.resolve("clot_quick")).clot.net.X
    moved = np.abs(out["dense"] - start).max()
    assert np.abs(out["dense"] - out["krylov"]).max() <= 1e-7 * moved


def test_krylov_stable_at_factor_1e5():
    """200 steps of the thesis clot at its stiffness: bounded energy, no creeping growth."""
    sim = Simulation(sc.resolve("thesis_re346_f1e5", ["flow.inflow=poiseuille",
                                                      "clot.implicit_solver=krylov"]))
    energy = []
    for _ in range(200):
        sim.step()
        sim.check_health()
        energy.append(sim.kinetic_energy)
    h = sim.clot.history
    # the clot creeps under the flow (2 % strain in 200 steps, as in the dense mode) ...
    stretch = np.array([r["max_stretch"] for r in h])
    assert stretch.max() < 1.05 and np.all(np.diff(stretch[100:]) < 2e-4)
    # ... ever more slowly, and the flow's energy stays that of the driven channel
    speeds = np.array([r["mean_boundary_speed"] for r in h])
    assert np.isfinite(speeds).all() and speeds[20:].max() < 0.01
    assert speeds[-1] <= speeds[100] <= speeds[20]
    assert max(energy) <= 1.05 * energy[0]
    assert all(r["snes_residual"] <= r["snes_tolerance"] for r in h)
    assert sim.integrator.coupling("clot").marker_solve.residual <= sim.integrator.coupling("clot").marker_solve.rtol


def same_results(a, b):
    import h5py
    with h5py.File(a / "fields_final.h5") as fa, h5py.File(b / "fields_final.h5") as fb:
        for k in ("u", "v", "p", "beads", "bond_alive"):
            assert np.array_equal(fa[k][...], fb[k][...]), k
    assert (a / "diagnostics.csv").read_text() == (b / "diagnostics.csv").read_text()


@pytest.mark.parametrize("ranks", [None, 2])
def test_krylov_restart_bit_for_bit(tmp_path, ranks):
    args = ["run", "clot_quick", "time.steps=30", "clot.implicit_solver=krylov",
            "output.plots=false", "--quiet"]
    full, part = tmp_path / "full", tmp_path / "part"
    p = run_cli(args + ["--out", full], n=ranks)
    assert p.returncode == 0, p.stderr
    p = run_cli(args + ["--out", part, "--stop-after", "13"], n=ranks)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    p = run_cli(["run", "--restart", part, "--quiet"], n=ranks)
    assert p.returncode == 0, p.stderr
    same_results(full, part)


def test_three_clots_krylov_equals_dense():
    dense, _ = run("three_clots", 6, "clot.implicit_solver=dense", "clot.implicit_rtol=1e-10")
    kry, _ = run("three_clots", 6, "clot.implicit_solver=krylov", "clot.implicit_rtol=1e-10")
    start = Simulation(sc.resolve("three_clots")).clot.net.X
    moved = np.abs(dense.clot.net.X - start).max()
    assert np.abs(dense.clot.net.X - kry.clot.net.X).max() <= 1e-6 * moved


def test_auto_mode_follows_the_marker_count():
    from clot_petsc.grid import MACGrid
    imp = ImplicitForce(MACGrid(5.0, 1.0, 50, 10), solver="auto", dense_max=100)
    assert imp.choose_mode(100) == "dense" and imp.choose_mode(101) == "krylov"
    imp.solver = "dense"
    assert imp.choose_mode(10 ** 6) == "dense"
    with pytest.raises(ValueError):
        ImplicitForce(MACGrid(5.0, 1.0, 50, 10), solver="lu")
    sim = Simulation(sc.resolve("clot_quick", ["flow.inflow=poiseuille"]))
    # 60 boundary beads: above, so GMRES
    sim.integrator.coupling("clot").marker_solve.dense_max = 10
    sim.step()
    assert sim.integrator.coupling("clot").marker_solve.mode == "krylov"


@pytest.fixture(scope="module")
def clot():
    net = nw.semi_ellipse(1.0, 0.25, 0.25, n_boundary=60, min_spacing=0.02, seed=3)
    moving = np.flatnonzero(net.kind == BOUNDARY)
    return net, moving


def test_condensed_stiffness_matches_the_dense_schur_complement(clot):
    net, moving = clot
    r = BoundaryResponse(net, 7.0)
    K = r.update(net.X, net.alive, moving)
    S = material_stiffness(net, net.X, 7.0, net.alive).toarray()
    interior = np.flatnonzero(net.kind == INTERIOR)
    bi = np.stack([2 * moving, 2 * moving + 1], axis=1).ravel()
    ii = np.stack([2 * interior, 2 * interior + 1], axis=1).ravel()
    ref = S[np.ix_(bi, bi)] - S[np.ix_(bi, ii)] @ np.linalg.solve(S[np.ix_(ii, ii)],
                                                                 S[np.ix_(ii, bi)])
    u = np.random.default_rng(0).standard_normal(len(bi))
    assert np.allclose(K @ u, ref @ u, rtol=1e-10, atol=1e-10 * np.abs(ref @ u).max())
    assert not K.dense_known                       # applying it made no dense matrix
    assert np.allclose(K.toarray(), 0.5 * (ref + ref.T), atol=1e-9 * np.abs(ref).max())
    assert K.dense_known and np.allclose(K @ u, ref @ u, atol=1e-9 * np.abs(ref @ u).max())


def test_condensed_force_kernel_matches_dense_schur_force(clot):
    # F0 = F_b - S_bi S_ii^{-1} F_i: the one-pass C kernel (on SuperLU's factors) against
    # dense numpy; its triangular solves against SuperLU's own; its argument checks
    from clot_petsc import _condense
    net, moving = clot
    r = BoundaryResponse(net, 7.0)
    r.update(net.X, net.alive, moving)
    assert r._fast is not None                     # a small interior: the C path
    S = material_stiffness(net, net.X, 7.0, net.alive).toarray()
    interior = np.flatnonzero(net.kind == INTERIOR)
    bi = np.stack([2 * moving, 2 * moving + 1], axis=1).ravel()
    ii = np.stack([2 * interior, 2 * interior + 1], axis=1).ravel()
    F = np.random.default_rng(4).standard_normal((net.n_beads, 2))
    ref = F.ravel()[bi] - S[np.ix_(bi, ii)] @ np.linalg.solve(S[np.ix_(ii, ii)], F.ravel()[ii])
    got = r.force(F).ravel()
    assert np.allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    b = F.ravel()[ii]
    assert np.allclose(r._fast.solve(b), r.lu.solve(b), rtol=1e-12, atol=0)
    x = np.linspace(-1.0, 1.0, b.size)
    r._fast.subtract_solve(b, x)                   # the equilibrium's chord step, in place
    assert np.array_equal(x, np.linspace(-1.0, 1.0, b.size) - r._fast.solve(b))
    with pytest.raises(ValueError, match="F must be"):
        r._fast.boundary_force(F[:3], np.empty((len(moving), 2)))
    with pytest.raises(ValueError, match="S_bi must be"):
        _condense.CondensedForce(r.lu.lu, r.SibT[:, :-1], moving, interior)
    # the SPD interior is factorised as L D L^T, and the kernel keeps L alone; a general
    # LU (an unsymmetric matrix) keeps L and U
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    n_ii = r.lu.lu.shape[0]
    assert r._fast.symmetric and r._fast.stored == r.lu.lu.L.nnz - n_ii
    Sii = S[np.ix_(ii, ii)]
    A = Sii + 0.3 * np.triu(Sii, 1)                   # no longer symmetric
    general = spla.splu(sp.csc_matrix(A), permc_spec="COLAMD")
    g = _condense.CondensedForce(general, r.SibT, moving, interior)
    assert not g.symmetric and g.stored == general.L.nnz + general.U.nnz - 2 * n_ii
    out = np.empty((len(moving), 2))
    g.boundary_force(F, out)
    want = F.ravel()[bi] - S[np.ix_(bi, ii)] @ np.linalg.solve(A, F.ravel()[ii])
    assert np.allclose(out.ravel(), want, rtol=0, atol=1e-10 * np.abs(want).max())
    assert np.allclose(g.solve(b), general.solve(b), rtol=1e-12, atol=0)


def test_dense_condensation_in_blocks_equals_one_block(clot, monkeypatch):
    import clot_petsc.markerspace as st
    net, moving = clot
    whole = BoundaryResponse(net, 3.0).update(net.X, net.alive, moving).toarray()
    monkeypatch.setattr(st, "DENSE_BLOCK_DOUBLES", 500)   # a few columns a block
    blocks = BoundaryResponse(net, 3.0).update(net.X, net.alive, moving).toarray()
    assert np.allclose(whole, blocks, rtol=0, atol=1e-12 * np.abs(whole).max())


@pytest.mark.parametrize("packages", [SparseFactor.SPD, SparseFactor.GENERAL])
def test_petsc_factorisation_equals_scipy(clot, packages):
    net, _ = clot
    interior = np.flatnonzero(net.kind == INTERIOR)
    ii = np.stack([2 * interior, 2 * interior + 1], axis=1).ravel()
    A = material_stiffness(net, net.X, 2.0, net.alive)[ii][:, ii]
    if packages is SparseFactor.GENERAL:
        A = A + sp.random(A.shape[0], A.shape[0], density=0.01, random_state=1)
    a, b = SparseFactor(A, packages, petsc_min=10 ** 9), SparseFactor(A, packages, petsc_min=0)
    assert a.ksp is None and b.ksp is not None, b.package
    rhs = np.random.default_rng(1).standard_normal((A.shape[0], 3))
    for x in (rhs[:, 0], rhs):
        ya, yb = a.solve(x), b.solve(x)
        assert ya.shape == yb.shape == x.shape
        assert np.allclose(ya, yb, rtol=1e-9, atol=1e-9 * np.abs(ya).max())
        assert np.allclose(A @ yb, x, atol=1e-8 * np.abs(x).max())


def test_obstacle_dense_stiffness_in_krylov_mode():
    """A tethered body hands a dense K: the Krylov mode takes it as it is."""
    base = Simulation(sc.resolve("obstacle_cylinder", ["time.steps=5"]))
    base.integrator.coupling("obstacle").marker_solve.rtol = 1e-11
    kry = Simulation(sc.resolve("obstacle_cylinder", ["time.steps=5"]))
    solve = kry.integrator.coupling("obstacle").marker_solve
    solve.solver, solve.rtol = "krylov", 1e-11
    for _ in range(5):
        base.step()
        kry.step()
    assert kry.integrator.coupling("obstacle").marker_solve.mode == "krylov"
    assert np.allclose(base.obstacle.X, kry.obstacle.X, rtol=0, atol=1e-12)
    a, b = base.stepper.u.getArray(), kry.stepper.u.getArray()
    assert np.abs(a - b).max() <= 1e-8 * np.abs(a).max()


def test_convex_outline_skips_the_triangle_test_with_the_same_network(monkeypatch):
    fast = nw.semi_ellipse(1.0, 0.3, 0.2, n_boundary=80, seed=2)
    monkeypatch.setattr(nw, "_convex", lambda V: False)
    slow = nw.semi_ellipse(1.0, 0.3, 0.2, n_boundary=80, seed=2)
    for k in ("X", "kind", "bonds", "triangles", "tri_bonds"):
        assert np.array_equal(getattr(fast, k), getattr(slow, k)), k
    assert nw._convex.__name__ == "<lambda>"


def test_convex_test():
    assert nw._convex(np.array([[0, 0], [1, 0], [2, 0], [2, 1], [0, 1]]))
    assert not nw._convex(np.array([[0, 0], [2, 0], [2, 2], [1, 0.5], [0, 2]]))


PEAK = """
import json, sys
from clot_petsc import scene as sc
from clot_petsc.simulation import Simulation
from clot_petsc.checks import estimates
scene = sc.resolve(sys.argv[1], sys.argv[2:])
sim = Simulation(scene)
for _ in range(3):
    sim.step()
hwm = [int(ln.split()[1]) * 1024 for ln in open('/proc/self/status') if ln.startswith('VmHWM')]
print(json.dumps(dict(peak=hwm[0], estimate=estimates(scene)['memory_per_rank_bytes'])))
"""


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs /proc (Linux)")
@pytest.mark.parametrize("scene,overrides", [
    ("channel", ["domain.nx=1000", "domain.ny=200", "flow.inflow=poiseuille"]),
    ("thesis_re346_f1e5", ["domain.nx=500", "domain.ny=100", "clot.n_boundary=180",
                           "clot.interior_spacing=0.5", "flow.inflow=poiseuille"]),
])
def test_memory_estimate_within_30_percent_of_the_peak(scene, overrides):
    p = subprocess.run([sys.executable, "-c", PEAK, scene] + overrides, capture_output=True,
                       text=True, cwd=ROOT, timeout=300, env=dict(os.environ))
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert 0.7 * r["peak"] <= r["estimate"] <= 1.3 * r["peak"], r


def test_krylov_sparse_block_preconditioner_equals_dense(monkeypatch):
    """Past DENSE_CONDENSE_MAX the preconditioner keeps the interior beads as unknowns of
    a sparse block system instead of forming K_eff: same answer."""
    import clot_petsc.ib.implicit as im
    dense, cu_d = run("clot_quick", 5, "clot.implicit_solver=dense", "clot.implicit_rtol=1e-10")
    monkeypatch.setattr(im, "DENSE_CONDENSE_MAX", 0)
    kry, cu_k = run("clot_quick", 5, "clot.implicit_solver=krylov", "clot.implicit_rtol=1e-10")
    assert kry.integrator.coupling("clot").marker_solve._pc_block is not None
    assert not kry.clot.response.K.dense_known
    for a, b in zip(cu_d, cu_k):
        assert np.abs(a - b).max() <= 1e-7 * np.abs(a).max()


def _gmres_cycle(cyc, A, M, target):
    """Run one flexible GMRES cycle on A x = r0 with the preconditioner M; the solution."""
    while True:
        p = M @ cyc.basis
        est, hn = cyc.add(p, p, A @ p)
        if est <= target or hn == 0.0 or cyc.full:
            return cyc.solution()


def test_arnoldi_restart_gives_the_numbers_of_a_new_cycle():
    """A GMRES cycle begun in the arrays of an earlier one (of another length) is the
    same, bit for bit, as one in new arrays."""
    from clot_petsc.ib.implicit import FlexibleArnoldi
    rng = np.random.default_rng(3)
    n2, m = 60, 25
    A = np.eye(n2) + 0.3 * rng.standard_normal((n2, n2)) / np.sqrt(n2)
    M = np.eye(n2) + 0.01 * rng.standard_normal((n2, n2))
    r0, r1 = rng.standard_normal(n2), rng.standard_normal(n2)
    used = FlexibleArnoldi(r0, m)
    _gmres_cycle(used, A, M, 1e-3)                  # stops part way
    assert 0 < used.k < m
    again = _gmres_cycle(used.restart(r1), A, M, 0.0)  # runs to the full m
    fresh = _gmres_cycle(FlexibleArnoldi(r1, m), A, M, 0.0)
    for a, b in zip(again, fresh):
        assert np.array_equal(a, b)
    used.restart(r0)
    short = _gmres_cycle(used, A, M, 1e-3)
    ref = _gmres_cycle(FlexibleArnoldi(r0, m), A, M, 1e-3)
    for a, b in zip(short, ref):
        assert np.array_equal(a, b)
    assert used.fits(n2, m) and not used.fits(n2, m + 1) and not used.fits(n2 + 2, m)
