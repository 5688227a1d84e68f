"""The bead-spring network of the clot and the builders that make one (thesis section 2.2.2).

A :class:`Network` is plain data: bead positions and kinds, the bonds (edges of a Delaunay
triangulation) with their rest lengths and alive flags, and the triangles with the bond
index of each of their edges.  The bond law, the interior equilibrium and the topology
updates live in their own modules and act on it.

Builders
--------
:func:`semi_ellipse` (the thesis's clot), :func:`from_polygon` (a user outline) and
:func:`from_points` (a user point cloud, e.g. from :func:`load_points`).  The outline
builders share one recipe:

* the *free* part of the outline (every edge not lying on the wall y = 0) carries
  ``n_boundary`` BOUNDARY beads evenly spaced by arc length, at (k + 1/2) h, h = S / n,
  so none sits on the wall and the spacing is uniform across the corners;
* the wall part (edges with both ends on y = 0) carries ANCHOR beads from end to end,
  corners included, spaced ~ h;
* INTERIOR beads are drawn from ``numpy.random.default_rng(seed)`` uniformly inside the
  polygon of those beads, at least ``min_spacing`` (default h) from every other bead;
* all beads are Delaunay-triangulated; triangles of (near) zero area and triangles whose
  centroid lies outside the bead polygon (across a concavity) are dropped; the edges of
  the rest are the bonds, their initial lengths the rest lengths.

Finally the kinds are re-derived with the topology rule of :mod:`.topology`, so the built
network is a fixed point of the update that runs after every snap.

Several clots in one channel are built one by one and joined by :func:`merge` into one
network with no bond between them.

Cost: every step is vectorised and O(n log n) in the bead count (k-d trees, Qhull, sorts)
except the point-in-polygon tests, O(points x outline beads): the sampler applies them
only to candidates that pass the distance tests, and the triangles are tested only when
the outline is not convex (the semi-ellipse is).  A 1e5-bead clot builds in about 2 s.
"""
from __future__ import annotations

import os
import warnings

import numpy as np
from matplotlib.path import Path
from scipy.spatial import Delaunay, cKDTree

from .. import _bonds
from ..errors import SceneError
from .kinds import ANCHOR, BOUNDARY, INTERIOR, KIND_NAMES  # noqa: F401 (re-exported)
from .topology import classify as classify_kinds


#: Triangles with area below this fraction of their longest edge squared are degenerate.
SLIVER_RATIO = 1e-9
#: Default interior fill, beads per min_spacing^2 (random placement jams near 0.7).
FILL_DENSITY = 0.5


