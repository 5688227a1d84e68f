"""Delta kernels, spreading and interpolation on one rank (fast unit tests).

Properties asserted both ways: what a kernel's registry entry claims must hold to
round-off, and what it does not claim must really fail (so the documentation stays true).
"""
import numpy as np
import pytest
from petsc4py import PETSc

from clot_petsc import _ib_transfer
from clot_petsc.errors import SceneError
from clot_petsc.grid import MACGrid
from clot_petsc.ib import KERNELS, Transfer, get_kernel
from clot_petsc.ib.kernels import K6, delta_2d

NAMES = sorted(KERNELS)
EXACT = 1e-13
R = np.linspace(0.0, 1.0, 1001)          # one period of the shifts is enough
I = np.arange(-4, 6)[:, None]             # covers every support (half-width <= 3)


def _shifted(name):
    d = R[None, :] - I
    return d, KERNELS[name].phi(d)


@pytest.fixture(scope="module")
def grid():
    # non-square cells (hx = 1/12, hy = 1/16) so that an hx/hy mix-up shows
    return MACGrid(2.0, 1.0, 24, 16, comm=PETSc.COMM_SELF)


def _markers(rng, n, grid, margin=0.0):
    lo = np.array([margin * grid.hx, margin * grid.hy])
    hi = np.array([grid.lx - margin * grid.hx, grid.ly - margin * grid.hy])
    return lo + (hi - lo) * rng.random((n, 2))


# ---------------------------------------------------------------------------- kernels
@pytest.mark.parametrize("name", NAMES)
def test_partition_of_unity(name):
    _, p = _shifted(name)
    assert np.abs(p.sum(axis=0) - 1.0).max() < EXACT


@pytest.mark.parametrize("name", NAMES)
def test_even_odd(name):
    _, p = _shifted(name)
    err = np.abs(p[::2].sum(axis=0) - 0.5).max()
    if KERNELS[name].even_odd:
        assert err < EXACT
    else:
        assert err > 1e-2


@pytest.mark.parametrize("name", NAMES)
def test_first_moment(name):
    d, p = _shifted(name)
    m1 = np.abs((d * p).sum(axis=0)).max()
    if KERNELS[name].first_moment:
        assert m1 < EXACT
    else:  # cosine4: not zero, but small (max about 0.021)
        assert 1e-3 < m1 < 0.03


@pytest.mark.parametrize("name", NAMES)
def test_higher_moments(name):
    d, p = _shifted(name)
    k = KERNELS[name]
    m2 = (d * d * p).sum(axis=0)
    if k.second_moment is None:
        assert np.ptp(m2) > 1e-3
    else:
        assert np.abs(m2 - k.second_moment).max() < EXACT
    m3 = np.abs((d ** 3 * p).sum(axis=0)).max()
    assert (m3 < EXACT) if k.third_moment else (m3 > 1e-3)


@pytest.mark.parametrize("name", NAMES)
def test_sum_of_squares(name):
    _, p = _shifted(name)
    s = (p * p).sum(axis=0)
    c = KERNELS[name].sum_squares
    if c is None:
        assert np.ptp(s) > 1e-2
    else:
        assert np.abs(s - c).max() < EXACT


def test_documented_constants():
    assert KERNELS["peskin4"].sum_squares == 3 / 8
    assert KERNELS["cosine4"].sum_squares == 3 / 8
    assert KERNELS["roma3"].sum_squares == 0.5
    assert K6 == pytest.approx(59 / 60 - np.sqrt(29) / 20)


@pytest.mark.parametrize("name", NAMES)
def test_support_symmetry_positivity(name):
    k = KERNELS[name]
    r = np.linspace(-k.support - 1.0, k.support + 1.0, 20001)
    p = k.phi(r)
    assert np.all(p[np.abs(r) >= k.support] == 0.0)
    assert np.all(p[np.abs(r) < k.support - 1e-3] > 0.0)
    assert np.all(p >= 0.0)
    assert np.abs(p - k.phi(-r)).max() < 1e-15
    assert k.npoints == int(2 * k.support)


