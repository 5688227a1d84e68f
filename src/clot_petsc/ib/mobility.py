"""The markers' projected mobility N = J P J^T from the lattice Green's function of a box.

The implicit coupling's dense marker solve needs N = J P J^T (:mod:`.implicit`): P the
discrete projection onto divergence-free velocity, J the interpolation at the markers
(J^T / (hx hy) their spreading).  Measured column by column, N costs one projection (a
pressure solve on the whole grid) per marker component: 2 n solves, which is what made
the dense mode prohibitive for large clots on fine grids.  Here N is computed without a
single pressure solve, from the structure of P.

Why this is exact
-----------------
On the MAC grid the projection of a periodic field is diagonal in Fourier space: with
g_x = (e^{i k_x} - 1) / hx and g_y = (e^{i k_y} - 1) / hy the symbols of the face
gradients (the divergence is -G^*), P has the symbol

    P_ab(k) = delta_ab - g_a conj(g_b) / (|g_x|^2 + |g_y|^2),     a, b in {u, v},

so its lattice kernel P_ab(di, dj) -- the response at face (i, j) of family a to a unit
impulse at face (i - di, j - dj) of family b -- is one inverse FFT per family pair.  Each
end of the channel is a mirror for the projection.  Across a no-flux end (the no-slip
walls, where the projection's v vanishes, and the inflow face, where u does) the
pressure is even, the normal velocity odd and the tangential even; across the outflow
face, where p = 0, the pressure is odd, the normal velocity even and the tangential odd.
So the channel is one cell of a periodic grid of twice its height and twice its length
(four times where its two x ends differ in kind, as the inflow and the outflow do), and
its projection is the periodic one applied to a force and its mirror images:

    P_box(f, f') = sum over images m of s_m P(f - m(f')),   s_m = +/-1 by family and end.

With the whole channel as the box this is the solver's P itself (to round-off:
tests/test_mobility.py compares it with N measured by projections).  The projection's
influence decays like exp(-pi x / ly) along a channel, so where the markers stay more
than a channel height from an end the box is closed that far beyond them instead, by a
fictitious end of the other end's kind (N changes by less than 1e-5 of its norm,
docs/benchmarks/mobility.md): a long channel keeps small tables, and a box with ends of
one kind twice, not four times, its length.

Cost: the tables are three FFTs of the periodic cell; N is then read off them over the
union S of the markers' stencils, N_ab = J_a P_box,ab[S, S] J_b^T, which costs |S|^2
look-ups per family pair and image (the kernel ``clot_petsc._mobility.box_block``, in
blocks of target faces), then the sparse products with J.  Markers denser than the grid
share faces, so |S| grows with the length of the clot's outline in cells, not with the
number of markers.
"""
from __future__ import annotations

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sp
from mpi4py import MPI

from .. import _mobility

#: a fictitious end of the box lies one channel height and this many cells beyond the
#: markers' faces (the delta kernels' widest support is three cells)
MARGIN = 8
#: look-ups per block when N is read off the tables (bounds the memory of a build)
BLOCK = 2 ** 22
#: tables of this many box periods are kept (a box of one period each for groups of
#: markers at the inflow, along the channel and at the outflow, and one to spare)
KEEP_TABLES = 4
#: an end of the box: no flux (the pressure even across it: a wall, the inflow face)
#: or p = 0 on it (odd: the outflow face); the signs (u, v) of a source's mirror image
NEUMANN, DIRICHLET = (-1.0, 1.0), (1.0, -1.0)


def box_ends(nx, ny, lo, hi):
    """The box's ends ((x, kind), (x, kind)) in cells for markers whose faces span the
    cells [lo, hi]: the channel's own inflow (no flux) and outflow (p = 0) where the
    markers come within one channel height of them, else a fictitious end that far
    beyond the markers, of the other end's kind (so that the period stays twice the
    box)."""
    reach = ny + MARGIN
    left = (0, NEUMANN) if lo <= reach else None
    right = (nx, DIRICHLET) if hi >= nx - reach else None
    if left is None:
        left = (lo - reach, DIRICHLET if right is not None else NEUMANN)
    if right is None:
        right = (hi + 1 + reach, left[1])
    return left, right