class Network:
    """Beads, bonds and triangles of a clot (arrays, no behaviour beyond bookkeeping).

    Parameters
    ----------
    X, kind : (n, 2) float, (n,) int
        Bead positions and kinds: INTERIOR (0), BOUNDARY (1) or ANCHOR (2).
    bonds, L0 : (m, 2) int, (m,) float
        Bead indices (i < j on each row) and rest lengths of the bonds.
    triangles : (t, 3) int
        Bead indices, counter-clockwise.
    tri_bonds : (t, 3) int
        ``tri_bonds[t, k]`` is the bond joining ``triangles[t, k]`` and
        ``triangles[t, (k + 1) % 3]``.
    alive : (m,) bool, optional
        Bonds that have not snapped (default all).
    parts : (k + 1,) int, optional
        Bead offsets of the k clots of a merged network (:func:`merge`).
    """

    def __init__(self, X, kind, bonds, L0, triangles, tri_bonds, alive=None, parts=None):
        self.X = np.ascontiguousarray(X, dtype=np.float64)
        #: bead offsets of the clots a merged network was made of (see :func:`merge`):
        #: clot k holds beads parts[k] .. parts[k + 1] - 1; None for a single clot
        self.parts = None if parts is None else np.asarray(parts, dtype=np.int64)
        self.kind = np.ascontiguousarray(kind, dtype=np.int8)
        self.bonds = np.ascontiguousarray(np.reshape(bonds, (-1, 2)), dtype=np.int64)
        self.L0 = np.ascontiguousarray(L0, dtype=np.float64)
        self.triangles = np.ascontiguousarray(np.reshape(triangles, (-1, 3)), dtype=np.int64)
        self.tri_bonds = np.ascontiguousarray(np.reshape(tri_bonds, (-1, 3)), dtype=np.int64)
        m = len(self.bonds)
        self.alive = (np.ones(m, dtype=bool) if alive is None
                      else np.array(alive, dtype=bool).reshape(m))
        n = len(self.X)
        if self.X.shape != (n, 2) or self.kind.shape != (n,) or self.L0.shape != (m,):
            raise SceneError("network: X must be (n, 2), kind (n,), L0 (m,) for m bonds")
        if self.tri_bonds.shape != self.triangles.shape:
            raise SceneError("network: triangles and tri_bonds must have the same shape")
        if not np.isin(self.kind, list(KIND_NAMES)).all():
            raise SceneError("network: kinds must be 0 (interior), 1 (boundary), 2 (anchor)")
        b, tb = self.bonds, self.tri_bonds
        if (b < 0).any() or (b >= n).any() or (b[:, 0] >= b[:, 1]).any():
            raise SceneError("network: bonds must be pairs i < j of bead indices")
        if (tb < 0).any() or (tb >= m).any():
            raise SceneError("network: tri_bonds must index bonds")

    n_beads = property(lambda self: len(self.X), doc="Number of beads.")
    n_bonds = property(lambda self: len(self.bonds), doc="Number of bonds, alive or not.")

    def lengths(self, X=None):
        """Length of every bond (alive or not) at positions ``X`` (default: current)."""
        X = np.ascontiguousarray(self.X if X is None else X, dtype=np.float64)
        out = np.empty(len(self.bonds))
        # the C loop: numpy's gather-subtract-norm costs ~50 us per call at 1e3 bonds,
        # and the clot step needs the lengths every step
        _bonds.bond_lengths(X, np.ascontiguousarray(self.bonds, dtype=np.int64), out)
        return out

    def foot_bonds(self):
        """Indices of the alive bonds from a BOUNDARY bead to an ANCHOR: the clot's feet,
        where its surface meets the wall (at the kinds of now)."""
        k = self.kind[self.bonds]
        foot = ((k[:, 0] == BOUNDARY) & (k[:, 1] == ANCHOR)) | (
            (k[:, 0] == ANCHOR) & (k[:, 1] == BOUNDARY))
        return np.flatnonzero(foot & self.alive)

    def counts(self):
        """Number of beads of each kind and of alive bonds, as a dict."""
        out = {name: int(np.count_nonzero(self.kind == k)) for k, name in KIND_NAMES.items()}
        out["bonds_alive"] = int(np.count_nonzero(self.alive))
        return out

    def copy(self):
        """A deep copy (positions, kinds and alive flags are mutated during a run)."""
        return Network(self.X.copy(), self.kind.copy(), self.bonds.copy(), self.L0.copy(),
                       self.triangles.copy(), self.tri_bonds.copy(), self.alive.copy(),
                       self.parts)

    def __repr__(self):
        c = self.counts()
        return (f"Network({c['interior']} interior, {c['boundary']} boundary, {c['anchor']} "
                f"anchor beads; {c['bonds_alive']}/{self.n_bonds} bonds alive)")