@pytest.mark.parametrize("name", NAMES)
def test_continuity(name):
    # the piecewise formulas join up at every breakpoint (half-integers and integers)
    k = KERNELS[name]
    b = np.arange(-k.support, k.support + 0.25, 0.5)
    jump = np.abs(k.phi(b + 1e-10) - k.phi(b - 1e-10)).max()
    assert jump < 1e-7


@pytest.mark.parametrize("name", NAMES)
def test_cython_phi_matches_python(name):
    k = KERNELS[name]
    assert _ib_transfer.KERNEL_IDS[name] == k.kid
    r = np.concatenate([np.linspace(-3.5, 3.5, 7001), np.arange(-4.0, 4.5, 0.5)])
    np.testing.assert_allclose(_ib_transfer.phi(r, k.kid), k.phi(r), rtol=0, atol=1e-15)


def test_unknown_names():
    with pytest.raises(SceneError, match="allowed: .*peskin4"):
        get_kernel("gauss")
    with pytest.raises(SceneError, match="bilinear"):
        Transfer(MACGrid(1.0, 1.0, 6, 6, comm=PETSc.COMM_SELF), interpolation="linear")
    with pytest.raises(ValueError, match="unknown kernel id"):
        _ib_transfer.phi(np.zeros(3), 99)


def test_delta_2d_non_square():
    d = delta_2d("peskin4", 0.3 * 0.1, -0.7 * 0.2, 0.1, 0.2)
    assert d == pytest.approx(KERNELS["peskin4"].phi(0.3) * KERNELS["peskin4"].phi(-0.7)
                              / 0.02)


# ---------------------------------------------------------------------------- transfer
@pytest.mark.parametrize("name", NAMES)
def test_spread_interpolate_adjoint(grid, name):
    rng = np.random.default_rng(1)
    gh = grid.ghosted
    X = _markers(rng, 40, grid)          # near-wall markers too: local arrays keep all
    F = rng.standard_normal(X.shape)
    UL = rng.standard_normal(gh.shape)
    VL = rng.standard_normal(gh.shape)
    FU = np.zeros(gh.shape)
    FV = np.zeros(gh.shape)
    kid = KERNELS[name].kid
    _ib_transfer.spread(X, F, FU, FV, gh.xs, gh.ys, grid.hx, grid.hy, kid)
    out = np.empty_like(X)
    _ib_transfer.interpolate(UL, VL, X, out, gh.xs, gh.ys, grid.hx, grid.hy, kid)
    lhs = (FU * UL + FV * VL).sum() * grid.hx * grid.hy
    rhs = (F * out).sum()
    assert lhs == pytest.approx(rhs, rel=1e-12)


