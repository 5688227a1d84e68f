"""Interior equilibrium by SNES: known answers, warm start, reuse, failures (MODEL.md 3)."""
import numpy as np
import pytest
from petsc4py import PETSc

from clot_petsc.clot import (ANCHOR, BOUNDARY, INTERIOR, BondLaw, Equilibrium, Network,
                             from_points, semi_ellipse)
from clot_petsc.errors import SimulationError


def chain(L0, length=5.0, wobble=0.1, seed=0):
    """Beads on a line from x=0 (anchor) to x=length (boundary), interior ones perturbed."""
    m = len(L0)
    X = np.stack([np.linspace(0, length, m + 1), np.zeros(m + 1)], axis=1)
    X[1:-1] += wobble * np.random.default_rng(seed).standard_normal((m - 1, 2))
    kind = [ANCHOR] + [INTERIOR] * (m - 1) + [BOUNDARY]
    bonds = np.stack([np.arange(m), np.arange(1, m + 1)], axis=1)
    return Network(X, kind, bonds, L0, np.zeros((0, 3)), np.zeros((0, 3)))


@pytest.fixture
def options():
    """PETSc options set by a test, removed afterwards."""
    opts, names = PETSc.Options(), []

    def set_(name, value):
        opts[name] = value
        names.append(name)
    yield set_
    for name in names:
        opts.delValue(name)


def test_chain_evenly_spaced():
    net = chain(np.full(5, 0.8))                      # stretched: 5 bonds of 0.8 span 5
    law = BondLaw(net, kappa=2.0, eta=0.0, dt=1e-3)
    eq = Equilibrium(law)
    its = eq.solve(law.lengths())
    assert its >= 1 and eq.reason.startswith("CONVERGED")
    np.testing.assert_allclose(net.X[:, 0], np.arange(6.0), atol=1e-10)
    np.testing.assert_allclose(net.X[:, 1], 0.0, atol=1e-10)
    assert eq.residual_norm <= eq.tolerance
    F = law.forces(None, law.lengths())
    assert np.abs(F[net.kind == INTERIOR]).max() <= eq.tolerance


def test_chord_step_that_raises_the_residual_is_not_taken():
    # a nearly straight chain: the material stiffness (along the bonds only) is nearly
    # singular across them, and its chord step makes the residual larger; the solve
    # then starts where it would without the predictor, and gets the same answer
    sols = []
    for predictor in (True, False):
        net = chain(np.full(5, 0.8))
        law = BondLaw(net, kappa=2.0, eta=0.0, dt=1e-3)
        eq = Equilibrium(law)
        eq.predictor.use_chord = predictor
        eq.solve(law.lengths())
        assert (eq.predictor.chord is not None) == predictor
        sols.append((net.X.copy(), eq.iterations, eq.residual_norm))
    assert np.array_equal(sols[0][0], sols[1][0]) and sols[0][1:] == sols[1][1:]


def test_chain_with_dashpot_and_unequal_rest_lengths():
    L0 = np.array([0.5, 1.0, 0.7, 0.9, 0.6])
    net = chain(L0, wobble=0.05)
    lprev = np.array([0.9, 1.1, 1.0, 0.8, 1.2])
    kappa, eta, dt = 1.5, 0.02, 0.01
    eq = Equilibrium(BondLaw(net, kappa, eta, dt))
    eq.solve(lprev)
    # one tension T along the chain: l_k = (kappa L0_k + eta/dt lprev_k + T) / c, sum = 5
    c = kappa + eta / dt
    T = (5.0 * c - (kappa * L0 + eta / dt * lprev).sum()) / len(L0)
    expect = np.concatenate([[0], np.cumsum((kappa * L0 + eta / dt * lprev + T) / c)])
    np.testing.assert_allclose(net.X[:, 0], expect, atol=1e-10)
    assert eq.residual_norm <= eq.tolerance


def triangle_with_centre(offset=(0.15, -0.1)):
    """An equilateral triangle of fixed beads and one interior bead, bonds of equal L0."""
    ang = np.pi / 2 + 2 * np.pi * np.arange(3) / 3
    X = np.vstack([np.stack([np.cos(ang), np.sin(ang)], axis=1), [offset]])
    net = from_points(X, [BOUNDARY, ANCHOR, ANCHOR, INTERIOR])
    spoke = (net.bonds == 3).any(axis=1)
    net.L0[spoke] = 0.5                                  # spokes stretched (|r| ~ 1)
    return net


