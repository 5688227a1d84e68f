"""Network builders: semi-ellipse, polygon, user points (MODEL.md section 3)."""
import numpy as np
import pytest
from matplotlib.path import Path
from scipy.integrate import quad
from scipy.spatial import cKDTree

from clot_petsc.clot import (ANCHOR, BOUNDARY, INTERIOR, from_points, from_polygon,
                             load_points, semi_ellipse)
from clot_petsc.clot import topology as tp
from clot_petsc.errors import SceneError

CX, A, B = 2.0, 0.3, 0.2


@pytest.fixture(scope="module")
def clot():
    return semi_ellipse(CX, A, B, n_boundary=100, seed=7)


def arc_length(t0, t1):
    return quad(lambda t: np.hypot(A * np.sin(t), B * np.cos(t)), t0, t1,
                epsabs=1e-14, epsrel=1e-12)[0]


def check_triangulation(net):
    """Common invariants: bonds from triangle edges, positive lengths and areas."""
    assert (net.L0 > 0).all()
    np.testing.assert_allclose(net.L0, net.lengths())
    assert (net.bonds[:, 0] < net.bonds[:, 1]).all()
    assert len(np.unique(net.bonds, axis=0)) == net.n_bonds
    assert (tp.triangle_areas(net) > 0).all()                # counter-clockwise
    for k in range(3):                                       # tri_bonds match edges
        edge = np.sort(net.triangles[:, [k, (k + 1) % 3]], axis=1)
        np.testing.assert_array_equal(net.bonds[net.tri_bonds[:, k]], edge)
    assert set(np.unique(tp.edge_triangle_count(net))) <= {1, 2}
    np.testing.assert_array_equal(tp.classify(net), net.kind)


def test_semi_ellipse_counts(clot):
    c = clot.counts()
    assert c["boundary"] == 100
    h = 2 * arc_length(0, np.pi / 2) / 100
    assert c["anchor"] == round(2 * A / h) + 1
    # default fill: 0.5 beads per h^2 of the bead polygon (= the triangulated area)
    assert c["interior"] == int(0.5 * tp.triangle_areas(clot).sum() / h ** 2)
    check_triangulation(clot)
    net = semi_ellipse(CX, A, B, n_boundary=30, n_interior=25, n_anchor=7)
    assert net.counts() == dict(interior=25, boundary=30, anchor=7,
                                bonds_alive=net.n_bonds)
    empty = semi_ellipse(CX, A, B, n_boundary=30, n_interior=0)
    assert empty.counts()["interior"] == 0
    check_triangulation(empty)


def test_boundary_on_arc_evenly_spaced(clot):
    P = clot.X[clot.kind == BOUNDARY]
    np.testing.assert_allclose(((P[:, 0] - CX) / A) ** 2 + (P[:, 1] / B) ** 2, 1.0,
                               atol=1e-8)
    assert (P[:, 1] > 0).all()                               # ends are not on the wall
    t = np.sort(np.arctan2(P[:, 1] / B, (P[:, 0] - CX) / A))
    S = 2 * arc_length(0, np.pi / 2)
    h = S / 100
    gaps = np.array([arc_length(t[k], t[k + 1]) for k in range(99)])
    np.testing.assert_allclose(gaps, h, rtol=1e-6)
    assert arc_length(0, t[0]) == pytest.approx(h / 2, rel=1e-6)      # half a gap
    assert arc_length(t[-1], np.pi) == pytest.approx(h / 2, rel=1e-6)  # from each end


def test_anchors_on_the_wall(clot):
    Q = clot.X[clot.kind == ANCHOR]
    assert (Q[:, 1] == 0).all()
    x = np.sort(Q[:, 0])
    assert x[0] == pytest.approx(CX - A) and x[-1] == pytest.approx(CX + A)
    np.testing.assert_allclose(np.diff(x), np.diff(x).mean(), rtol=1e-9)


def test_min_spacing_and_inside(clot):
    h = 2 * arc_length(0, np.pi / 2) / 100
    inner = clot.X[clot.kind == INTERIOR]
    d, _ = cKDTree(clot.X).query(inner, k=2)
    assert d[:, 1].min() >= h * (1 - 1e-12)
    assert (((inner[:, 0] - CX) / A) ** 2 + (inner[:, 1] / B) ** 2 < 1).all()
    net = semi_ellipse(CX, A, B, n_boundary=50, n_interior=40, min_spacing=0.03)
    d, _ = cKDTree(net.X).query(net.X[net.kind == INTERIOR], k=2)
    assert d[:, 1].min() >= 0.03


def test_reproducible_with_seed(clot):
    again = semi_ellipse(CX, A, B, n_boundary=100, seed=7)
    np.testing.assert_array_equal(again.X, clot.X)
    np.testing.assert_array_equal(again.bonds, clot.bonds)
    other = semi_ellipse(CX, A, B, n_boundary=100, seed=8)
    assert not np.array_equal(other.X[other.kind == INTERIOR], clot.X[clot.kind == INTERIOR])


def test_delaunay_covers_the_shape(clot):
    area = tp.triangle_areas(clot).sum()
    Q, P = clot.X[clot.kind == ANCHOR], clot.X[clot.kind == BOUNDARY]
    ang = np.arctan2(P[:, 1] / B, (P[:, 0] - CX) / A)
    ring = np.vstack([Q[np.argsort(Q[:, 0])], P[np.argsort(ang)]])   # counter-clockwise
    x, y = ring[:, 0], ring[:, 1]
    shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    assert area == pytest.approx(shoelace, rel=1e-12)
    assert area == pytest.approx(np.pi * A * B / 2, rel=2e-3)