def _triangulate(X, kind, outline=None, classify=True, outline_of_beads=False):
    """Delaunay-triangulate the beads and return the Network (see the module docstring).

    ``outline_of_beads``: the outline is a polygon through beads with all the others
    inside it (the outline builders), so a convex one needs no point-in-polygon test.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    n = len(X)
    extent = float(np.ptp(X, axis=0).max()) if n else 0.0
    close = cKDTree(X).query_pairs(1e-12 * max(extent, 1e-300), output_type="ndarray")
    if len(close):
        raise SceneError(f"network: beads {close[0, 0]} and {close[0, 1]} coincide at "
                         f"{tuple(X[close[0, 0]])}")
    try:
        tri = Delaunay(X).simplices.astype(np.int64)
    except Exception as exc:  # Qhull's message is long and multi-line
        raise SceneError(f"network: Delaunay triangulation of {n} beads failed (all "
                         f"collinear?): {str(exc).splitlines()[0]}") from None
    P = X[tri]
    area2 = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    tri[area2 < 0] = tri[area2 < 0][:, ::-1]       # counter-clockwise
    longest2 = (np.diff(P[:, [0, 1, 2, 0]], axis=1) ** 2).sum(axis=2).max(axis=1)
    keep = np.abs(area2) > 2 * SLIVER_RATIO * longest2
    if outline is not None and not (outline_of_beads and _convex(outline)):
        # (a convex outline through all the beads on it is their hull: every Delaunay
        # triangle is inside, and the O(triangles x outline) test is skipped)
        keep &= Path(outline).contains_points(X[tri].mean(axis=1))
    tri = tri[keep]
    lost = np.setdiff1d(np.arange(n), tri)
    if len(lost):
        raise SceneError(f"network: {len(lost)} beads lie on no triangle (first: bead "
                         f"{lost[0]} at {tuple(X[lost[0]])}); move them inside the outline")
    edges = np.sort(tri[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    keys, inverse = np.unique(edges[:, 0] * n + edges[:, 1], return_inverse=True)
    bonds = np.stack([keys // n, keys % n], axis=1)
    L0 = np.linalg.norm(X[bonds[:, 1]] - X[bonds[:, 0]], axis=1)
    net = Network(X, kind, bonds, L0, tri, inverse.reshape(-1, 3))
    if classify:
        net.kind = classify_kinds(net)
    return net


def _convex(V):
    """Whether the closed polygon V turns one way only (collinear runs allowed)."""
    V = np.asarray(V, dtype=np.float64)
    E = np.roll(V, -1, axis=0) - V
    cross = E[:, 0] * np.roll(E[:, 1], -1) - E[:, 1] * np.roll(E[:, 0], -1)
    tol = 1e-12 * float((E ** 2).sum(axis=1).max())
    return bool((cross >= -tol).all() or (cross <= tol).all())


def _polygon_area(V):
    """Signed (shoelace) area of a closed polygon given by its vertices."""
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


# ---------------------------------------------------------------- outline builders


def _perimeter_beads(V, n_boundary, anchor_spacing, wall_tol):
    """Beads along a closed outline, in perimeter order, with their kinds, and h."""
    E = np.roll(V, -1, axis=0) - V                       # edge k: V[k] -> V[k+1]
    length = np.linalg.norm(E, axis=1)
    wall = (np.abs(V[:, 1]) <= wall_tol) & (np.abs(np.roll(V[:, 1], -1)) <= wall_tol)
    if wall.all():
        raise SceneError("network: the outline lies entirely on the wall y = 0")
    # start at a free edge that follows a wall edge, so a free run is not split
    start = int(np.flatnonzero(~wall & np.roll(wall, 1))[0]) if wall.any() else 0
    order = np.roll(np.arange(len(V)), -start)
    V, E, length, wall = V[order], E[order], length[order], wall[order]
    s_free = length * ~wall
    S = float(s_free.sum())
    h = S / n_boundary
    # each edge's beads as edge parameters in [0, 1); sorted by (edge, parameter)
    cum = np.concatenate([[0.0], np.cumsum(s_free)])
    s = (np.arange(n_boundary) + 0.5) * h
    be = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(V) - 1)
    bt = (s - cum[be]) / np.where(length[be] > 0, length[be], 1.0)
    spacing = h if anchor_spacing is None else anchor_spacing
    nseg = np.maximum(1, np.rint(length / spacing).astype(np.int64)) * wall
    # a wall run's last vertex is an anchor too (the next edge is free)
    end_of_run = wall & ~np.roll(wall, -1)
    na = nseg + end_of_run
    ae = np.repeat(np.arange(len(V)), na)
    first = np.repeat(np.cumsum(na) - na, na)
    at = (np.arange(len(ae)) - first) / np.repeat(np.maximum(nseg, 1), na)
    e = np.concatenate([be, ae])
    t = np.concatenate([bt, at])
    kind = np.concatenate([np.full(len(be), BOUNDARY), np.full(len(ae), ANCHOR)])
    idx = np.lexsort((t, e))
    e, t, kind = e[idx], t[idx], kind[idx]
    P = V[e] + t[:, None] * E[e]
    P[kind == ANCHOR, 1] = 0.0                            # exactly on the wall
    return P, kind.astype(np.int8), h


def _sample_interior(outline, fixed, n, d, rng, strict=True, max_rounds=500, stall=10):
    """``n`` random points inside ``outline``, pairwise and from ``fixed`` at least ``d``.

    Rejection sampling in batches: a candidate survives if it is inside, far enough from
    the beads placed so far, and from every *earlier* candidate of its batch (slightly
    stricter than sequential dart throwing, but vectorised and still reproducible).
    Stops after ``stall`` batches in a row that place nothing (the region is full): an
    error if ``strict``, else the points placed so far.
    """
    path = Path(outline)
    lo, hi = outline.min(axis=0), outline.max(axis=0)
    fixed_tree = cKDTree(fixed)
    accepted = np.empty((0, 2))
    batch, idle = min(max(256, 4 * n), 20000), 0
    for _ in range(max_rounds):
        cand = lo + (hi - lo) * rng.random((batch, 2))
        # the distance tests (O(log n) each) before the point-in-polygon test (O(outline)
        # each): late in the fill most candidates fail the first and never reach the second
        ok = fixed_tree.query(cand, distance_upper_bound=d)[0] >= d
        if len(accepted):
            ok[ok] = cKDTree(accepted).query(cand[ok], distance_upper_bound=d)[0] >= d
        ok[ok] = path.contains_points(cand[ok])
        cand = cand[ok]
        late = cKDTree(cand).query_pairs(d, output_type="ndarray")[:, 1]   # pairs i < j
        new = np.delete(cand, late, axis=0)[: n - len(accepted)]
        accepted = np.vstack([accepted, new])
        if len(accepted) == n:
            return accepted
        idle = 0 if len(new) else idle + 1
        if idle == stall:
            break
    if not strict:
        return accepted
    raise SceneError(f"network: placed only {len(accepted)} of {n} interior beads at "
                     f"min_spacing {d:.4g}; ask for fewer beads or a smaller spacing")


def _from_outline(V, n_boundary, n_interior, min_spacing, anchor_spacing, seed, wall_tol):
    n_boundary = int(n_boundary)
    if n_boundary < 3:
        raise SceneError(f"network: n_boundary must be at least 3, got {n_boundary}")
    P, kind, h = _perimeter_beads(V, n_boundary, anchor_spacing, wall_tol)
    d = h if min_spacing is None else float(min_spacing)
    if not d > 0:
        raise SceneError(f"network: min_spacing must be positive, got {min_spacing}")
    strict = n_interior is not None        # the default fill stops early if it is full
    if not strict:
        n_interior = int(FILL_DENSITY * abs(_polygon_area(P)) / d ** 2)
    if int(n_interior) < 0:
        raise SceneError(f"network: n_interior must be >= 0, got {n_interior}")
    inner = _sample_interior(P, P, int(n_interior), d, np.random.default_rng(seed), strict)
    X = np.vstack([P, inner])
    kind = np.concatenate([kind, np.full(len(inner), INTERIOR, dtype=np.int8)])
    return _triangulate(X, kind, outline=P, outline_of_beads=True)


def semi_ellipse(cx, a, b, n_boundary=100, n_interior=None, min_spacing=None,
                 n_anchor=None, seed=0):
    """The thesis's clot: a semi-ellipse standing on the wall y = 0.

    Parameters
    ----------
    cx, a, b : float
        Centre of the base, half-length along the wall, height.
    n_boundary : int
        BOUNDARY beads on the upper arc, evenly spaced by arc length at (k + 1/2) h,
        h = arc length / n_boundary: the arc's ends on the wall are *not* boundary beads
        (they are the outermost anchors).
    n_interior : int, optional
        Random interior beads (an error if they do not fit); default 0.5 * area /
        min_spacing^2, or as many as fit in a thin shape.
    min_spacing : float, optional
        Least distance of an interior bead to any other bead; default h.
    n_anchor : int, optional
        ANCHOR beads on the base [cx - a, cx + a] (ends included, evenly spaced);
        default round(2a / h) + 1.
    seed : int
        Seed of ``numpy.random.default_rng`` for the interior beads.
    """
    cx, a, b = float(cx), float(a), float(b)
    if not (np.isfinite(cx) and a > 0 and b > 0 and np.isfinite([a, b]).all()):
        raise SceneError(f"network: semi-ellipse needs a > 0 and b > 0, got a={a}, b={b}")
    # a fine polyline of the arc: chord lengths match arc length to ~1e-9 relative
    theta = np.linspace(0.0, np.pi, 20001)
    V = np.stack([cx + a * np.cos(theta), b * np.sin(theta)], axis=1)
    V[[0, -1], 1] = 0.0
    spacing = None
    if n_anchor is not None:
        if int(n_anchor) < 2:
            raise SceneError(f"network: n_anchor must be at least 2, got {n_anchor}")
        spacing = 2 * a / (int(n_anchor) - 1)
    return _from_outline(V, n_boundary, n_interior, min_spacing, spacing, seed,
                         wall_tol=1e-12 * a)


def _simple(V):
    """Whether the closed polygon V has no two non-adjacent edges that intersect."""
    A, B = V[None], np.roll(V, -1, axis=0)[None]

    def side(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    for lo in range(0, len(V), 512):            # chunks of edges keep memory bounded
        a, b = A[0, lo:lo + 512, None], B[0, lo:lo + 512, None]
        if ((side(a, b, A) * side(a, b, B) < 0) & (side(A, B, a) * side(A, B, b) < 0)).any():
            return False
    return True


def from_polygon(vertices, n_boundary=100, n_interior=None, min_spacing=None,
                 anchor_spacing=None, seed=0):
    """A clot with a user outline (a simple polygon on or above the wall y = 0).

    Parameters
    ----------
    vertices : (k, 2) array_like
        Polygon vertices in order (either orientation; the closing edge is implied).
        Edges with both ends on y = 0 are wall: they carry the anchors.  A polygon with
        no such edge makes a free clot (an embolus from the start).
    n_boundary : int
        BOUNDARY beads evenly spaced along the free part of the perimeter; sharp
        corners that fall between two beads are cut by at most h/2.
    n_interior, min_spacing, seed
        As in :func:`semi_ellipse`.
    anchor_spacing : float, optional
        Target spacing of the anchors along each wall edge (default h).

    """
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 2 or len(V) < 3 or not np.isfinite(V).all():
        raise SceneError("network: polygon vertices must be a finite (k >= 3, 2) array")
    if len(V) > 3 and np.allclose(V[0], V[-1]):
        V = V[:-1]
    tol = 1e-12 * float(np.ptp(V, axis=0).max())
    if (V[:, 1] < -tol).any():
        raise SceneError("network: polygon vertices must lie on or above the wall y = 0")
    if abs(_polygon_area(V)) <= tol ** 2 or not _simple(V):
        raise SceneError("network: the polygon must be simple (no crossing edges) "
                         "with nonzero area")
    if anchor_spacing is not None and not float(anchor_spacing) > 0:
        raise SceneError(f"network: anchor_spacing must be positive, got {anchor_spacing}")
    return _from_outline(V, n_boundary, n_interior, min_spacing, anchor_spacing, seed,
                         wall_tol=tol)


# ---------------------------------------------------------------- several clots


def merge(networks):
    """One Network of several clots, side by side; no bond joins two of them.

    Beads, bonds and triangles keep their order, clot after clot; indices are shifted.
    The model treats the result like any network whose bonds have snapped into pieces:
    each clot is a fragment anchored to the wall (docs/model.md, 'Clot'), one that loses
    its anchors becomes an embolus.  ``parts`` records the bead offsets of the clots.
    """
    nets = list(networks)
    if not nets:
        raise SceneError("network: merge needs at least one network")
    if len(nets) == 1:
        return nets[0]
    nb = np.cumsum([0] + [n.n_beads for n in nets])
    mb = np.cumsum([0] + [n.n_bonds for n in nets])
    return Network(np.vstack([n.X for n in nets]), np.concatenate([n.kind for n in nets]),
                   np.vstack([n.bonds + o for n, o in zip(nets, nb)]),
                   np.concatenate([n.L0 for n in nets]),
                   np.vstack([n.triangles + o for n, o in zip(nets, nb)]),
                   np.vstack([n.tri_bonds + o for n, o in zip(nets, mb)]),
                   np.concatenate([n.alive for n in nets]), parts=nb)


# ---------------------------------------------------------------- user point clouds


def from_points(X, kind, outline=None, classify=False):
    """A network from user beads: Delaunay of ``X``, kinds as given.

    Parameters
    ----------
    X, kind : (n, 2) array_like, (n,) array_like of int
        Bead positions and kinds (0 interior, 1 boundary, 2 anchor).
    outline : (k, 2) array_like, optional
        Drop triangles whose centroid is outside this polygon (for non-convex clots);
        default: keep the whole convex hull.
    classify : bool
        Replace the given INTERIOR/BOUNDARY kinds by the topology rule (anchors kept).
        Without it, the kinds are taken as given until the first topology update.
    """
    X = np.asarray(X, dtype=np.float64)
    kind = np.asarray(kind)
    if X.ndim != 2 or X.shape[1] != 2 or len(X) < 3 or not np.isfinite(X).all():
        raise SceneError("network: points must be a finite (n >= 3, 2) array")
    if kind.shape != (len(X),) or not np.isin(kind, list(KIND_NAMES)).all():
        raise SceneError(f"network: need one kind per point, each 0, 1 or 2 (n={len(X)})")
    if outline is not None:
        outline = np.asarray(outline, dtype=np.float64)
        if outline.ndim != 2 or outline.shape[1] != 2 or len(outline) < 3:
            raise SceneError("network: outline must be a (k >= 3, 2) array")
    return _triangulate(X, kind.astype(np.int8), outline=outline, classify=classify)


def _point_file(path):
    """``path`` as a string, after checking that it names a readable regular file."""
    path = os.fspath(path)
    if "\0" in path or not os.path.isfile(path):
        raise SceneError(f"network: point file {path!r} does not exist")
    return path


def _first_line(exc):
    """The first line of an exception's message (numpy's and the OS's may run longer)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def count_points(path):
    """Number of rows of a point file, without reading its numbers.

    A ``.npy`` file's header gives its shape (the data is memory-mapped, not read); a
    text file's rows are its lines, less a first line that is not numbers (a header).
    Cheap enough to run before deciding whether the beads fit in memory at all.
    """
    path = _point_file(path)
    if path.endswith(".npy"):
        try:
            data = np.load(path, mmap_mode="r", allow_pickle=False)
        except (ValueError, OSError, EOFError) as exc:
            raise SceneError(f"network: cannot read {path!r} as .npy: "
                             f"{_first_line(exc)}") from None
        return int(data.shape[0]) if getattr(data, "ndim", 0) else 0
    n, last = 0, b"\n"
    try:
        with open(path, "rb") as fh:
            head = fh.readline(4096)
            try:
                [float(w) for w in head.replace(b",", b" ").split()]
            except ValueError:
                n -= 1                     # a header line
            fh.seek(0)
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                n += chunk.count(b"\n")
                last = chunk[-1:]
    except OSError as exc:
        raise SceneError(f"network: cannot read {path!r}: {exc.strerror}") from None
    return n + (last != b"\n")


