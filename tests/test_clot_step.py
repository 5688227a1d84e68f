"""The clot's per-step C passes (csrc/clot_step.pyx) against the numpy expressions they
replace: equal bit for bit, and their checks."""
import numpy as np
import pytest

from clot_petsc import _clot_step


@pytest.fixture
def beads():
    rng = np.random.default_rng(3)
    X = rng.uniform(0.2, 0.8, (30, 2))
    mv = np.array([3, 7, 1, 20, 29], dtype=np.int64)
    return X, mv, X[mv].copy(), rng.standard_normal((5, 2))


def test_move_boundary_inside_equals_numpy(beads):
    X, mv, X0, U = beads
    ref = X.copy()
    ref[mv] = X0 + 0.01 * U
    X1 = np.empty_like(X0)
    assert _clot_step.move_boundary(X, mv, X0, U, 0.01, X1, 0.0, 1.0, 0.0, 1.0) == -1
    assert np.array_equal(X1, X0 + 0.01 * U) and np.array_equal(X, ref)


@pytest.mark.parametrize("bad", [(2, 0, 5.0), (4, 1, -1.0), (1, 0, np.nan), (3, 1, np.inf)])
def test_move_boundary_reports_first_bead_outside_and_leaves_X(beads, bad):
    X, mv, X0, U = beads
    k, c, value = bad
    U = U.copy()
    U[k, c] = value / 0.01           # bead k ends at about `value` (or not finite)
    U[k + 1 if k + 1 < len(mv) else 0, c] = value / 0.01   # and a later one too
    before = X.copy()
    X1 = np.empty_like(X0)
    first = _clot_step.move_boundary(X, mv, X0, U, 0.01, X1, 0.0, 1.0, 0.0, 1.0)
    assert first == min(k, k + 1 if k + 1 < len(mv) else 0)
    assert np.array_equal(X, before)          # nothing moved


def test_residual_predict_and_scatter_equal_numpy(beads):
    # the equilibrium's per-solve prologue without a chord step (InteriorResidual.predict)
    # and its epilogue (scatter_solution, csrc/bonds.pyx) against numpy: bit for bit
    from petsc4py import PETSc
    from clot_petsc import _bonds
    X, free, _, _ = beads
    rng = np.random.default_rng(4)
    bonds = np.array([[3, 0], [7, 2], [1, 20], [20, 29], [29, 5]], dtype=np.int64)
    L0 = np.linalg.norm(X[bonds[:, 1]] - X[bonds[:, 0]], axis=1)
    Xw = np.zeros_like(X)
    res = _bonds.InteriorResidual(Xw, free, bonds, L0, 1.3, 0.2, 1e-2, False)
    x0, x1, x2 = (rng.standard_normal(10) for _ in range(3))
    cur, start, r = np.empty(10), np.empty(10), np.empty(10)
    x = PETSc.Vec().createSeq(10, comm=PETSc.COMM_SELF)
    snes = PETSc.SNES().create(comm=PETSc.COMM_SELF)
    lprev = np.concatenate([[9.0], L0 * 1.05])     # the network's 6 bonds; bond 0 not here

    def predict(past, cur=cur, lprev=lprev):
        return res.predict(X, lprev, np.arange(1, 6), None, past, cur, start, None, snes,
                           x, None)
    # two past solutions: linear extrapolation; three: quadratic; one or none: cur
    assert not predict((x1, x2))
    assert np.array_equal(start, X[free].ravel() + (x2 - x1))
    assert np.array_equal(x.getArray(), start)
    for past in ((x2,), (), None):
        predict(past)
        assert np.array_equal(start, X[free].ravel())
    predict((x0, x1, x2))
    assert np.array_equal(cur, X[free].ravel())
    assert np.array_equal(start, X[free].ravel() + (2.0 * (x2 - x1) - (x1 - x0)))
    # Xw: X (the residual's positions, the unknowns' entries set when it is evaluated)
    assert np.array_equal(Xw, X)
    assert np.array_equal(res.lprev_array, L0 * 1.05)
    res.evaluate(start, r)
    held = np.setdiff1d(np.arange(len(X)), free)
    assert np.array_equal(Xw[held], X[held]) and np.array_equal(Xw[free].ravel(), start)
    assert np.abs(r).max() > 0
    Y = X.copy()
    res.scatter_solution(PETSc.Vec().createWithArray(x1.copy(), comm=PETSc.COMM_SELF), Y, r)
    want = X.copy()
    want[free] = x1.reshape(-1, 2)
    assert np.array_equal(Y, want) and np.array_equal(r, x1)
    with pytest.raises(ValueError, match="shapes"):
        predict((x1, x2), cur=cur[:-1])
    with pytest.raises(ValueError, match="2 entries per free bead"):
        predict((x0[:-1], x1, x2))
    with pytest.raises(ValueError, match="out of range"):
        predict((x1, x2), lprev=lprev[:-1])
    snes.destroy()