def test_centre_of_symmetric_triangle_and_warm_start():
    net = triangle_with_centre()
    law = BondLaw(net, kappa=1.0, eta=0.3, dt=0.1)
    eq = Equilibrium(law)
    lprev = np.where((net.bonds == 3).any(axis=1), 1.0, law.lengths())   # symmetric
    assert eq.solve(lprev, step=1) >= 1
    np.testing.assert_allclose(net.X[3], [0.0, 0.0], atol=1e-12)
    assert eq.residual_norm <= eq.tolerance
    snes = eq.snes
    # already at equilibrium: warm start takes no Newton step and reuses the solver
    its = eq.solve(lprev, step=2)
    assert its == 0 and eq.residual_norm <= eq.tolerance
    assert eq.snes is snes
    np.testing.assert_allclose(net.X[3], [0.0, 0.0], atol=1e-12)


def test_rebuild_after_snap_and_isolated_bead():
    net = triangle_with_centre()
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=0.1)
    eq = Equilibrium(law)
    eq.solve(law.lengths())
    snes = eq.snes
    spokes = np.flatnonzero((net.bonds == 3).any(axis=1))
    net.alive[spokes[0]] = False                         # topology changed: rebuild
    eq.solve(law.lengths())
    assert eq.snes is not snes and eq.reason.startswith("CONVERGED")
    F = law.forces(None, law.lengths())
    assert np.linalg.norm(F[3]) <= 2 * eq.tolerance
    # two stretched springs: the bead sits on the segment between their far ends
    ends = net.bonds[spokes[1:], 0]                      # bead 3 is the higher index
    np.testing.assert_allclose(net.X[3], net.X[ends].mean(axis=0), atol=1e-10)
    # every spoke gone: the bead is isolated, not an unknown, and stays put
    net.alive[spokes] = False
    where = net.X[3].copy()
    assert eq.solve(law.lengths()) == 0 and eq.N == 0
    np.testing.assert_array_equal(net.X[3], where)


def test_sheared_semi_ellipse():
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)     # Re 346, factor 1e4
    eq = Equilibrium(law)
    moving = net.kind == BOUNDARY
    for step in range(5):                                # shear the boundary in 5 steps
        lprev = law.lengths()
        net.X[moving, 0] += 0.01 * net.X[moving, 1]
        eq.solve(lprev, step=step)
        assert eq.iterations <= 6 and eq.residual_norm <= eq.tolerance
    eq.predictor.extrapolate = False    # (extrapolation would guess that the shear goes on)
    eq.solve(lprev, step=5)                              # warm start at the solution
    assert eq.iterations <= 1 and eq.residual_norm <= eq.tolerance
    F = law.forces(None, lprev)
    assert np.linalg.norm(F[net.kind == INTERIOR]) <= 2 * eq.tolerance
    assert np.abs(F[net.kind == BOUNDARY]).max() > 1e3 * eq.atol   # boundary is loaded


def test_tension_only_slack_bead():
    # bead 1: two stretched bonds (needs Newton); bead 4: two compressed, slack bonds
    X = np.array([[0, 0], [1.1, 0.2], [2, 0], [0, 5], [0.5, 5.1], [1, 5]], float)
    kind = [ANCHOR, INTERIOR, BOUNDARY, BOUNDARY, INTERIOR, BOUNDARY]
    net = Network(X, kind, [[0, 1], [1, 2], [3, 4], [4, 5]], [0.8, 0.8, 1.0, 1.0],
                  np.zeros((0, 3)), np.zeros((0, 3)))
    law = BondLaw(net, kappa=1.0, eta=0.0, dt=0.1, tension_only=True)
    eq = Equilibrium(law)
    eq.solve(law.lengths())
    np.testing.assert_allclose(net.X[1], [1.0, 0.0], atol=1e-10)
    np.testing.assert_array_equal(net.X[4], [0.5, 5.1])       # slack: stays put
    assert eq.residual_norm <= eq.tolerance


