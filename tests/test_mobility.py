"""The markers' mobility N = J P J^T read off the projection's lattice Green's function
(clot_petsc.ib.mobility) against N measured by projections, and the dense marker solve
built on it."""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.ib.implicit import ImplicitForce
from clot_petsc.ib.mobility import (DIRICHLET, NEUMANN, BoxMobility, FaceMobility, box_ends,
                                    projection_tables)
from clot_petsc.simulation import Simulation
from conftest import restart_continues


def probed_and_kernel(scene, X, ends=None, overrides=()):
    """N of markers X (n, 2) measured by 2 n projections of the scene's flow, and read
    off the tables of the box with ``ends`` (default: the module's rule)."""
    sim = Simulation(sc.resolve(scene, list(overrides)))
    imp = ImplicitForce(sim.grid, solver="dense", mobility="probe")
    # (a stiffness that couples every marker: one group, the whole N)
    imp.prepare(X, 50.0 * np.eye(2 * len(X)) + 1.0, 1e-3, sim.stepper)
    g = sim.grid
    Na = BoxMobility(g.nx, g.ny, g.hx, g.hy, ends).matrix(*imp._all_columns(X))
    return imp.N, Na, g


def markers(g):
    """A ring in the channel, markers on both walls, at the inflow and near the outflow:
    every mirror of the box is used."""
    th = np.linspace(0.0, 2 * np.pi, 17)[:-1]
    ring = np.c_[1.3 + 0.25 * np.cos(th), 0.55 + 0.25 * np.sin(th)]
    walls = np.array([[0.6, 0.004], [0.7, 0.3 * g.hy], [0.9, g.ly - 0.2 * g.hy],
                      [0.5 * g.hx, 0.4], [0.02, 0.02], [g.lx - 2.5 * g.hx, 0.5]])
    return np.vstack([ring, walls])


@pytest.mark.parametrize("overrides", [[], ["domain.nx=72", "domain.ny=20"]],
                         ids=["square cells", "hx != hy"])
def test_kernel_mobility_is_the_projections_mobility(overrides):
    sim = Simulation(sc.resolve("channel_quick", overrides))
    X = markers(sim.grid)
    ends = ((0, NEUMANN), (sim.grid.nx, DIRICHLET))
    N, Na, g = probed_and_kernel("channel_quick", X, ends, overrides=overrides)
    # the whole channel as the box (no flux at the inflow, p = 0 at the outflow): the
    # solver's projection itself, to round-off
    assert np.abs(Na - N).max() <= 1e-10 * np.abs(N).max()
    assert np.array_equal(Na, Na.T)


def test_mobility_kept_in_the_faces_is_the_dense_one():
    # N = J_S P_S J_S^T over the union S of the markers' stencil faces is the dense N
    # (to round-off), its product too; J_S reads u faces into x rows, v faces into y rows
    sim = Simulation(sc.resolve("channel_quick", []))
    g = sim.grid
    X = markers(g)
    imp = ImplicitForce(g, solver="dense")
    imp.follow(X)
    box = BoxMobility(g.nx, g.ny, g.hx, g.hy)
    Ju, Jv = imp._all_columns(X)
    N, face = box.matrix(Ju, Jv), box.faces(Ju, Jv)
    m = len(np.unique(Ju.indices)) + len(np.unique(Jv.indices))
    assert face.PS.shape == (m, m) and face.shape == N.shape
    assert np.array_equal(face.PS, face.PS.T)
    assert np.abs(face.toarray() - N).max() <= 1e-13 * np.abs(N).max()
    w = np.random.default_rng(0).standard_normal(len(N))
    assert np.abs(face @ w - N @ w).max() <= 1e-13 * np.abs(N @ w).max()
    nu = len(np.unique(Ju.indices))
    JS = face.JS.tocoo()
    assert np.all((JS.row % 2 == 0) == (JS.col < nu))


def test_box_closed_beyond_the_markers_changes_N_little():
    # the box closed one channel height beyond the rightmost marker (the default rule
    # away from the outflow)
    sim = Simulation(sc.resolve("clot_quick", []))
    g = sim.grid
    th = np.linspace(0.0, np.pi, 21)
    X = np.c_[1.0 + 0.25 * np.cos(th), 0.25 * np.sin(th) + 0.3 * g.hy]
    N, Na, _ = probed_and_kernel("clot_quick", X)
    (xl, kl), (xr, kr) = box_ends(g.nx, g.ny, 0, int(1.25 / g.hx))
    assert (xl, kl, kr) == (0, NEUMANN, NEUMANN) and xr < g.nx   # (a shorter box indeed)
    rel = np.linalg.norm(Na - N) / np.linalg.norm(N)
    assert 1e-12 < rel < 1e-3, rel
    ev = np.linalg.eigvalsh(Na)
    assert ev[0] >= -1e-12 * ev[-1]                         # positive semi-definite