def test_spread_matches_direct_sum(grid):
    # one marker, against the reference delta evaluated at every face
    gh = grid.ghosted
    X = np.array([[0.73, 0.41]])
    F = np.array([[1.5, -0.25]])
    FU = np.zeros(gh.shape)
    FV = np.zeros(gh.shape)
    _ib_transfer.spread(X, F, FU, FV, gh.xs, gh.ys, grid.hx, grid.hy, 3)
    for field, A, f in (("u", FU, F[0, 0]), ("v", FV, F[0, 1])):
        Xf, Yf = grid.coords(field, gh)
        ref = f * delta_2d("peskin4", Xf - X[0, 0], Yf - X[0, 1], grid.hx, grid.hy)
        np.testing.assert_allclose(A, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_spread_and_interpolation_weights_match_the_reference_kernels(grid, name):
    # the C stencils (Peskin 4-point from one square root per marker and direction)
    # against the numpy kernels, for random markers and markers on, and within round-off
    # of, the face lattice (the stencil's first point and fractional offset at its edges)
    rng = np.random.default_rng(11)
    gh = grid.ghosted
    X = _markers(rng, 60, grid, margin=3.5)
    on = np.array([[0.5, 0.5], [1.0, 0.25], [1.25, 0.5]])
    X = np.vstack([X, on, np.nextafter(on, 0.0), np.nextafter(on, 9.0)])
    kid = KERNELS[name].kid
    for k in range(len(X)):
        F = np.array([[1.0, -2.0]])
        FU, FV = np.zeros(gh.shape), np.zeros(gh.shape)
        _ib_transfer.spread(X[k:k + 1], F, FU, FV, gh.xs, gh.ys, grid.hx, grid.hy, kid)
        UL, VL = rng.standard_normal(gh.shape), rng.standard_normal(gh.shape)
        out = np.empty((1, 2))
        _ib_transfer.interpolate(UL, VL, X[k:k + 1], out, gh.xs, gh.ys, grid.hx, grid.hy,
                                 kid)
        for c, (field, A, L) in enumerate((("u", FU, UL), ("v", FV, VL))):
            Xf, Yf = grid.coords(field, gh)
            ref = delta_2d(name, Xf - X[k, 0], Yf - X[k, 1], grid.hx, grid.hy)
            np.testing.assert_allclose(A, F[0, c] * ref, rtol=0,
                                       atol=1e-13 / (grid.hx * grid.hy))
            assert out[0, c] == pytest.approx((L * ref).sum() * grid.hx * grid.hy,
                                              rel=1e-12, abs=1e-13)


@pytest.mark.parametrize("name", NAMES)
def test_force_conservation(grid, name):
    rng = np.random.default_rng(2)
    X = _markers(rng, 30, grid, margin=KERNELS[name].support + 0.5)
    F = rng.standard_normal(X.shape)
    tr = Transfer(grid, kernel=name)
    fu, fv = tr.spread(X, F, grid.create_vec(), grid.create_vec())
    total = np.array([grid.gather(fu).sum(), grid.gather(fv).sum()]) * grid.hx * grid.hy
    np.testing.assert_allclose(total, F.sum(axis=0), rtol=1e-12, atol=1e-12)


def test_spread_added_to_a_right_hand_side(grid):
    # add=True: scale times the force density added to what the vectors hold (the
    # stepper's right-hand side), nothing else touched; the default overwrites
    rng = np.random.default_rng(4)
    X = _markers(rng, 12, grid)
    F = rng.standard_normal(X.shape)
    tr = Transfer(grid)
    fu, fv = tr.spread(X, F, grid.create_vec(), grid.create_vec())
    ru, rv = grid.create_vec(), grid.create_vec()
    base = rng.standard_normal(grid.owned.shape)
    for vec in (ru, rv):
        grid.owned_array(vec)[...] = base
        grid.modified(vec)
    tr.spread(X, F, ru, rv, add=True, scale=0.25)
    for got, density in ((ru, fu), (rv, fv)):
        np.testing.assert_allclose(grid.owned_array(got), base + 0.25 * grid.owned_array(density),
                                   rtol=1e-14, atol=1e-14 * np.abs(base).max())
        untouched = grid.owned_array(density) == 0.0
        assert untouched.any() and np.array_equal(grid.owned_array(got)[untouched],
                                                  base[untouched])
    tr.spread(X, F, ru, rv)                       # the default: overwritten
    assert np.array_equal(grid.owned_array(ru), grid.owned_array(fu))


def test_force_beyond_wall_is_dropped(grid):
    # a marker half a cell above the bottom wall loses the part spread below y = 0
    tr = Transfer(grid, kernel="peskin4")
    X = np.array([[1.0, 0.5 * grid.hy]])
    F = np.array([[1.0, 1.0]])
    fu, fv = tr.spread(X, F, grid.create_vec(), grid.create_vec())
    sx = grid.gather(fu).sum() * grid.hx * grid.hy
    sy = grid.gather(fv).sum() * grid.hx * grid.hy
    assert 0.5 < sx < 1.0 and 0.3 < sy < 1.0


def test_transfer_spread_equals_local_kernel(grid):
    # Transfer = kernel on local arrays + the interior points of the global vector
    rng = np.random.default_rng(3)
    X = _markers(rng, 25, grid)
    F = rng.standard_normal(X.shape)
    gh, o = grid.ghosted, grid.owned
    FU = np.zeros(gh.shape)
    FV = np.zeros(gh.shape)
    _ib_transfer.spread(X, F, FU, FV, gh.xs, gh.ys, grid.hx, grid.hy, 3)
    fu, fv = Transfer(grid).spread(X, F, grid.create_vec(), grid.create_vec())
    inner = (slice(o.ys - gh.ys, o.ye - gh.ys), slice(o.xs - gh.xs, o.xe - gh.xs))
    FV[inner][-1, :] = 0.0  # the dummy upper-wall row
    np.testing.assert_array_equal(grid.gather(fu), FU[inner])
    np.testing.assert_array_equal(grid.gather(fv), FV[inner])


def _linear_fields(grid):
    gh = grid.ghosted
    Xu, Yu = grid.coords("u", gh)
    Xv, Yv = grid.coords("v", gh)
    fu = lambda x, y: 0.3 + 1.7 * x - 2.1 * y  # noqa: E731
    fv = lambda x, y: -1.1 + 0.4 * x + 3.2 * y  # noqa: E731
    return fu, fv, fu(Xu, Yu), fv(Xv, Yv)


@pytest.mark.parametrize("name", [n for n in NAMES if KERNELS[n].first_moment])
def test_delta_interpolation_exact_for_linear(grid, name):
    rng = np.random.default_rng(4)
    X = _markers(rng, 50, grid)  # ghost values are the linear field too: walls included
    fu, fv, UL, VL = _linear_fields(grid)
    out = Transfer(grid, kernel=name).interpolate(UL, VL, X)
    np.testing.assert_allclose(out[:, 0], fu(X[:, 0], X[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], fv(X[:, 0], X[:, 1]), rtol=0, atol=1e-12)


def test_cosine4_interpolation_not_exact_for_linear(grid):
    rng = np.random.default_rng(4)
    X = _markers(rng, 50, grid)
    fu, _, UL, VL = _linear_fields(grid)
    out = Transfer(grid, kernel="cosine4").interpolate(UL, VL, X)
    err = np.abs(out[:, 0] - fu(X[:, 0], X[:, 1])).max()
    # error = gradient . (first moment) h, and |first moment| <= 0.022
    assert 1e-6 < err <= 0.022 * (1.7 * grid.hx + 2.1 * grid.hy)


def test_bilinear_exact_for_linear_and_matches_formula(grid):
    rng = np.random.default_rng(5)
    X = _markers(rng, 50, grid)
    gh = grid.ghosted
    fu, fv, UL, VL = _linear_fields(grid)
    tr = Transfer(grid, kernel="peskin6", interpolation="bilinear")
    out = tr.interpolate(UL, VL, X)
    np.testing.assert_allclose(out[:, 0], fu(X[:, 0], X[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], fv(X[:, 0], X[:, 1]), rtol=0, atol=1e-12)
    # on a random field: the textbook 4-face bilinear formula, written out in numpy
    UL = rng.standard_normal(gh.shape)
    VL = rng.standard_normal(gh.shape)
    out = tr.interpolate(UL, VL, X)
    for c, (A, sx, sy) in enumerate(((UL, 1.0, 0.5), (VL, 0.5, 1.0))):
        s = X[:, 0] / grid.hx - sx
        t = X[:, 1] / grid.hy - sy
        i, j = np.floor(s).astype(int), np.floor(t).astype(int)
        a, b = s - i, t - j
        il, jl = i - gh.xs, j - gh.ys
        ref = ((1 - a) * (1 - b) * A[jl, il] + a * (1 - b) * A[jl, il + 1]
               + (1 - a) * b * A[jl + 1, il] + a * b * A[jl + 1, il + 1])
        np.testing.assert_allclose(out[:, c], ref, rtol=0, atol=1e-13)


def test_owned_mask_single_rank(grid):
    X = np.array([[-0.1, 0.5], [0.0, 0.0], [grid.lx, grid.ly], [1.0, 1.2], [1.0, 0.5]])
    assert Transfer(grid).owned_mask(X).all()


def test_support_outside_raises(grid):
    gh = grid.ghosted
    X = np.array([[0.5, 0.5], [grid.lx + 2.0, 0.5]])
    F = np.ones_like(X)
    with pytest.raises(ValueError, match="marker 1"):
        _ib_transfer.spread(X, F, np.zeros(gh.shape), np.zeros(gh.shape), gh.xs, gh.ys,
                            grid.hx, grid.hy, 3)
    with pytest.raises(ValueError, match="marker 1"):
        _ib_transfer.interpolate(np.zeros(gh.shape), np.zeros(gh.shape), X,
                                 np.empty_like(X), gh.xs, gh.ys, grid.hx, grid.hy, 3)
    tr = Transfer(grid)
    with pytest.raises(ValueError, match="marker 1"):
        tr.spread(X, F, grid.create_vec(), grid.create_vec())
    with pytest.raises(ValueError, match="non-finite"):
        tr.interpolate(np.zeros(gh.shape), np.zeros(gh.shape), [[np.nan, 0.5]])
    # a non-finite force, or a marker outside, is reported before anything is spread:
    # the vectors keep what they had
    fu, fv = grid.create_vec(), grid.create_vec()
    fu.set(7.0)
    with pytest.raises(ValueError, match="F has non-finite"):
        tr.spread([[0.5, 0.5]], [[np.inf, 0.0]], fu, fv)
    with pytest.raises(ValueError, match="marker 1"):
        tr.spread(X, F, fu, fv)
    assert fu.min()[1] == fu.max()[1] == 7.0
    # peskin6 needs 3 ghost u faces left of the first: x < 0 is too far for it
    with pytest.raises(ValueError, match="too close"):
        Transfer(grid, kernel="peskin6").spread([[-0.01, 0.5]], [[1.0, 0.0]],
                                                grid.create_vec(), grid.create_vec())


@pytest.mark.parametrize("name", NAMES)
def test_python_check_agrees_with_kernel_bounds(grid, name):
    # markers accepted by Transfer's replicated check never trip the C bounds check
    k = KERNELS[name]
    gh = grid.ghosted
    x = np.linspace(-4 * grid.hx, grid.lx + 4 * grid.hx, 801)
    y = np.linspace(-4 * grid.hy, grid.ly + 4 * grid.hy, 401)
    X = np.column_stack([x, np.resize(y, x.size)])
    tr = Transfer(grid, kernel=name)
    for row in X:
        try:
            tr._check_inside(row[None, :], k.support, k.npoints)
        except ValueError:
            continue
        _ib_transfer.spread(row[None, :], np.ones((1, 2)), np.zeros(gh.shape),
                            np.zeros(gh.shape), gh.xs, gh.ys, grid.hx, grid.hy, k.kid)


@pytest.mark.parametrize("name", NAMES)
def test_fast_locate_matches_reference_checks(grid, name):
    # the one-pass C check (_locate) accepts exactly the markers the numpy reference
    # (_check_inside) accepts, and gives the same owner mask (owned_mask)
    k = KERNELS[name]
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-5 * grid.hx, grid.lx + 5 * grid.hx, 400),
                         rng.uniform(-5 * grid.hy, grid.ly + 5 * grid.hy, 400)])
    tr = Transfer(grid, kernel=name)
    for row in X:
        row = row[None, :]
        try:
            tr._check_inside(row, k.support, k.npoints)
            ok = True
        except ValueError:
            ok = False
        if ok:
            assert np.array_equal(tr._locate(row, k.support, k.npoints), tr.owned_mask(row))
        else:
            with pytest.raises(ValueError, match="too close"):
                tr._locate(row, k.support, k.npoints)


