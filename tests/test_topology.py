"""Topology after snapping: surviving triangles, boundary, fragments, emboli (MODEL.md 3)."""
import numpy as np
import pytest

from clot_petsc.clot import ANCHOR, BOUNDARY, INTERIOR, from_points
from clot_petsc.clot import topology as tp


def bond_index(net, i, j):
    i, j = min(i, j), max(i, j)
    return int(np.flatnonzero((net.bonds[:, 0] == i) & (net.bonds[:, 1] == j))[0])


def square(x0=0.0, anchored=True):
    """Unit square, corners 0..3 counter-clockwise, split into two triangles."""
    X = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float) + [x0, 0]
    kind = [ANCHOR, ANCHOR, BOUNDARY, BOUNDARY] if anchored else [BOUNDARY] * 4
    return X, np.array(kind)


def test_square_cut_diagonal():
    net = from_points(*square())
    assert net.n_bonds == 5 and len(net.triangles) == 2
    assert tp.surviving_triangles(net).all()
    diag = int(np.flatnonzero(tp.edge_triangle_count(net) == 2)[0])
    assert sorted(net.bonds[diag]) in ([0, 2], [1, 3])
    np.testing.assert_array_equal(tp.boundary_edges(net), np.arange(5) != diag)
    net.alive[diag] = False
    assert not tp.surviving_triangles(net).any()
    # the four sides are alive bonds on no surviving triangle: all boundary edges
    np.testing.assert_array_equal(tp.boundary_edges(net), np.arange(5) != diag)
    np.testing.assert_array_equal(tp.classify(net), [ANCHOR, ANCHOR, BOUNDARY, BOUNDARY])
    fr = tp.fragments(net)
    assert fr.n == 1 and fr.area[0] == 0.0                  # a ring of bonds, no area
    np.testing.assert_allclose(fr.centroid[0], [0.5, 0.5])  # bead mean


def hexagon():
    """A centre bead (0, interior) and a ring of six (boundary; 1 and 2 anchors)."""
    ang = np.arange(6) * np.pi / 3
    X = np.vstack([[0, 0], np.stack([np.cos(ang), np.sin(ang)], axis=1)])
    kind = np.array([INTERIOR, ANCHOR, ANCHOR, BOUNDARY, BOUNDARY, BOUNDARY, BOUNDARY])
    return from_points(X, kind)


def test_cut_spoke_exposes_centre():
    net = hexagon()
    assert net.n_bonds == 12 and len(net.triangles) == 6
    np.testing.assert_array_equal(tp.classify(net), net.kind)   # consistent at build
    net.alive[bond_index(net, 0, 4)] = False
    assert tp.surviving_triangles(net).sum() == 4
    changed = tp.update_kinds(net)
    np.testing.assert_array_equal(changed, [0])
    assert net.kind[0] == BOUNDARY
    assert (net.kind[[1, 2]] == ANCHOR).all()                   # anchors stay anchors
    fr = tp.fragments(net)
    area_full = 6 * np.sqrt(3) / 4
    assert fr.n == 1 and fr.area[0] == pytest.approx(area_full * 4 / 6)


def test_isolated_bead_is_boundary_fragment():
    net = hexagon()
    for j in range(1, 7):
        net.alive[bond_index(net, 0, j)] = False
    tp.update_kinds(net)
    assert net.kind[0] == BOUNDARY                   # a lone bead moves with the fluid
    fr = tp.fragments(net)
    assert fr.n == 2
    lone = fr.labels[0]
    assert fr.count[lone] == 1 and fr.area[lone] == 0 and fr.embolus[lone]
    np.testing.assert_allclose(fr.centroid[lone], [0, 0])
    assert fr.anchored[fr.labels[1]]


def test_bridge_cut_makes_embolus():
    Xa, ka = square(0.0, anchored=True)
    Xb, kb = square(3.0, anchored=False)
    net = from_points(np.vstack([Xa, Xb]), np.concatenate([ka, kb]),
                      outline=None)
    # keep only the two squares and one bridge bond (1, 4): kill every other bond
    # that crosses the gap, and their triangles die with them
    crossing = (net.bonds < 4).sum(axis=1) == 1
    bridge = bond_index(net, 1, 4)
    net.alive[crossing] = False
    net.alive[bridge] = True
    fr = tp.fragments(net)
    assert fr.n == 1
    assert fr.area[0] == pytest.approx(2.0)
    np.testing.assert_allclose(fr.centroid[0], [2.0, 0.5])
    tp.update_kinds(net)
    assert (net.kind[4:] == BOUNDARY).all()
    # cut the bridge: two fragments, the one without anchors is an embolus
    net.alive[bridge] = False
    fr = tp.fragments(net)
    assert fr.n == 2
    left, right = fr.labels[0], fr.labels[4]
    assert left != right and (fr.labels[:4] == left).all() and (fr.labels[4:] == right).all()
    np.testing.assert_array_equal(fr.count[[left, right]], [4, 4])
    np.testing.assert_allclose(fr.area[[left, right]], [1.0, 1.0])
    np.testing.assert_allclose(fr.centroid[left], [0.5, 0.5])
    np.testing.assert_allclose(fr.centroid[right], [3.5, 0.5])
    assert fr.anchored[left] and fr.embolus[right] and not fr.embolus[left]


def test_semi_ellipse_build_is_a_fixed_point():
    from clot_petsc.clot import semi_ellipse
    net = semi_ellipse(1.0, 0.3, 0.2, n_boundary=40, seed=5)
    kind0 = net.kind.copy()
    assert tp.update_kinds(net).size == 0
    np.testing.assert_array_equal(net.kind, kind0)
    count = tp.edge_triangle_count(net)
    assert set(np.unique(count)) <= {1, 2}
    fr = tp.fragments(net)
    assert fr.n == 1 and fr.anchored[0]
    assert fr.area[0] == pytest.approx(np.pi * 0.3 * 0.2 / 2, rel=2e-3)
    # area centroid of a semi-ellipse: (cx, 4 b / (3 pi))
    np.testing.assert_allclose(fr.centroid[0], [1.0, 4 * 0.2 / (3 * np.pi)], atol=1e-3)