def test_options_prefix_and_failure(options):
    options("clot_snes_max_it", 1)                       # -clot_snes_max_it 1
    net = chain(np.full(5, 0.8), wobble=0.3)
    eq = Equilibrium(BondLaw(net, kappa=2.0, eta=0.0, dt=1e-3))
    with pytest.raises(SimulationError, match=r"step 17.*DIVERGED_MAX_IT"):
        eq.solve(net.lengths(), step=17)


@pytest.mark.parametrize("predictor", [True, False])
def test_coincident_beads_fail(predictor):
    # caught by the chord predictor's residual, or (without it) by SNES's C residual
    net = chain(np.full(5, 0.8), wobble=0.0)
    net.X[1] = net.X[0]                                  # an interior bead on the anchor
    eq = Equilibrium(BondLaw(net, kappa=2.0, eta=0.0, dt=1e-3))
    eq.predictor.use_chord = predictor
    with pytest.raises(SimulationError, match=r"step 4.*bond 0 has zero length"):
        eq.solve(np.full(5, 1.0), step=4)


def test_nan_positions_fail():
    net = chain(np.full(5, 0.8))
    net.X[2, 0] = np.nan                                 # e.g. a blow-up upstream
    eq = Equilibrium(BondLaw(net, kappa=2.0, eta=0.0, dt=1e-3))
    with pytest.raises(SimulationError, match=r"step 3.*DIVERGED_FNORM_NAN"):
        eq.solve(np.full(5, 1.0), step=3)


def test_extrapolated_first_guess_saves_newton_iterations():
    # a boundary sheared at a steady rate: the extrapolated guess takes fewer iterations
    # than the last solution, and both reach the same equilibrium to solver tolerance
    its, final = {}, {}
    for extrapolate in (False, True):
        net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
        law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
        eq = Equilibrium(law, lag=1)
        eq.predictor.extrapolate = extrapolate
        moving = net.kind == BOUNDARY
        its[extrapolate] = 0
        for step in range(8):
            lprev = law.lengths()
            net.X[moving, 0] += 0.002 * net.X[moving, 1]
            its[extrapolate] += eq.solve(lprev, step=step)
            assert eq.residual_norm <= eq.tolerance
        final[extrapolate] = net.X.copy()
    assert its[True] < its[False]
    np.testing.assert_allclose(final[True], final[False], atol=1e-9)


def test_large_interiors_factorised_by_cholmod_or_mumps(monkeypatch):
    # above MUMPS_FROM unknowns minus the Jacobian goes to CHOLMOD's Cholesky (PETSc with
    # SuiteSparse), or with ``ldlt`` to MUMPS's symmetric LDL^T; the equilibrium is the
    # one of the built-in LU either way
    from petsc4py import PETSc
    import clot_petsc.clot.equilibrium as E
    if not PETSc.Sys.hasExternalPackage("mumps"):
        pytest.skip("PETSc without MUMPS")
    out = {}
    for limit, ldlt in ((10 ** 9, False), (1, False), (1, True)):
        monkeypatch.setattr(E, "MUMPS_FROM", limit)
        net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
        law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
        eq = Equilibrium(law)
        eq.ldlt = ldlt
        lprev = law.lengths()
        net.X[net.kind == BOUNDARY, 0] += 0.01 * net.X[net.kind == BOUNDARY, 1]
        eq.solve(lprev)
        assert eq.residual_norm <= eq.tolerance and eq.ldlt == ldlt
        pc = eq.snes.getKSP().getPC()
        out[(limit, ldlt)] = (pc.getType(), pc.getFactorSolverType(), net.X.copy())
    first = "cholmod" if PETSc.Sys.hasExternalPackage("suitesparse") else "mumps"
    assert out[(1, False)][:2] == ("cholesky", first)
    assert out[(1, True)][:2] == ("cholesky", "mumps") and out[(10 ** 9, False)][1] != "mumps"
    for key in ((1, False), (1, True)):
        np.testing.assert_allclose(out[key][2], out[(10 ** 9, False)][2], atol=1e-12)