def test_projection_tables_are_a_projection():
    # applied to a periodic field, the tables' convolution is idempotent and leaves a
    # divergence-free field: P^2 = P, D P = 0
    mx, my, hx, hy = 16, 12, 0.1, 0.07
    T = projection_tables(mx, my, hx, hy)
    rng = np.random.default_rng(3)
    u, v = rng.standard_normal((2, my, mx))
    conv = lambda t, f: np.real(np.fft.ifft2(np.fft.fft2(t) * np.fft.fft2(f)))  # noqa
    Tvu = np.roll(T["uv"][::-1, ::-1], (1, 1), axis=(0, 1))     # P_vu(d) = P_uv(-d)

    def P(u, v):
        return conv(T["uu"], u) + conv(T["uv"], v), conv(Tvu, u) + conv(T["vv"], v)
    pu, pv = P(u, v)
    qu, qv = P(pu, pv)
    assert np.allclose(qu, pu, atol=1e-12) and np.allclose(qv, pv, atol=1e-12)
    div = (pu - np.roll(pu, 1, axis=1)) / hx + (pv - np.roll(pv, 1, axis=0)) / hy
    assert np.abs(div).max() < 1e-11 * np.abs(u).max() / hx


def soft_clot_run(steps, *overrides):
    """The soft clot_quick clot after ``steps`` steps (marker solve to 1e-10): its start,
    its beads, its marker solve and the directions it took in all."""
    sim = Simulation(sc.resolve("clot_quick", ["clot.stiffness_factor=1",
                                               "flow.inflow=poiseuille",
                                               "clot.implicit_rtol=1e-10", *overrides]))
    X0 = sim.clot.net.X.copy()
    its = 0
    for _ in range(steps):
        sim.step()
        its += sim.integrator.coupling("clot").marker_solve.iterations
    return X0, sim.clot.net.X.copy(), sim.integrator.coupling("clot").marker_solve, its


def test_kernel_and_probed_dense_solves_give_the_same_clot():
    # the default (kernel) and the probed mobility make the same lagged inverse to
    # round-off, and each solve iterates to clot.implicit_rtol: the same clot, in as
    # many directions; the kernel's rebuilds cost no projection
    out = {m: soft_clot_run(60, f"clot.implicit_mobility={m}") for m in ("kernel", "probe")}
    assert out["kernel"][2].probes == 0 and out["probe"][2].probes > 0
    X0, hx = out["probe"][0], out["probe"][2].grid.hx
    moved = np.abs(out["probe"][1] - X0).max()
    assert moved > 0.1 * hx
    assert np.abs(out["kernel"][1] - out["probe"][1]).max() <= 1e-7 * moved
    # an inverse as good as the probed one: no more directions
    assert out["kernel"][3] <= 1.05 * out["probe"][3], out


def test_unknown_mobility_is_refused():
    from clot_petsc.grid.mac import MACGrid
    with pytest.raises(ValueError, match="mobility must be one of"):
        ImplicitForce(MACGrid(5.0, 1.0, 50, 10), mobility="fft")


def test_factored_lagged_inverse_gives_the_same_clot(monkeypatch):
    # many markers keep the lagged inverse as factors instead of CA: the Cholesky factor
    # of C^{-1} + N where C is positive definite (this anchored clot), else the LU
    # factors of I + N C -- the same preconditioner, so the same directions and the same
    # clot to round-off
    from clot_petsc.ib import implicit, lagged
    out = {}
    for form, factor_from, rcond in (("maps", 10 ** 9, 1e-10), ("cholesky", 1, 1e-10),
                                     ("lu", 1, 2.0)):
        monkeypatch.setattr(implicit, "FACTOR_FROM", factor_from)
        monkeypatch.setattr(lagged, "CHOLESKY_MIN_RCOND", rcond)
        out[form] = soft_clot_run(40)
    imp = {f: o[2] for f, o in out.items()}
    for form in out:
        assert imp[form].inverse_forms == [form]
    assert not imp["maps"]._factored
    X0 = out["maps"][0]
    moved = np.abs(out["maps"][1] - X0).max()
    assert moved > 0.1 * imp["maps"].grid.hx
    for form in ("cholesky", "lu"):
        assert out[form][3] == out["maps"][3], form
        assert np.abs(out[form][1] - out["maps"][1]).max() <= 1e-9 * moved, form


def _forced_refresh(monkeypatch, cost=None):
    """Make the dense solve refresh N before every step's first direction (as after a
    lagged inverse that failed within a step), recording (step, eager after the
    refresh's test) each time; ``cost``: the rebuild's cost the test weighs."""
    from clot_petsc.ib import implicit
    seen = []
    original = implicit.ImplicitForce._refresh

    def refresh(self, fluid, step):
        self._eager, before = True, self.rebuilds
        original(self, fluid, step)
        seen.append((step, self.rebuilds > before, self._eager))
    monkeypatch.setattr(implicit.ImplicitForce, "_refresh", refresh)
    if cost is not None:
        monkeypatch.setattr(implicit.ImplicitForce, "_rebuild_cost", lambda self: cost)
    return seen


