"""Several clots in one channel (clot.centers): one merged network with no bond between
clots, each clot its own anchored fragment, validation, and a short run on 1 and 2 ranks."""
import numpy as np
import pytest

from clot_petsc import scene as sc
from clot_petsc.clot import topology
from clot_petsc.clot.build import build_network
from clot_petsc.clot.network import ANCHOR, BOUNDARY, INTERIOR, merge, semi_ellipse
from clot_petsc.errors import SceneError
from conftest import run_cli, same_on_one_and_two_ranks


@pytest.fixture(scope="module")
def three():
    scene = sc.resolve("three_clots")
    return scene, build_network(scene["clot"])


def test_merged_network_has_no_bond_between_clots(three):
    scene, net = three
    parts = net.parts
    assert len(parts) == 4 and parts[0] == 0 and parts[-1] == net.n_beads
    clot_of = np.repeat(np.arange(3), np.diff(parts))
    assert np.array_equal(clot_of[net.bonds[:, 0]], clot_of[net.bonds[:, 1]])
    tri = clot_of[net.triangles]
    assert (tri == tri[:, :1]).all()
    # tri_bonds point at bonds of the same clot
    assert np.array_equal(clot_of[net.bonds[net.tri_bonds[:, 0], 0]], tri[:, 0])


def test_each_clot_has_its_beads_and_anchors(three):
    scene, net = three
    c = scene["clot"]
    for k, x in enumerate(c["centers"]):
        sl = slice(net.parts[k], net.parts[k + 1])
        X, kind = net.X[sl], net.kind[sl]
        assert np.count_nonzero(kind == BOUNDARY) == c["n_boundary"]
        anchors = X[kind == ANCHOR]
        assert len(anchors) > 2 and np.all(anchors[:, 1] == 0.0)
        assert anchors[:, 0].min() == pytest.approx(x - c["a"])
        assert anchors[:, 0].max() == pytest.approx(x + c["a"])
        assert X[:, 0].min() >= x - c["a"] - 1e-12 and X[:, 0].max() <= x + c["a"] + 1e-12
        assert np.count_nonzero(kind == INTERIOR) > 0
    f = topology.fragments(net)
    assert f.n == 3 and f.anchored.all()
    assert np.array_equal(f.labels, np.repeat(np.arange(3), np.diff(net.parts)))


def test_each_clot_its_own_interior(three):
    """Same outline beads, shifted; different interiors (clot k is seeded with seed + k)."""
    scene, net = three
    c = scene["clot"]
    one = semi_ellipse(c["centers"][0], c["a"], c["b"], n_boundary=c["n_boundary"],
                       min_spacing=c["interior_spacing"] * sc.boundary_spacing(c), seed=c["seed"])
    first = net.X[:net.parts[1]]
    assert np.array_equal(first, one.X)          # clot 1 is the single clot of that seed
    second = net.X[net.parts[1]:net.parts[2]] - [c["centers"][1] - c["centers"][0], 0]
    outline = net.kind[:net.parts[1]] != INTERIOR
    assert np.allclose(first[outline], second[outline], atol=1e-12)
    assert not np.allclose(first[~outline], second[~outline])


def test_clot_without_anchors_is_an_embolus(three):
    """Cut the middle clot from the wall: it becomes an embolus, the others stay put."""
    _, net = three
    net = net.copy()
    mid = np.zeros(net.n_beads, dtype=bool)
    mid[net.parts[1]:net.parts[2]] = True
    to_anchor = (net.kind[net.bonds] == ANCHOR).any(axis=1) & mid[net.bonds[:, 0]]
    net.alive[to_anchor] = False
    topology.update_kinds(net)
    f = topology.fragments(net)
    labels_mid = np.unique(f.labels[mid & (net.kind != ANCHOR)])
    assert len(labels_mid) == 1 and f.embolus[labels_mid[0]]
    for k in (0, 2):
        lab = np.unique(f.labels[net.parts[k]:net.parts[k + 1]])
        assert len(lab) == 1 and f.anchored[lab[0]]


def test_polygon_clots_at_centers():
    tri = [[0.3, 0.0], [0.7, 0.0], [0.5, 0.2]]
    scene = sc.resolve("three_clots", ["clot.shape=polygon", f"clot.vertices={tri}",
                                       "clot.n_boundary=60", "clot.centers=[1.0, 2.0]"])
    net = build_network(scene["clot"])
    assert len(net.parts) == 3
    for k, x in enumerate((1.0, 2.0)):
        X = net.X[net.parts[k]:net.parts[k + 1]]
        assert X[:, 0].min() == pytest.approx(x - 0.2) and X[:, 0].max() == pytest.approx(x + 0.2)


def test_merge_of_one_is_itself():
    net = semi_ellipse(1.0, 0.2, 0.2, n_boundary=20)
    assert merge([net]) is net
    with pytest.raises(SceneError):
        merge([])


@pytest.mark.parametrize("centers,needle", [
    ("[1.0, 1.4]", "clots 1 and 2 (x = 1, 1.4) overlap"),
    ("[2.0, 1.0, 1.3]", "clots 2 and 3"),
    ("[0.2, 2.0]", "clot 1 (x = 0.2) spans [-0.05, 0.45]; every clot must lie within"),
    ("[1.0, 4.9]", "clot 2 (x = 4.9)"),
    ("[1.0, true]", "clot.centers"),
    ("1.0", "clot.centers = 1.0: expected a list"),
])
def test_bad_centers(centers, needle):
    with pytest.raises(SceneError) as err:
        sc.resolve("three_clots", [f"clot.centers={centers}"])
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_bad_centers_with_points_shape(tmp_path):
    pts = tmp_path / "p.csv"
    pts.write_text("0,0,2\n1,0,2\n0.5,0.5,1\n")
    with pytest.raises(SceneError, match="not points"):
        sc.resolve("three_clots", ["clot.shape=points", f"clot.points_file='{pts}'"])


def test_bad_centers_cli_one_line_exit_2(tmp_path):
    out = tmp_path / "res"
    p = run_cli(["run", "three_clots", "clot.centers=[1.0, 1.2]", "--out", out])
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "clot.centers" in lines[0] and "overlap" in lines[0]
    assert not out.exists()


@pytest.mark.mpi
def test_three_clots_run_same_on_two_ranks_as_one(tmp_path):
    """The 3-clot scene: the middle clot straddles the two ranks' boundary (x = 2.5)."""
    args = ["run", "three_clots", "time.steps=12", "flow.inflow=poiseuille",
            "output.plots=false", "--quiet"]
    a, _ = same_on_one_and_two_ranks(tmp_path, args)
    beads = a["beads"]
    assert len(beads) == 3 * 363
    cols = [c.decode() for c in a["diagnostics_columns"]]
    d = a["diagnostics"]
    assert d[-1, cols.index("fragments")] == 3 and d[-1, cols.index("emboli")] == 0
    moved = beads - build_network(sc.resolve("three_clots")["clot"]).X
    assert np.abs(moved).max() > 0