def test_residual_predict_takes_the_chord_step_only_if_it_helps():
    # (and only where the start is not converged already)
    # InteriorResidual.predict against the same steps in numpy: the chord step
    # xc = start - S^{-1} R(start) (S the material stiffness, factorised as the
    # equilibrium does), taken when |R(xc)| <= |R(start)|; SNES's x and its initial
    # function are the chosen start and R there
    import scipy.sparse.linalg as spla
    from petsc4py import PETSc
    from clot_petsc import _bonds, _condense
    from clot_petsc.clot.bonds import BondLaw
    from clot_petsc.clot.equilibrium import Equilibrium
    from clot_petsc.clot.network import semi_ellipse
    net = semi_ellipse(0.0, 0.3, 0.2, n_boundary=20, n_interior=15, seed=3)
    law = BondLaw(net, kappa=1.3, eta=0.2, dt=1e-2)
    eq = Equilibrium(law)
    eq.solve(net.lengths())                        # builds SNES, its vectors, the chord
    free, N = eq.free, eq.N
    rng = np.random.default_rng(5)
    net.X[free] += 1e-3 * rng.standard_normal((len(free), 2))   # out of balance
    lprev = net.lengths()
    res = eq.residual
    cur, start = np.empty(N), np.empty(N)
    for chord, taken in ((eq.predictor.chord, True), (None, False)):
        got = res.predict(net.X, lprev, eq.active, None, None, cur, start, chord,
                          eq.snes, eq.x, eq.r0)
        assert got == taken
        r0, r1 = np.empty(N), np.empty(N)
        res.evaluate(cur, r0)
        if chord is not None:
            xc = cur - chord.solve(r0)
            res.evaluate(xc, r1)
            assert np.linalg.norm(r1) < 0.1 * np.linalg.norm(r0)   # the step helps here
            assert np.allclose(start, xc, rtol=0, atol=1e-14)
            assert np.allclose(eq.r0.getArray(), r1, rtol=0, atol=1e-12 * np.abs(r0).max())
        else:
            assert np.array_equal(start, cur)
        assert np.array_equal(eq.x.getArray(), start)
    # a start that passes SNES's test already (||R|| < atol): no chord step, and SNES
    # gets R there
    r0 = np.empty(N)
    assert not res.predict(net.X, lprev, eq.active, None, None, cur, start, eq.predictor.chord,
                           eq.snes, eq.x, eq.r0, 1e300)
    res.evaluate(cur, r0)
    assert np.array_equal(start, cur) and np.array_equal(eq.r0.getArray(), r0)
    with pytest.raises(ValueError, match="x must have"):
        res.predict(net.X, lprev, eq.active, None, None, cur, start, None, eq.snes,
                    PETSc.Vec().createSeq(N + 2, comm=PETSc.COMM_SELF), eq.r0)