L_SHAPE = [(0, 0), (2, 0), (2, 0.5), (1, 0.5), (1, 1), (0, 1)]


def test_polygon_builder():
    net = from_polygon(L_SHAPE, n_boundary=80, seed=1)
    check_triangulation(net)
    c = net.counts()
    assert c["boundary"] == 80
    V = np.array(L_SHAPE, float)
    # boundary beads on the free edges, evenly spaced along them (h = 4 / 80)
    P = net.X[net.kind == BOUNDARY]
    E0, E1 = V, np.roll(V, -1, axis=0)
    t = np.clip(np.einsum("pej,ej->pe", P[:, None] - E0, E1 - E0)
                / ((E1 - E0) ** 2).sum(1), 0, 1)
    dist = np.linalg.norm(P[:, None] - (E0 + t[..., None] * (E1 - E0)), axis=2).min(1)
    assert dist.max() < 1e-12
    # perimeter coordinate of each bead along the free edges (all but the wall edge 0)
    free_len = np.linalg.norm(E1 - E0, axis=1) * (np.arange(len(V)) != 0)
    start = np.concatenate([[0], np.cumsum(free_len[1:])])        # edges 1..5
    edge = np.argmin(np.linalg.norm(P[:, None] - (E0 + t[..., None] * (E1 - E0)),
                                    axis=2) + 1e9 * (np.arange(len(V)) == 0), axis=1)
    s = np.sort(start[edge - 1] + t[np.arange(len(P)), edge] * free_len[edge])
    np.testing.assert_allclose(s, (np.arange(80) + 0.5) * 0.05, atol=1e-12)
    # anchors along the wall edge only, ends included
    Q = net.X[net.kind == ANCHOR]
    assert (Q[:, 1] == 0).all() and Q[:, 0].min() == 0 and Q[:, 0].max() == 2
    # no triangle across the notch; the triangles fill the L (corners cut by <= h/2)
    cent = net.X[net.triangles].mean(axis=1)
    assert Path(V).contains_points(cent).all()
    assert tp.triangle_areas(net).sum() == pytest.approx(1.5, rel=2e-3)
    d, _ = cKDTree(net.X).query(net.X[net.kind == INTERIOR], k=2)
    assert d[:, 1].min() >= 0.05 * (1 - 1e-12)
    # the reverse orientation gives a valid network too
    check_triangulation(from_polygon(L_SHAPE[::-1], n_boundary=80, seed=1))


@pytest.mark.parametrize("verts, match", [
    ([(0, 0), (1, 0)], "k >= 3"),
    ([(0, 0), (1, 0), (1, -1)], "above the wall"),
    ([(0, 0), (1, 1), (1, 0), (0, 1)], "simple"),
    ([(0, 0), (1, 0), (2, 0)], "simple|wall"),
])
def test_polygon_errors(verts, match):
    with pytest.raises(SceneError, match=match):
        from_polygon(verts, n_boundary=10)


def test_builder_errors():
    with pytest.raises(SceneError, match="a > 0"):
        semi_ellipse(0, -1, 1)
    with pytest.raises(SceneError, match="n_boundary"):
        semi_ellipse(0, 1, 1, n_boundary=2)
    with pytest.raises(SceneError, match="interior beads"):
        semi_ellipse(0, 0.3, 0.2, n_boundary=20, n_interior=2000)


def test_from_points_and_load(tmp_path):
    X = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.4]], float)
    kind = np.array([ANCHOR, ANCHOR, BOUNDARY, BOUNDARY, INTERIOR])
    net = from_points(X, kind)
    assert net.n_bonds == 8 and len(net.triangles) == 4
    np.testing.assert_array_equal(net.kind, kind)
    data = np.column_stack([X, kind])
    np.save(tmp_path / "p.npy", data)
    np.savetxt(tmp_path / "p.csv", data, delimiter=",", header="x,y,kind", comments="")
    np.savetxt(tmp_path / "p.txt", data)
    for name in ("p.npy", "p.csv", "p.txt"):
        X2, k2 = load_points(tmp_path / name)
        np.testing.assert_allclose(X2, X)
        np.testing.assert_array_equal(k2, kind)
    with pytest.raises(SceneError, match="does not exist"):
        load_points(tmp_path / "missing.csv")
    np.savetxt(tmp_path / "two.csv", X, delimiter=",")
    with pytest.raises(SceneError, match="x, y, kind"):
        load_points(tmp_path / "two.csv")
    (tmp_path / "junk.csv").write_text("x,y,kind\n1,2,three\n")
    with pytest.raises(SceneError, match="cannot read"):
        load_points(tmp_path / "junk.csv")


def test_from_points_errors():
    X = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    with pytest.raises(SceneError, match="kind"):
        from_points(X, [0, 1, 2, 5])
    with pytest.raises(SceneError, match="coincide"):
        from_points(np.vstack([X, X[:1]]), [1] * 5)
    with pytest.raises(SceneError, match="collinear"):
        from_points([[0, 0], [1, 0], [2, 0]], [1, 1, 1])
    with pytest.raises(SceneError, match="no triangle"):       # a bead outside the outline
        from_points(np.vstack([X, [[3, 0.5]]]), [1] * 5, outline=X)