def test_indefinite_jacobian_switches_cholmod_to_ldlt(monkeypatch):
    # compressed springs (the clot's boundary squeezed to 80 % of its width, no dashpot)
    # make minus the Jacobian indefinite on the way: CHOLMOD's Cholesky fails, the solve
    # switches to MUMPS LDL^T for good and still finds the static equilibrium
    from petsc4py import PETSc
    import clot_petsc.clot.equilibrium as E
    if not (PETSc.Sys.hasExternalPackage("suitesparse")
            and PETSc.Sys.hasExternalPackage("mumps")):
        pytest.skip("PETSc without SuiteSparse or MUMPS")
    monkeypatch.setattr(E, "MUMPS_FROM", 1)
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    # a weak dashpot: the Jacobian can still turn indefinite, and the solve after the
    # switch must still use this step's lprev (not the rest lengths)
    law = BondLaw(net, kappa=3.4, eta=2e-4, dt=1e-3)
    lprev = 0.9 * law.lengths()
    b = net.kind == BOUNDARY
    net.X[b, 0] = 1.0 + 0.8 * (net.X[b, 0] - 1.0)
    eq = Equilibrium(law, lag=1)
    eq.solve(lprev)
    assert eq.ldlt and eq.snap_through is None and eq.residual_norm <= eq.tolerance
    free = net.kind == INTERIOR
    assert np.linalg.norm(law.forces(None, lprev)[free]) <= eq.tolerance
    assert np.linalg.norm(law.forces(None, net.L0)[free]) > 10 * eq.tolerance
    assert eq.snes.getKSP().getPC().getFactorSolverType() == "mumps"
    assert eq.state()["ldlt"] == 1


def test_mumps_ldlt_solves_an_indefinite_jacobian(monkeypatch):
    # a stable equilibrium has a definite dR/dx, but Newton's iterates on the way need
    # not: squeezed to half its width, the clot's compressed springs (no dashpot) make
    # the Jacobian indefinite, and the symmetric factorisation must still solve with it
    from petsc4py import PETSc
    import clot_petsc.clot.equilibrium as E
    if not PETSc.Sys.hasExternalPackage("mumps"):
        pytest.skip("PETSc without MUMPS")
    monkeypatch.setattr(E, "MUMPS_FROM", 1)
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=0.0, dt=1e-3)
    eq = Equilibrium(law)
    eq.ldlt = True                                   # (else CHOLMOD from MUMPS_FROM on)
    eq.solve(law.lengths())                          # builds the solver
    X = net.X.copy()
    X[:, 0] = 1.0 + 0.5 * (X[:, 0] - 1.0)
    eq._assemble(X, law.lengths()[eq.active], eq.J, eq.J)   # (active bonds only)
    indptr, indices, data = eq.J.getValuesCSR()
    A = np.zeros((eq.N, eq.N))
    A[np.repeat(np.arange(eq.N), np.diff(indptr)), indices] = data
    ev = np.linalg.eigvalsh(A)
    assert ev.min() < 0 < ev.max()
    ksp = eq.snes.getKSP()
    ksp.setOperators(eq.J)
    b, y = eq.J.createVecs()
    b.setArray(np.linspace(-1.0, 1.0, eq.N))
    ksp.solve(b, y)
    assert ksp.getPC().getType() == "cholesky"
    assert ksp.getPC().getFactorSolverType() == "mumps"
    r = A @ y.getArray() - b.getArray()
    assert np.linalg.norm(r) <= 1e-10 * np.linalg.norm(b.getArray())