def projection_tables(mx, my, hx, hy):
    """The lattice kernels P_uu, P_uv, P_vv of the periodic (mx, my) grid, each (my, mx),
    indexed [dj % my, di % mx] (P_vu(d) = P_uv(-d) by symmetry)."""
    kx = 2.0 * np.pi * np.fft.fftfreq(mx)
    ky = 2.0 * np.pi * np.fft.fftfreq(my)
    gx = ((np.exp(1j * kx) - 1.0) / hx)[None, :]
    gy = ((np.exp(1j * ky) - 1.0) / hy)[:, None]
    den = np.abs(gx) ** 2 + np.abs(gy) ** 2
    den[0, 0] = 1.0          # (the mean: P is the identity there)
    out = {}
    for name, sym in (("uu", 1.0 - np.abs(gx) ** 2 / den),
                      ("uv", -gx * np.conj(gy) / den),
                      ("vv", 1.0 - np.abs(gy) ** 2 / den)):
        sym = np.broadcast_to(sym, (my, mx)).copy()
        sym[0, 0] = 1.0 if name != "uv" else 0.0
        out[name] = np.ascontiguousarray(sfft.ifft2(sym).real)
    return out


class BoxMobility:
    """N = J P_box J^T of markers in a channel of nx x ny cells (module docstring).

    Parameters
    ----------
    nx, ny : int
        The grid's cells.
    hx, hy : float
        Its cell sizes.
    ends : ((x, kind), (x, kind)), optional
        The box's ends in x, in cells, each ``NEUMANN`` or ``DIRICHLET`` (default:
        :func:`box_ends` at the markers of each :meth:`matrix`).  The tables of the last
        few periods are kept (a clot that stays where it is, several clots' boxes).
    """

    def __init__(self, nx, ny, hx, hy, ends=None):
        self.nx, self.ny, self.hx, self.hy = int(nx), int(ny), float(hx), float(hy)
        self.ends = ends
        self._tables = {}

    def _tables_for(self, mx):
        """The tables of the period mx, kept for the last ``KEEP_TABLES`` periods asked
        (the boxes of several groups of markers along a channel, each its own)."""
        if mx not in self._tables:
            if len(self._tables) >= KEEP_TABLES:
                del self._tables[next(iter(self._tables))]
            self._tables[mx] = projection_tables(mx, 2 * self.ny, self.hx, self.hy)
        return self._tables[mx]

    def _families(self, Ju, Jv):
        """Per family (u, v): the union of the markers' stencil faces (their columns,
        rows) and J restricted to them; and the box's period and ends for them."""
        Ju, Jv = sp.csr_matrix(Ju), sp.csr_matrix(Jv)
        fam = []
        for J in (Ju, Jv):
            faces = np.unique(J.indices)
            fam.append(((faces % self.nx).astype(np.int64),
                        (faces // self.nx).astype(np.int64), sp.csr_matrix(J[:, faces])))
        cols = np.concatenate([f[0] for f in fam])
        lo, hi = (int(cols.min()), int(cols.max())) if len(cols) else (0, 0)
        ends = self.ends or box_ends(self.nx, self.ny, lo, hi)
        (xl, kl), (xr, kr) = ends
        mx = 2 * (xr - xl) * (1 if kl == kr else 2)
        return fam, ends, self._tables_for(mx)

    @staticmethod
    def _blocks(fam, ends, T, comm):
        """The blocks of P_box between the families' faces this rank reads, as
        (a, b, rows, Pt): Pt = P_box[S_a[rows], S_b]^T (source-major), for the family
        pairs a <= b; of a diagonal block (symmetric) only the upper triangle, the
        diagonal halved (P_aa = X + X^T).  The blocks of target faces are dealt round
        the ranks of ``comm`` (None: all here)."""
        (xl, kl), (xr, kr) = ends

        def mirror(i, x, fam):
            # face index of the mirror image about the line x (cells): u faces lie at
            # x = i + 1, v faces at i + 1/2
            return 2 * x - i - (2 if fam == 0 else 1)
        rank, size = (0, 1) if comm is None else (comm.Get_rank(), comm.Get_size())
        job = 0
        for a in range(2):
            ia, ja, _ = fam[a]
            for b in range(a, 2):
                ib, jb, _ = fam[b]
                # the source faces' images: about the box's ends in x (the second
                # end's mirror of the first's where the ends differ in kind: the
                # period is then four box lengths), and about the bottom wall in y
                # (u at y = j + 1/2, even; v at j + 1, odd: the top wall comes with the
                # period 2 ny)
                images = [(ib, 1.0), (mirror(ib, xl, b), kl[b])]
                if kl != kr:
                    images += [(mirror(ib, xr, b), kr[b]),
                               (mirror(mirror(ib, xl, b), xr, b), kl[b] * kr[b])]
                # (a u face on the outflow line is its own mirror: counted once)
                si = np.array([ii for ii, _ in images], dtype=np.int64)
                sg = np.array([np.where(ii == ib, 0.0, sign) if k else
                               np.full(len(ib), sign)
                               for k, (ii, sign) in enumerate(images)])
                jm, sy = ((-1 - jb, 1.0) if b == 0 else (-2 - jb, -1.0))
                tab = T[("uu", "uv", "vv")[a + b]]
                step = max(1, BLOCK // max(len(ib), 1))
                for lo_ in range(0, len(ia), step):
                    job += 1
                    if (job - 1) % size != rank:
                        continue
                    rows = slice(lo_, lo_ + step)
                    Pt = np.empty((len(ib), len(ia[rows])))
                    _mobility.box_block(tab, ia[rows], ja[rows], si, sg, jb, jm, sy, Pt,
                                        lo_ if a == b else -1)
                    yield a, b, rows, Pt

    @staticmethod
    def _summed(A, comm):
        """The sum over the ranks of ``comm`` of each rank's part A, on every rank (the
        same bits on every rank: reduced onto one and broadcast, since an allreduce's
        rank-dependent order of sums may differ in the last bit)."""
        if comm is None or comm.Get_size() == 1:
            return A
        total = np.empty_like(A) if comm.Get_rank() == 0 else None
        comm.Reduce(A, total, op=MPI.SUM, root=0)
        A = total if comm.Get_rank() == 0 else A
        comm.Bcast(A, root=0)
        return A

    def matrix(self, Ju, Jv, comm=None):
        """The dense, symmetric N (2 n, 2 n), bead-major ((x, y) of marker 0, then 1,
        ...), of the markers whose rows of J over all faces are ``Ju``, ``Jv`` (scipy
        sparse (n, nx ny), column j nx + i for face (i, j) of the grid's MAC layout).

        ``comm`` (an mpi4py communicator whose ranks all call this with the same J)
        shares the work: each rank reads its share of the blocks of target faces, and
        the sum of the parts is reduced and broadcast (the same N, bit for bit, on every
        rank; to round-off the N of one rank)."""
        fam, ends, T = self._families(Ju, Jv)
        n = fam[0][2].shape[0]
        # N_ab = J_a P J_b^T = J_a (J_b P^T)^T, P^T made in blocks of target faces
        # (source-major: J_b multiplies it as it comes); N_aa = X + X^T
        JPt = {(a, b): np.zeros((n, len(fam[a][0]))) for a in range(2) for b in range(a, 2)}
        for a, b, rows, Pt in self._blocks(fam, ends, T, comm):
            JPt[a, b][:, rows] = fam[b][2] @ Pt
        N = np.zeros((2 * n, 2 * n))
        for (a, b), X in JPt.items():
            blk = fam[a][2] @ np.ascontiguousarray(X.T)
            if a == b:
                blk = blk + blk.T
            N[a::2, b::2] = blk
            if a != b:
                N[b::2, a::2] = blk.T
        N = self._summed(N, comm)
        return 0.5 * (N + N.T)

    def faces(self, Ju, Jv, comm=None):
        """N in the markers' faces: the :class:`FaceMobility` J_S P_S J_S^T of the
        markers whose J over all faces is ``Ju``, ``Jv`` (as in :meth:`matrix`), S the
        union of their stencil faces -- exactly the N of :meth:`matrix` (to round-off),
        with |S|^2 numbers instead of (2 n)^2, fewer where markers lie closer than the
        grid's faces.  ``comm``: as in :meth:`matrix`."""
        fam, ends, T = self._families(Ju, Jv)
        n = fam[0][2].shape[0]
        mu, mv = len(fam[0][0]), len(fam[1][0])
        P = np.zeros((mu + mv, mu + mv))
        at = (0, mu)
        for a, b, rows, Pt in self._blocks(fam, ends, T, comm):
            r = slice(at[a] + rows.start, at[a] + rows.start + Pt.shape[1])
            P[at[b]:at[b] + Pt.shape[0], r] = Pt      # (P_ba, or the upper half of P_aa)
        P = self._summed(P, comm)
        # the diagonal blocks from their halves, the u-v block from the v-u one
        for m in (slice(0, mu), slice(mu, mu + mv)):
            P[m, m] += P[m, m].T.copy()
        P[:mu, mu:] = P[mu:, :mu].T
        # J_S: the x components of the markers read the u faces, the y components the v
        # faces (bead-major rows)
        Ju_S, Jv_S = fam[0][2].tocoo(), fam[1][2].tocoo()
        JS = sp.csr_matrix((np.concatenate([Ju_S.data, Jv_S.data]),
                            (np.concatenate([2 * Ju_S.row, 2 * Jv_S.row + 1]),
                             np.concatenate([Ju_S.col, mu + Jv_S.col]))),
                           shape=(2 * n, mu + mv))
        return FaceMobility(JS, 0.5 * (P + P.T))


class FaceMobility:
    """A marker mobility kept in the markers' faces: N = J_S P_S J_S^T.

    Parameters
    ----------
    JS : scipy.sparse (2 n, m)
        The markers' interpolation from the m faces S of their stencils (bead-major
        rows: x components on the u faces, y components on the v faces).
    PS : (m, m) float64
        The projection between those faces (symmetric).
    """

    def __init__(self, JS, PS):
        self.JS, self.PS = sp.csr_matrix(JS), np.ascontiguousarray(PS)
        self.shape = (self.JS.shape[0],) * 2

    def __matmul__(self, w):
        """N w (w (2 n,) or (2 n, k))."""
        return self.JS @ (self.PS @ (self.JS.T @ w))

    def toarray(self):
        """N as a dense (2 n, 2 n) array."""
        N = np.asarray(self.JS @ (self.JS @ self.PS).T)
        return 0.5 * (N + N.T)

    def state(self, prefix):
        """{prefix + name: array} that :meth:`from_state` makes it again from."""
        J = self.JS
        return {prefix + "PS": self.PS, prefix + "JS_data": J.data,
                prefix + "JS_indices": J.indices, prefix + "JS_indptr": J.indptr,
                prefix + "JS_shape": np.array(J.shape, dtype=np.int64)}

    @classmethod
    def from_state(cls, st, prefix):
        J = sp.csr_matrix((np.array(st[prefix + "JS_data"]),
                           np.array(st[prefix + "JS_indices"]),
                           np.array(st[prefix + "JS_indptr"])),
                          shape=tuple(int(k) for k in st[prefix + "JS_shape"]))
        return cls(J, np.array(st[prefix + "PS"], dtype=float))
