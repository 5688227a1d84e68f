"""The fluid-clot coupling: stability where the thesis's explicit scheme fails, agreement
where both are stable, an elastic ring with a known end state, and model invariants."""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.clot.model import ClotModel
from clot_petsc.clot.network import BOUNDARY, Network
from clot_petsc.coupling.integrator import CoupledIntegrator
from clot_petsc.coupling.schemes import make_coupling
from clot_petsc.errors import SimulationError
from clot_petsc.fluid.inflow import SteadyProfile
from clot_petsc.fluid.stepper import Stepper
from clot_petsc.grid import MACGrid
from clot_petsc.simulation import Simulation
from clot_petsc.units import Scales


def clot_sim(*overrides):
    return Simulation(sc.resolve("clot_quick", list(overrides)))


def run_steps(sim, n):
    for _ in range(n):
        sim.step()
    return sim


def test_explicit_coupling_blows_up_at_thesis_stiffness():
    """Factor 1e5 (eta* ~ 950): docs/model.md's stability estimate predicts growth ~100x per step."""
    sim = clot_sim("clot.coupling=explicit", "flow.inflow=poiseuille")
    with pytest.raises(SimulationError):
        run_steps(sim, 40)


def test_implicit_coupling_stable_at_thesis_stiffness():
    sim = run_steps(clot_sim("clot.coupling=implicit", "flow.inflow=poiseuille"), 60)
    h = sim.clot.history
    assert max(r["max_stretch"] for r in h) < 1.01
    speeds = np.array([r["mean_boundary_speed"] for r in h])
    # the impulsive start (Poiseuille through the clot) jolts the first steps, then the
    # clot creeps slowly and does not accelerate
    assert np.all(np.isfinite(speeds)) and speeds[5:].max() < 0.01
    assert speeds[-1] <= 1.1 * speeds[len(speeds) // 2]


def test_end_of_step_marker_velocity_is_the_interpolated_velocity():
    """Backward Euler's consistency: the markers move with J u^{n+1} interpolated from
    the corrected field, and the U the implicit force assumed is within the solve's
    tolerance of it, at every step; also across rebuilds of the lagged inverse."""
    sim = clot_sim("flow.inflow=poiseuille", "clot.implicit_rebuild=1e-5")
    imp = sim.integrator.coupling("clot").marker_solve
    imp.payback = 0.0       # rebuilt as soon as it is poor, not when a rebuild pays
    for _ in range(8):
        sim.step()
        assert imp.mode == "dense"
        measured = imp.interpolate(sim.stepper.u, sim.stepper.v)
        U = sim.integrator.record("clot").U
        assert np.array_equal(U.reshape(-1), measured)
        # the residual J u^{n+1} - U_assumed, relative to ||J u_p||, is what the solve
        # bounds; ||J u_p|| >= ||J u^{n+1}|| here (the clot slows the flow at its markers)
        assert imp.residual <= imp.rtol
        assert np.linalg.norm(imp.U - measured) <= 2 * imp.rtol * max(
            np.linalg.norm(measured), np.linalg.norm(imp.U))
        # the correction J^T C U reaches no dummy v face (the upper-wall row stays 0)
        g = sim.grid
        if g.owned.ye == g.ny:
            assert np.all(g.owned_array(imp._dv)[-1] == 0.0)
            assert np.all(g.owned_array(sim.stepper.v)[-1] == 0.0)
    assert imp.rebuilds > 2


def test_snes_residual_below_tolerance_every_step():
    sim = run_steps(clot_sim("flow.inflow=poiseuille"), 30)
    for r in sim.clot.history:
        assert r["snes_residual"] <= r["snes_tolerance"], r


def test_adhesion_balances_force_on_fluid():
    """What the clot pushes on the fluid, the anchors take from the wall (implicit).

    The fluid feels the linearised end-of-step force with a lagged stiffness; the anchors
    the exact bond forces of the end-of-step state: they agree to the linearisation.
    """
    sim = run_steps(clot_sim("flow.inflow=poiseuille"), 20)
    r = sim.clot.history[-1]
    assert abs(r["force_x"]) > 0
    assert r["adhesion_x"] == pytest.approx(-r["force_x"], rel=3e-2)
    assert r["adhesion_y"] == pytest.approx(-r["force_y"], rel=5e-2, abs=1e-3)


def balance_errors(history):
    """|force on the fluid + adhesion| / |force on the fluid| of every step."""
    f = np.array([[r["force_x"], r["force_y"]] for r in history])
    a = np.array([[r["adhesion_x"], r["adhesion_y"]] for r in history])
    return np.hypot(*(f + a).T) / np.hypot(*f.T)


def test_force_balance_holds_on_every_step_of_a_fast_deforming_clot():
    """The default scene's clot (E 12 Pa, eta/dt ~ 250 kappa) deforms a few % a step:
    its linearised end-of-step force misses the bonds' by up to tens of % once K_eff is
    a few steps old.  The chord corrections bring the force the fluid receives to the
    anchors' adhesion within clot.balance_tol on every step -- the step where the first
    bond to an anchor snaps (at its end, having held its force over it) included."""
    def run(*extra):
        sim = Simulation(sc.resolve("carotid_soft_clot", ["time.steps=75", *extra]))
        for _ in range(75):
            sim.step()
        return sim
    sim = run()
    err = balance_errors(sim.clot.history)
    snaps = [e["step"] for e in sim.clot.events if e["event"] == "snap"]
    assert snaps, "the foot's anchor bond snaps within the 75 steps"
    tol = sim.clot.balance_tol
    assert err.max() <= tol + 1e-6, (err.max(), int(err.argmax()))
    assert err[snaps[0] - 1] <= tol + 1e-6
    assert sum(r["force_corrections"] for r in sim.clot.history) > 0
    # without the corrections (clot.balance_tol = 0) the same steps miss by far more
    bare = balance_errors(run("clot.balance_tol=0").clot.history)
    assert bare.max() > 10 * tol, bare.max()


@pytest.mark.parametrize("factor", [1e2])
def test_explicit_and_implicit_agree_where_both_stable(factor):
    """At eta* ~ 1 both couplings are stable and must give the same clot motion."""
    runs = {}
    for coupling in ("explicit", "implicit"):
        sim = run_steps(clot_sim(f"clot.coupling={coupling}", f"clot.stiffness_factor={factor}",
                                 "flow.inflow=poiseuille"), 40)
        runs[coupling] = sim.clot
    a, b = runs["explicit"], runs["implicit"]
    start = Simulation(sc.resolve("clot_quick")).clot.net.X
    da, db = a.net.X - start, b.net.X - start
    scale = np.abs(da).max()
    assert scale > 1e-5
    assert np.abs(da - db).max() < 0.1 * scale
    fa = np.array([r["force_x"] for r in a.history])
    fb = np.array([r["force_x"] for r in b.history])
    assert np.abs(fa[-10:] - fb[-10:]).max() < 0.1 * np.abs(fa[-10:]).max()


def ring_model(coupling, kappa, eta, n=80):
    """An elliptic elastic ring (spring rest perimeter 90% of the equal-area circle)."""
    g = MACGrid(2.0, 1.0, 64, 32)
    st = Stepper(g, 10.0, 1e-3, SteadyProfile(lambda y: 0.0 * y, 0.0))  # quiet fluid
    th = 2 * np.pi * (np.arange(n) + 0.5) / n
    X = np.stack([1.0 + 0.2 * np.cos(th), 0.5 + 0.1 * np.sin(th)], axis=1)
    bonds = np.sort(np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1), axis=1)
    L0 = np.full(n, 0.9 * 2 * np.pi * np.sqrt(0.2 * 0.1) / n)
    net = Network(X, np.full(n, BOUNDARY), bonds, L0, np.zeros((0, 3), int),
                  np.zeros((0, 3), int))
    cm = ClotModel(net, g, kappa, eta, 1e-3, Scales.from_reynolds(10.0), coupling=coupling)
    return CoupledIntegrator(st, [cm], [make_coupling(coupling, g, "clot", 1e-3)]), cm