def test_snap_through_takes_one_overdamped_step(options):
    # A static solve that cannot converge (here: 8 Newton iterations allowed for a large
    # shear that needs 23) is no longer an error while a drag helps: the interior takes
    # one backward-Euler step of overdamped motion, F(x) = (zeta/dt)(x - x0), with the
    # least drag of SNAP_THROUGH_DRAG that converges; the static residual drops on the way
    import clot_petsc.clot.equilibrium as E
    options("clot_snes_max_it", 8)
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
    eq = Equilibrium(law, lag=1)
    eq.predictor.use_chord = False   # (its chord step makes this shear solvable in 8 iterations)
    lprev = law.lengths()
    net.X[net.kind == BOUNDARY, 0] += 0.4 * net.X[net.kind == BOUNDARY, 1]
    free = net.kind == INTERIOR
    x0 = net.X[free].copy()
    static0 = np.linalg.norm(law.forces(None, lprev)[free])
    eq.solve(lprev, step=7)
    s = eq.snap_through
    assert s in E.SNAP_THROUGH_DRAG and s > E.SNAP_THROUGH_DRAG[0]
    F = law.forces(None, lprev)[free]
    drag = s * law.stiffness * (net.X[free] - x0)
    assert np.linalg.norm(F - drag) <= eq.tolerance              # the overdamped step
    assert np.linalg.norm(F) < 0.5 * static0                     # moved towards balance
    # and with the iterations it needs, the same state solves statically again
    options("clot_snes_max_it", 50)
    eq.destroy()
    eq.solve(lprev, step=8)
    assert eq.snap_through is None and eq.residual_norm <= eq.tolerance


def test_snap_through_that_fails_is_an_error(options):
    options("clot_snes_max_it", 0)      # nothing can converge: still a clear error
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
    eq = Equilibrium(law, lag=1)
    lprev = law.lengths()
    net.X[net.kind == BOUNDARY, 0] += 0.2 * net.X[net.kind == BOUNDARY, 1]
    with pytest.raises(SimulationError, match="step 3.*DIVERGED"):
        eq.solve(lprev, step=3)


def test_tolerance_kept_above_the_residuals_round_off(monkeypatch):
    """A clot far from the origin (|X| ~ 1e4, bonds ~ 0.01): its residual cannot go below
    ~ eps stiffness |X| sqrt(N), far above ATOL_SCALED * scale.  The tolerance follows the
    round-off estimate and the sheared solves converge on the residual -- whereas without
    the floor Newton cannot reach its tolerance at all."""
    from clot_petsc.clot import equilibrium as eqm

    def sheared(floor_factor):
        monkeypatch.setattr(eqm, "FLOOR_FACTOR", floor_factor)
        net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
        net.X[...] += 1e4
        law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
        eq = Equilibrium(law)
        moving = net.kind == BOUNDARY
        results = []
        for step in range(3):
            lprev = law.lengths()
            net.X[moving, 0] += 0.01 * (net.X[moving, 1] - 1e4)
            try:
                eq.solve(lprev, step=step)
                results.append((eq.reason, eq.residual_norm, eq.tolerance))
            except SimulationError as exc:
                results.append(("error", str(exc), None))
        return eq, law, results

    eq, law, results = sheared(eqm.FLOOR_FACTOR)
    net = law.network
    estimate = np.finfo(float).eps * law.stiffness * np.abs(net.X).max() * np.sqrt(eq.N)
    scale = law.stiffness * float(np.median(net.L0))
    assert eq.atol >= 1.9 * estimate > 10 * eqm.ATOL_SCALED * scale
    for reason, res, tol in results:
        assert reason == "CONVERGED_FNORM_ABS" and res <= tol, results
    _, _, without = sheared(0.0)
    # without the floor SNES can only stop on a small step, the residual above its tolerance
    assert all(r[0] == "CONVERGED_SNORM_RELATIVE" and r[1] > r[2] for r in without), without


def test_switch_to_ldlt_is_reported_once(caplog):
    # the model says (once) that the equilibrium left CHOLMOD for MUMPS LDL^T, to explain
    # CHOLMOD's own warning; here the switch is simulated on a small clot scene
    import logging
    from clot_petsc import scene as sc
    from clot_petsc.simulation import Simulation
    sim = Simulation(sc.resolve("clot_quick", ["time.steps=3"]))
    eq = sim.clot.equilibrium
    solve = eq.solve

    def switching(*args, **kw):
        out = solve(*args, **kw)
        eq.ldlt = True
        return out
    eq.solve = switching
    with caplog.at_level(logging.INFO, logger="clot_petsc"):
        for _ in range(3):
            sim.step()
    said = [r.getMessage() for r in caplog.records if "LDL^T replaces" in r.getMessage()]
    assert len(said) == 1 and said[0].startswith("clot_petsc: step 1:")


def _pulled_clot(predictor):
    """A clot whose boundary moves a little each step (as in a run); its solver."""
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
    eq = Equilibrium(law, lag=30)
    eq.predictor.use_chord = predictor
    return net, law, eq