def test_refresh_before_the_first_direction_gives_the_same_clot(monkeypatch):
    # N made anew at each step's markers before its first direction (the refresh a
    # failed lagged inverse switches on): each step's solve still iterates to
    # clot.implicit_rtol, so the same clot; with an inverse made at the step's own
    # markers no step needs more directions than with the lagged one
    lagged = soft_clot_run(40)
    seen = _forced_refresh(monkeypatch)
    fresh = soft_clot_run(40)
    assert sum(made for _, made, _ in seen) >= 39
    X0 = lagged[0]
    moved = np.abs(lagged[1] - X0).max()
    assert moved > 0.1 * lagged[2].grid.hx
    assert np.abs(fresh[1] - lagged[1]).max() <= 1e-7 * moved
    assert fresh[3] <= lagged[3], (fresh[3], lagged[3])
    assert fresh[2].rebuilds >= 40 > lagged[2].rebuilds


def test_refresh_stays_on_only_while_a_lagged_inverse_would_cost_more(monkeypatch):
    # the refresh's test weighs the directions the replaced inverse would need (its
    # error's largest gain, measured in marker space) against a rebuild's cost: with a
    # free rebuild it stays on, with a prohibitive one it turns itself off
    on = _forced_refresh(monkeypatch, cost=0.0)
    soft_clot_run(5, "clot.stiffness_factor=1e4")
    assert sum(made for _, made, _ in on) >= 4
    assert all(eager for _, made, eager in on if made)
    monkeypatch.undo()
    off = _forced_refresh(monkeypatch, cost=1e9)
    soft_clot_run(5, "clot.stiffness_factor=1e4")
    assert sum(made for _, made, _ in off) >= 4
    assert not any(eager for _, made, eager in off if made)


@pytest.mark.parametrize("cost", [0.0, 1e9])
def test_restart_with_the_refresh_continues_bit_for_bit(monkeypatch, tmp_path, cost):
    # whether the refresh is on, and the form of the inverse it made, are part of the
    # checkpoint: a run stopped with the refresh on (a free rebuild: its own test keeps
    # it on for this stiff clot), or after it has turned itself off leaving a factored
    # inverse (a prohibitive rebuild: off after the first refresh, and never rebuilt
    # again), continues exactly as the uninterrupted one
    from clot_petsc.ib import implicit
    monkeypatch.setattr(implicit.ImplicitForce, "_rebuild_cost", lambda self: cost)
    overrides = ["clot.stiffness_factor=1e4", "flow.inflow=poiseuille",
                 "clot.implicit_rtol=1e-10"]

    def simulation(refresh_on):
        sim = Simulation(sc.resolve("clot_quick", overrides))
        sim.integrator.coupling("clot").marker_solve._eager = refresh_on
        return sim
    part = simulation(True)
    imp = part.integrator.coupling("clot").marker_solve
    for stop in range(1, 11):
        part.step()
        # (stopped where the state is the one to carry over: on at step 10, or the
        # first step after the refresh turned itself off, before a new stiffness remakes
        # the inverse as CA)
        if (imp._eager if cost == 0.0 else not imp._eager) and imp._factored and (
                cost != 0.0 or stop == 10):
            break
    assert imp._factored and imp._eager == (cost == 0.0)
    full = simulation(True)
    for _ in range(stop + 10):
        full.step()
    part.save_checkpoint(tmp_path)
    again = simulation(False)      # (on only where the checkpoint says so)
    again.restore(tmp_path / "checkpoint.h5")
    restored = again.integrator.coupling("clot").marker_solve
    assert restored._eager == imp._eager and restored._factored
    for _ in range(10):
        again.step()
    assert np.array_equal(again.clot.net.X, full.clot.net.X)
    assert np.array_equal(again.stepper.u.getArray(), full.stepper.u.getArray())


def _face_form(monkeypatch, on):
    """Keep the kernel N in the markers' faces always (on) or never."""
    from clot_petsc.ib import implicit
    monkeypatch.setattr(implicit, "FACE_FORM_MAX", 1e9 if on else 0.0)


def test_face_kept_lagged_inverse_gives_the_same_clot(monkeypatch):
    # the lagged inverse by Woodbury's identity in the markers' faces is the same
    # preconditioner as the bead-space one (exactly, in exact arithmetic): the same
    # directions and the same clot to round-off
    out = {}
    for on in (False, True):
        _face_form(monkeypatch, on)
        out[on] = soft_clot_run(40)
    assert out[True][2].inverse_forms == ["faces"]
    assert out[False][2].inverse_forms == ["maps"]
    X0 = out[False][0]
    moved = np.abs(out[False][1] - X0).max()
    assert moved > 0.1 * out[False][2].grid.hx
    assert out[True][3] == out[False][3]
    assert np.abs(out[True][1] - out[False][1]).max() <= 1e-9 * moved


def test_restart_with_the_face_kept_inverse_continues_bit_for_bit(monkeypatch, tmp_path):
    # the face-kept N (J_S, P_S) is part of the checkpoint, and the inverse made from it
    # on restart is the one the run had
    _face_form(monkeypatch, True)

    def face_kept(sim):
        assert isinstance(sim.integrator.coupling("clot").marker_solve.N, FaceMobility)
    restart_continues("clot_quick", ["clot.stiffness_factor=1e4", "flow.inflow=poiseuille"],
                      tmp_path, restored=face_kept)
