"""The clot's immersed-boundary markers: points along its boundary edges, tied to the beads.

Why a set of its own: the boundary beads are the network's nodes, placed at the clot's
own resolution; the fluid needs markers closer than its cell (fluid leaks between
markers more than about one cell apart, and the enclosed fluid's pressure comes from
that leak: docs/model.md, 'Adhesion and the enclosed fluid').  So the markers are
the moving beads themselves plus, on every boundary edge between two moving beads,
m - 1 points at t = k / m (k = 1 .. m - 1) of the way along it, m = ceil(L / s) for an
edge of length L and the spacing s: no two neighbouring markers on an edge are more than
s apart, on every grid, whatever the network's resolution.

The markers follow the beads linearly, X_m = E X_b: a bead's row of E is itself, an edge
point's row is (1 - t, t) on its edge's two beads.  The forces and velocities go through
the lumped form of the edges' linear shape functions, an exactly adjoint pair:

    F_m = W F_b,   U_b = W^T U_m,   W = E D^{-1},   D = diag(1^T E),

so each bead's force is shared among its own marker and the edge points near it in
proportion to their weights (the total force is kept: the columns of W sum to one), and
each bead moves with the weighted mean of those markers' velocities (a uniform flow
moves every bead with it; a linear one is reproduced where the bead's two edges have
their points symmetric about it, to O(edge length x velocity gradient) otherwise).  The
power the markers put into the fluid is the power the beads do: F_m . U_m = F_b . U_b.

An edge from a moving bead to a wall anchor (the clot's foot, where its surface meets the
wall) carries points too: they close the surface down to the wall, which would otherwise
leave a slot between the last moving bead and the wall that the fluid enters once the
grid resolves it.  Such a point follows its moving end only, X_m = (1 - t) X_b + t X_a
with the anchor X_a fixed: E has the moving end's weight in its row and the anchor's share
is a constant offset c, X_m = E X_b + c.  The adjoint pair keeps its form (W = E D^{-1});
the force such a point spreads is the share of its bead's force the fluid takes there.

E is a function of the beads' positions and of which edges exist, nothing else (the
number of points on an edge follows its current length), so a restart rebuilds the same
markers from the same state.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class MarkerLayout:
    """Markers of one topology at one set of bead positions.

    Attributes
    ----------
    E, W : scipy.sparse.csr_matrix (n_markers, n_beads)
        Positions X_m = E X_b + offset; forces F_m = W F_b; velocities U_b = W^T U_m
        (module docstring).  The bead columns are the order of the body's moving beads.
    offset : (n_markers, 2) float or None
        The fixed ends' share of the markers' positions (None: no edge has a fixed end).
    counts : (k,) int
        Points per boundary edge (m).
    spacing : float
        The largest distance between neighbouring markers along an edge.
    edges : (k, 2) int
        The boundary edges, as pairs of rows of the points the layout was made from (the
        moving beads, then the fixed ones).
    """

    def __init__(self, E, W, counts, spacing, edges, offset=None):
        self.E, self.W, self.offset = E, W, offset
        self._WT = sp.csr_matrix(W.T)   # (U_b = W^T U_m: formed once, applied often)
        self.counts, self.spacing, self.edges = counts, spacing, edges
        self.n = E.shape[0]

    def positions(self, Xb):
        """Marker positions (n_markers, 2), C-contiguous, from bead positions Xb."""
        Xm = self.E @ Xb
        if self.offset is not None:
            Xm += self.offset
        return np.ascontiguousarray(Xm)

    def forces(self, Fb):
        """Marker forces (n_markers, 2) of bead forces Fb (n_beads, 2)."""
        return np.ascontiguousarray(self.W @ np.reshape(Fb, (-1, 2)))

    def velocities(self, Um):
        """Bead velocities (n_beads, 2) of marker velocities Um (n_markers, 2)."""
        return np.ascontiguousarray(self._WT @ np.reshape(Um, (-1, 2)))


def points_per_edge(P, edges, spacing):
    """m = ceil(L / spacing) (at least 1) for every edge (pairs of rows of P)."""
    d = P[edges[:, 1]] - P[edges[:, 0]]
    return np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / spacing)).astype(np.int64)


def layout(Xb, edges, spacing, fixed=None):
    """The :class:`MarkerLayout` of beads at Xb (n_beads, 2) with boundary ``edges``.

    Parameters
    ----------
    Xb : (n, 2) array
        Positions of the moving beads (the body's markers() order).
    edges : (k, 2) int array
        Boundary edges as pairs of rows of the points [Xb; fixed]: a row n + a is the
        fixed point ``fixed[a]``.  At most one end of an edge may be fixed.
    spacing : float
        The largest marker spacing along an edge (> 0).
    fixed : (f, 2) array, optional
        Positions of points that do not move (wall anchors), ends of edges only.
    """
    n = len(Xb)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    P = Xb if fixed is None or not len(fixed) else np.vstack([Xb, fixed])
    if len(edges) and (edges >= n).all(axis=1).any():
        raise ValueError("a marker edge has two fixed ends (it carries no moving bead)")
    L = np.hypot(*(P[edges[:, 1]] - P[edges[:, 0]]).T) if len(edges) else np.zeros(0)
    m = points_per_edge(P, edges, spacing)
    # the edge points: for each edge, k = 1 .. m - 1
    per = m - 1
    e_of = np.repeat(np.arange(len(edges)), per)
    first = np.repeat(np.cumsum(per) - per, per)
    k = np.arange(per.sum()) - first + 1
    t = k / m[e_of]
    pts = n + np.repeat(np.arange(len(e_of)), 2)
    ends = np.stack([edges[e_of, 0], edges[e_of, 1]], axis=1).ravel()
    w = np.stack([1.0 - t, t], axis=1).ravel()
    moving = ends < n
    rows = np.concatenate([np.arange(n), pts[moving]])
    cols = np.concatenate([np.arange(n), ends[moving]])
    vals = np.concatenate([np.ones(n), w[moving]])
    n_m = n + len(e_of)
    E = sp.csr_matrix((vals, (rows, cols)), shape=(n_m, n))
    offset = None
    if not moving.all():   # (the fixed ends' shares: constant positions)
        offset = np.zeros((n_m, 2))
        np.add.at(offset, pts[~moving], w[~moving, None] * P[ends[~moving]])
    D = np.asarray(E.sum(axis=0)).ravel()
    W = sp.csr_matrix(E @ sp.diags(1.0 / D))
    gap = float((L / m).max()) if len(L) else 0.0
    return MarkerLayout(E, W, m, gap, edges, offset)