def _sheared(predictor, extrapolate=True, steps=12):
    """Newton iterations and positions of the pulled clot's interior over a slow, steady
    shear of its boundary; the last tolerance over the stiffness."""
    net, law, eq = _pulled_clot(predictor)
    eq.predictor.extrapolate = extrapolate
    its, X = [], []
    bnd = net.kind == BOUNDARY
    for k in range(steps):
        lprev = law.lengths()
        net.X[bnd, 0] += 2e-6 * net.X[bnd, 1]          # a slow shear
        its.append(eq.solve(lprev, step=k))
        assert eq.residual_norm <= eq.tolerance
        X.append(net.X.copy())
    return its, np.array(X), eq.tolerance / law.stiffness


def test_chord_predictor_lands_within_tolerance_and_agrees_with_newton():
    # the chord step with the material stiffness brings the guess below SNES's tolerance,
    # so SNES accepts it with no Newton iteration; the equilibria agree with the ones
    # Newton finds from the current positions (no predictor, no extrapolation) to within
    # the tolerance (over the stiffness)
    its_p, X_p, tol = _sheared(True)
    its_n, X_n, _ = _sheared(False, extrapolate=False)
    assert min(its_n) >= 1 and sum(its_p) <= 2     # Newton every step / hardly ever
    assert np.abs(X_p - X_n).max() <= 10 * tol


def test_quadratic_extrapolation_lands_within_tolerance_where_linear_does_not(monkeypatch):
    # without the predictor: from its third solve on, the quadratic extrapolation of the
    # last three solutions is within SNES's tolerance on a steady shear (the interior
    # lags the boundary viscoelastically, so it does not move linearly), the linear one
    # of the last two needs a Newton iteration every step; the same equilibria
    import clot_petsc.clot.equilibrium as E
    its_q, X_q, tol = _sheared(False)
    monkeypatch.setattr(E, "EXTRAPOLATE_FROM", 2)
    its_l, X_l, _ = _sheared(False)
    assert sum(its_q[3:]) == 0 and min(its_l) >= 1
    assert np.abs(X_q - X_l).max() <= 10 * tol


def test_stale_chord_is_refactorised_after_a_newton_iteration(monkeypatch):
    import clot_petsc.clot.equilibrium as E
    monkeypatch.setattr(E, "CHORD_REFRESH_MIN", 1)
    net, law, eq = _pulled_clot(True)
    bnd = net.kind == BOUNDARY
    eq.solve(law.lengths())
    made = eq.predictor.chord_at[0].copy()
    lprev = law.lengths()
    net.X[bnd, 0] += 0.05 * net.X[bnd, 1]                  # a big jump: Newton needed
    assert eq.solve(lprev) >= 1
    assert eq.predictor.chord is None                      # dropped as too stale ...
    lprev = law.lengths()
    eq.solve(lprev)
    assert not np.array_equal(eq.predictor.chord_at[0], made)   # ... and made again, here
    assert np.array_equal(eq.predictor.chord_at[0][bnd], net.X[bnd])


def test_chord_that_never_helps_is_switched_off_until_the_topology_changes(monkeypatch):
    import clot_petsc.clot.equilibrium as E
    monkeypatch.setattr(E, "CHORD_TRIAL", 2)
    net, law, eq = _pulled_clot(True)
    bnd = net.kind == BOUNDARY
    for k in range(3):                       # big jumps: Newton on every solve
        lprev = law.lengths()
        net.X[bnd, 0] += 0.02 * net.X[bnd, 1]
        assert eq.solve(lprev) >= 1
    assert eq.predictor.chord is None and eq.predictor.off
    assert eq.state()["chord_off"] == 1      # (a restart keeps it off)
    net.alive[np.flatnonzero(net.alive)[0]] = False      # a bond snaps: a new topology
    eq.solve(law.lengths())
    assert not eq.predictor.off and eq.predictor.chord is not None


