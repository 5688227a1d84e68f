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


def test_start_guess_and_scatter_equal_numpy(beads):
    X, free, _, _ = beads
    rng = np.random.default_rng(4)
    x1, x2 = rng.standard_normal(10), rng.standard_normal(10)
    Xw, cur, start = np.zeros_like(X), np.empty(10), np.empty(10)
    _clot_step.start_guess(X, free, Xw, cur, start, x1, x2, True)
    assert np.array_equal(Xw, X) and np.array_equal(cur, X[free].ravel())
    assert np.array_equal(start, X[free].ravel() + (x2 - x1))
    _clot_step.start_guess(X, free, Xw, cur, start, cur, cur, False)
    assert np.array_equal(start, X[free].ravel())
    Y = X.copy()
    _clot_step.scatter_rows(x1, free, Y)
    ref = X.copy()
    ref[free] = x1.reshape(-1, 2)
    assert np.array_equal(Y, ref)
    with pytest.raises(ValueError, match="out of range"):
        _clot_step.scatter_rows(x1, np.array([0, 1, 2, 3, 30]), Y)
    with pytest.raises(ValueError, match="shapes"):
        _clot_step.start_guess(X, free, Xw, cur[:-1], start, x1, x2, True)