def load_points(path):
    """Read beads from ``.npy`` or text (``.csv``/``.txt``): rows ``x, y, kind``.

    A ``.npy`` file is read with ``numpy.load(allow_pickle=False)`` and must hold a
    numeric (n, 3) array.  Text files may have one header line; columns are separated by
    commas or whitespace.  Every coordinate must be finite and every kind one of 0
    (interior), 1 (boundary), 2 (anchor); at least 3 beads.  Returns ``X`` (n, 2)
    float64 and ``kind`` (n,) int8, ready for :func:`from_points`.  Whether the beads fit
    the channel is the scene's business (:func:`clot_petsc.checks.validate_points`).
    """
    path = _point_file(path)
    try:
        if path.endswith(".npy"):
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.ndarray):     # an .npz archive named .npy
                raise ValueError("not a single array (an .npz archive?)")
            if data.dtype.kind not in "iuf":
                raise ValueError(f"dtype {data.dtype} is not a number type")
        else:
            with open(path, encoding="utf-8") as fh:
                delim = "," if "," in fh.readline() else None
            with warnings.catch_warnings():   # an empty file: counted below, not warned
                warnings.simplefilter("ignore", UserWarning)
                try:
                    data = np.loadtxt(path, delimiter=delim, ndmin=2, encoding="utf-8")
                except ValueError:             # one header line, e.g. "x,y,kind"
                    data = np.loadtxt(path, delimiter=delim, ndmin=2, skiprows=1,
                                      encoding="utf-8")
    except (ValueError, OSError, IndexError, EOFError) as exc:
        raise SceneError(f"network: cannot read {path!r}: {_first_line(exc)}") from None
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] != 3:
        raise SceneError(f"network: {path!r} must hold rows 'x, y, kind', not an array of "
                         f"shape {data.shape}")
    if len(data) < 3:
        raise SceneError(f"network: {path!r} holds {len(data)} beads; a clot needs at "
                         "least 3")
    if not np.isfinite(data[:, :2]).all():
        row = int(np.flatnonzero(~np.isfinite(data[:, :2]).all(axis=1))[0])
        raise SceneError(f"network: {path!r}: bead {row} has a coordinate that is not a "
                         "finite number")
    if not np.isin(data[:, 2], list(KIND_NAMES)).all():
        raise SceneError(f"network: {path!r}: the kind column must hold the integers 0 "
                         "(interior), 1 (boundary), 2 (anchor)")
    return np.ascontiguousarray(data[:, :2]), data[:, 2].astype(np.int8)