def test_caller_topology_key_skips_the_flags_comparison():
    # with the caller's key unchanged the alive flags and kinds are not compared; a new
    # key compares them and rebuilds where they changed (a bond gone)
    net, law, eq = _pulled_clot(True)
    compared = []
    changed = eq._topology_changed
    eq._topology_changed = lambda: (compared.append(1), changed())[1]
    eq.solve(law.lengths(), topology=0)
    eq.solve(law.lengths(), topology=0)
    assert len(compared) == 1
    bonds_before = len(eq.active)
    net.alive[eq.active[0]] = False
    eq.solve(law.lengths(), topology=1)
    assert len(compared) == 2 and len(eq.active) == bonds_before - 1
    assert eq.residual_norm <= eq.tolerance


def _jumps(eq, net, law, steps, first=0, size=2e-3):
    """Shear the boundary by steps that need Newton iterations; (its, X) after each."""
    bnd = net.kind == BOUNDARY
    out = []
    for k in range(first, first + steps):
        lprev = law.lengths()
        net.X[bnd, 0] += size * (1.0 + 0.3 * np.sin(k)) * net.X[bnd, 1]
        its = eq.solve(lprev, step=k)
        out.append((its, net.X.copy()))
    return out


def test_snes_is_called_on_every_solve():
    # SNES decides convergence on every solve, also where the predicted start passes its
    # test: SNESSolve then returns after that test with 0 iterations (its monitor sees
    # iteration 0 of every solve)
    net, law, eq = _pulled_clot(True)
    eq.solve(law.lengths())                       # builds the SNES
    starts = []
    eq.snes.setMonitor(lambda snes, it, fnorm: starts.append(it) if it == 0 else None)
    its, X, _ = _sheared_more(eq, net, law, steps=10)
    assert len(starts) == 10 and its.count(0) >= 6
    assert eq.reason == "CONVERGED_FNORM_ABS" and eq.snes.getIterationNumber() == its[-1]


def _sheared_more(eq, net, law, steps):
    bnd = net.kind == BOUNDARY
    its, X = [], []
    for k in range(steps):
        lprev = law.lengths()
        net.X[bnd, 0] += 2e-6 * net.X[bnd, 1]
        its.append(eq.solve(lprev, step=k))
        assert eq.residual_norm <= eq.tolerance
        X.append(net.X.copy())
    return its, X, eq


@pytest.mark.parametrize("lag", [None, 3])
def test_lag_jacobian_from_the_options_database(options, lag):
    # -clot_snes_lag_jacobian overrides the constructor's lag (1 here): one Jacobian
    # assembly per `lag` Newton iterations, counted across the solves
    if lag is not None:
        options("clot_snes_lag_jacobian", lag)
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
    law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
    eq = Equilibrium(law, lag=1)
    assembled = []
    assemble = eq._assemble
    eq._assemble = lambda *a, **k: (assembled.append(1), assemble(*a, **k))[1]
    its = sum(r[0] for r in _jumps(eq, net, law, steps=6))
    assert its >= 6
    if lag is None:
        assert len(assembled) == its
    else:
        assert eq._lag == 3 and len(assembled) < its
        assert len(assembled) >= -(-its // 3)


def test_restart_bit_for_bit_with_a_lagged_jacobian(options):
    # checkpointed mid-way through the Jacobian's lag (it has served some but not all
    # of its iterations) and continued by a new solver: the same Newton iterations and
    # the same positions, bit for bit, as the uninterrupted solver's
    def pulled():
        net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=2)
        law = BondLaw(net, kappa=3.4, eta=96.0, dt=1e-3)
        return net, law, Equilibrium(law, lag=4)

    net, law, eq = pulled()
    _jumps(eq, net, law, steps=4)
    st, X = {k: np.copy(v) for k, v in eq.state().items()}, net.X.copy()
    assert 0 < st["jac_age"] < 4 and "chord_X" in st and len(st["xprev_past"]) == 3
    tail = _jumps(eq, net, law, steps=4, first=4)
    assert min(r[0] for r in tail) >= 2

    net2, law2, eq2 = pulled()
    net2.X[...] = X
    eq2.set_state(st)
    again = _jumps(eq2, net2, law2, steps=4, first=4)
    assert [r[0] for r in again] == [r[0] for r in tail]
    for a, b in zip(again, tail):
        assert np.array_equal(a[1], b[1])