def test_marker_map_products_match_scipy():
    """The implicit force's C products on PETSc vectors (MarkerMap): J u and s J^T G
    against scipy's, both components interleaved bead-major; <J u, G> = <u, J^T G>
    (adjoint to round-off); wrong sizes are refused."""
    import scipy.sparse as sp
    from petsc4py import PETSc
    from clot_petsc import _ib_transfer
    rng = np.random.default_rng(3)
    n, faces = 37, 500
    Ju = sp.random(n, faces, density=0.03, random_state=1, format="csr")
    Jv = sp.random(n, faces, density=0.03, random_state=2, format="csr")
    jmap = _ib_transfer.MarkerMap(Ju, Jv, faces)
    u, v = rng.standard_normal(faces), rng.standard_normal(faces)
    uv, vv = (PETSc.Vec().createWithArray(a.copy(), comm=PETSc.COMM_SELF) for a in (u, v))
    z = np.empty(2 * n)
    jmap.interpolate(uv, vv, z)
    np.testing.assert_allclose(z[0::2], Ju @ u, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(z[1::2], Jv @ v, rtol=1e-14, atol=1e-14)
    G = rng.standard_normal(2 * n)
    du, dv = uv.duplicate(), vv.duplicate()
    du.set(7.0)                                    # overwritten, not added to
    jmap.spread(G, -2.0, du, dv)
    fu, fv = du.getArray().copy(), dv.getArray().copy()
    np.testing.assert_allclose(fu, -2.0 * (Ju.T @ G[0::2]), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(fv, -2.0 * (Jv.T @ G[1::2]), rtol=1e-14, atol=1e-14)
    assert abs(-2.0 * (z @ G) - (u @ fu + v @ fv)) <= 1e-12 * np.abs(z).sum() * np.abs(G).max()
    with pytest.raises(ValueError, match="z must have"):
        jmap.interpolate(uv, vv, np.empty(2 * n + 1))
    short = PETSc.Vec().createSeq(faces - 1, comm=PETSc.COMM_SELF)
    with pytest.raises(ValueError, match="owned entries"):
        jmap.spread(G, 1.0, du, short)
    with pytest.raises(ValueError, match="must both be"):
        _ib_transfer.MarkerMap(Ju, Jv[:, :-1], faces)


@pytest.mark.parametrize("m,n", [(1, 1), (7, 5), (200, 200), (402, 201)])
def test_dense_matvec_kernel_matches_numpy(m, n):
    # the marker-space product of the implicit coupling (csrc/linalg.pyx): rows in
    # blocks of four and the remainder, against numpy to round-off; shape errors
    from clot_petsc import _linalg
    rng = np.random.default_rng(m + n)
    A, x = rng.standard_normal((m, n)), rng.standard_normal(n)
    y = np.full(m, np.nan)
    _linalg.matvec(A, x, y)
    assert np.allclose(y, A @ x, rtol=0, atol=1e-13 * np.abs(A).sum(axis=1).max())
    with pytest.raises(ValueError, match="matvec"):
        _linalg.matvec(A, x[:-1] if n > 1 else np.zeros(2), y)


@pytest.mark.parametrize("n", [1, 3, 4, 7, 200, 202])
def test_symmetric_packed_map_matches_numpy(n):
    # the implicit coupling's packed marker-space map (csrc/linalg.pyx): panels of four
    # rows, n padded to a multiple of 4; only the upper triangle is read (a lower one
    # that disagrees changes nothing); about half the storage
    from clot_petsc import _linalg
    rng = np.random.default_rng(n)
    B = rng.standard_normal((n, n))
    A = B + B.T
    junk = np.triu(A) + np.tril(rng.standard_normal((n, n)), -1)
    S = _linalg.SymmetricMap(np.ascontiguousarray(junk))
    x, y = rng.standard_normal(n), np.full(n, np.nan)
    S.apply(x, y)
    assert np.allclose(y, A @ x, rtol=0, atol=1e-13 * np.abs(A).sum(axis=1).max())
    npad = 4 * ((n + 3) // 4)
    assert S.stored == npad * npad // 2 + 2 * npad
    with pytest.raises(ValueError, match="must have"):
        S.apply(x, np.empty(n + 1))
    with pytest.raises(ValueError, match="square"):
        _linalg.SymmetricMap(np.zeros((n, n + 1)))