def polygon_area(X):
    x, y = X[:, 0], X[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def roundness(X):
    r = np.linalg.norm(X - X.mean(axis=0), axis=1)
    return r.max() / r.min()


@pytest.mark.parametrize("coupling", ["implicit", "explicit"])
def test_elastic_ring_relaxes_to_circle_of_same_area(coupling):
    integ, cm = ring_model(coupling, kappa=50.0, eta=0.0)
    a0 = polygon_area(cm.net.X)
    shapes = []
    for k in range(1600):
        integ.advance()
        if k % 400 == 399:
            shapes.append(roundness(cm.net.X))
    assert roundness(cm.net.X) < 1.05                   # from 2.0 to a circle
    assert np.all(np.diff(shapes) < 0)                  # monotone relaxation
    assert abs(polygon_area(cm.net.X) / a0 - 1) < 5e-3  # enclosed fluid is incompressible


def test_ring_with_stiff_dashpot_explicit_blows_up_implicit_does_not():
    integ, cm = ring_model("explicit", kappa=50.0, eta=200.0)
    with pytest.raises(SimulationError, match="left the channel|not finite|blown up"):
        for _ in range(300):
            integ.advance()
    integ, cm = ring_model("implicit", kappa=50.0, eta=200.0)
    for _ in range(300):
        integ.advance()
    assert roundness(cm.net.X) < 2.0 and np.isfinite(cm.net.X).all()


def test_rebuild_setting_changes_the_cost_not_the_answer():
    # clot.implicit_rebuild decides when the lagged inverse of the marker system is
    # remade; the solve iterates to clot.implicit_rtol with this step's J either way,
    # so a rarely rebuilt inverse may cost iterations, never accuracy
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    runs = {}
    for rebuild in (1e-5, 0.3):
        sim = Simulation(sc.resolve("clot_quick", ["clot.stiffness_factor=1",
                                                   "flow.inflow=poiseuille",
                                                   "clot.implicit_rtol=1e-9",
                                                   f"clot.implicit_rebuild={rebuild}"]))
        X0 = sim.clot.net.X.copy()
        its = solves = 0
        for _ in range(200):
            sim.step()
            coupling = sim.integrator.coupling("clot")
            # (a step's directions: its solve and those of its force corrections)
            its += coupling.marker_solve.iterations
            solves += 1 + coupling.corrections
        solve = sim.integrator.coupling("clot").marker_solve
        runs[rebuild] = (solve.rebuilds, its, sim.clot.net.X.copy(), solves)
    assert runs[0.3][0] < runs[1e-5][0]        # fewer rebuilds ...
    assert runs[0.3][1] >= runs[1e-5][1]       # ... not fewer directions ...
    # ... but few all the same: a step's first direction comes from the last steps'
    # solutions, so a stale inverse acts only on what their extrapolation missed
    assert runs[0.3][1] <= 2 * runs[0.3][3], runs
    moved = np.abs(runs[1e-5][2] - X0).max()
    diff = np.abs(runs[0.3][2] - runs[1e-5][2]).max()
    assert moved > 0.5 * sim.grid.hx          # the beads went far enough to matter
    assert diff < 1e-6 * moved, (diff, moved)


def test_a_new_marker_set_extends_the_lagged_mobility():
    # beads joining the boundary (interior beads exposed where bonds snapped) and beads
    # leaving it: N keeps the entries of the markers that stay and probes only the new
    # markers' columns (2 projections each), instead of a rebuild of 2 n; the
    # checkpoint carries N itself (the probed mobility: the kernel's costs no projection
    # and is made anew)
    from clot_petsc import scene as sc
    from clot_petsc.ib.implicit import ImplicitForce
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("channel_quick", []))
    g, fl = sim.grid, sim.stepper
    th = np.linspace(0.0, 2 * np.pi, 13)[:-1]
    X = np.c_[1.0 + 0.2 * np.cos(th), 0.5 + 0.2 * np.sin(th)]
    ids = np.arange(100, 112)
    a = ImplicitForce(g, solver="dense", mobility="probe")
    a.prepare(X, 50.0 * np.eye(24), 1e-3, fl, ids=ids)
    N0 = a.N.copy()
    keep = [0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11]                  # bead 103 left
    X2 = np.vstack([X[keep] + 1e-3, [[1.0, 0.45], [1.05, 0.5]]])  # 200, 201 joined
    ids2 = np.r_[ids[keep], 200, 201]
    K2 = 50.0 * np.eye(2 * len(X2))
    a.prepare(X2, K2, 1e-3, fl, ids=ids2)
    assert (a.rebuilds, a.extensions, a.probes) == (1, 1, 24 + 4)

    def comp(rows):
        return (2 * np.asarray(rows)[:, None] + np.arange(2)).ravel()
    stay = comp(range(len(keep)))
    assert np.array_equal(a.N[np.ix_(stay, stay)], N0[np.ix_(comp(keep), comp(keep))])
    b = ImplicitForce(g, solver="dense", mobility="probe")                          # a rebuild, for the
    b.prepare(X2, K2, 1e-3, fl, ids=ids2)                         # new columns
    new = comp([len(keep), len(keep) + 1])
    assert np.abs(a.N[:, new] - b.N[:, new]).max() <= 1e-12 * np.abs(b.N).max()
    assert np.array_equal(a.N, a.N.T)
    c = ImplicitForce(g, solver="dense", mobility="probe")
    c.set_state(a.state(), K2, 1e-3, fl)
    assert np.array_equal(c.N, a.N) and c.extensions == 1 and c.probes == a.probes
    assert not c.stale(X2, K2, ids=ids2)                          # nothing to remake
    assert c.stale(X2, None, ids=ids2[::-1])                     # other identities
