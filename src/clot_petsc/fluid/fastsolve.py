"""Exact fast-transform solver for the scheme's operators, as a PETSc Python PC.

On a uniform grid each operator of :mod:`.operators` is ``W (alpha + bx Lx + by Ly)`` with
``Ly`` a 1-D three-point operator whose closures make it diagonal in a sine or cosine
basis (orthonormal scipy.fft transforms):

=============  ====================  ===================  ==========================
field          y closures            transform (fwd/inv)  eigenvalue index
=============  ====================  ===================  ==========================
p (cell)       Neumann / Neumann     DCT-II / DCT-III     k = 0 .. ny-1
u (cell)       Dirichlet / Dirichlet DST-II / DST-III     k + 1
v (node)       Dirichlet / Dirichlet DST-I / DST-I        k + 1, ny - 1 unknowns
=============  ====================  ===================  ==========================

``lambda_k = -4 sin^2(pi k' / (2 ny)) / hy^2``.  After the y-transform every mode k is a
tridiagonal system in x, factored once and solved by the Cython Thomas kernel.  Cost per
solve: O(nx ny log ny), far cheaper than CG + BoomerAMG (docs/benchmarks/solvers.md).

Parallel: the grid must be split along x only (the default), so that every rank holds
full columns and transforms them locally.  The tridiagonal systems in x then span the
ranks; two ways to solve them (``parallel``):

``'partition'`` (the default up to ``PARTITION_MAX_RANKS`` ranks).  The partition
(spike) method, transpose-free: rank r solves its own block A_r of every mode's system,
y = A_r^{-1} b_r, and its solution is x_r = y - v x_{left} - w x_{right}, where the spikes
v = A_r^{-1} (l e_1), w = A_r^{-1} (u e_m) carry the couplings l, u to the neighbouring
ranks' unknowns x_left (the left rank's last) and x_right (the right rank's first).  The
first and last unknown of every rank obey a reduced system of 2P unknowns per mode whose
right-hand side is the y's ends.  The operators never change, so the spikes and the rows
of the reduced system's inverse that a rank needs are computed once.  Per solve: the
local Thomas sweeps, one ``Allgather`` of 2 numbers per mode and rank, a (2, 2P) product
per mode and one fused correction pass.  It is exact (a direct solve; it differs from the
serial one by round-off only).
``'transpose'``: an all-to-all transposes so that each rank holds whole x-lines of a
subset of modes, the solves run locally, and a second all-to-all transposes back.  It
moves the whole field twice per solve (two ``Alltoallv`` and their packing), where the
partition method moves 2 numbers per mode and rank; hence the partition default.  Kept
for rank counts beyond ``PARTITION_MAX_RANKS``: the partition set-up forms the dense
(2P, 2P) reduced system of every mode (26 MB at 32 ranks and ny = 800) and its
per-solve gather grows as P ny.
"""
from __future__ import annotations

import numpy as np
import scipy.fft as sfft

from .._tridiag import factor, solve as tri_solve, spike_correct

#: the partition solve is used up to this many ranks (module docstring)
PARTITION_MAX_RANKS = 32
PARALLEL = ("auto", "partition", "transpose")

_TRANSFORMS = {
    ("N_cell", "N_cell"): (lambda a: sfft.dct(a, 2, axis=0, norm="ortho"),
                           lambda a: sfft.idct(a, 2, axis=0, norm="ortho"), 0),
    ("D_cell", "D_cell"): (lambda a: sfft.dst(a, 2, axis=0, norm="ortho"),
                           lambda a: sfft.idst(a, 2, axis=0, norm="ortho"), 1),
    ("D_node", "D_node"): (lambda a: sfft.dst(a, 1, axis=0, norm="ortho"),
                           lambda a: sfft.idst(a, 1, axis=0, norm="ortho"), 1),
}


def supports(grid, op):
    """Why the fast solver cannot handle (grid, op), or None if it can."""
    if tuple(op.ybc) not in _TRANSFORMS:
        return f"y closures {op.ybc} have no fast transform"
    if grid.proc_sizes[1] != 1:
        return "the fast-transform solver needs the grid split along x only (proc_sizes (P, 1))"
    return None


def _x_systems(op, lam, cols):
    """(lower, diag, upper), each (len(lam), len(cols)) and C-contiguous: the x-direction
    tridiagonal systems of the y-modes with eigenvalues ``lam``, rows ``cols`` of x."""
    lx_, dx_, ux_ = op.x_part()
    w = op.row_weight
    shape = (len(lam), cols.stop - cols.start)
    lower = np.array(np.broadcast_to((w * op.beta_x * lx_)[cols], shape), order="C")
    upper = np.array(np.broadcast_to((w * op.beta_x * ux_)[cols], shape), order="C")
    diag = np.ascontiguousarray((w * (op.alpha + op.beta_x * dx_))[None, cols]
                                + (w * op.beta_y)[None, cols] * lam[:, None])
    return lower, diag, upper


class FastTransformPC:
    """PETSc ``PCPYTHON`` context that applies the exact inverse of an :class:`Operator2D`.

    Parameters
    ----------
    grid : MACGrid
    op : Operator2D
        The operator the KSP's matrix was assembled from (same closures, weights, dummy).
    """

    def __init__(self, grid, op, parallel="auto"):
        why = supports(grid, op)
        if why:
            raise ValueError(why)
        if parallel not in PARALLEL:
            raise ValueError(f"fast solver: parallel must be one of {PARALLEL}, not "
                             f"{parallel!r}")
        # keep no PETSc object here: a PCPYTHON context that holds one is released after
        # PETSc has finalised at exit, which crashes; plain shapes and arrays are safe
        self._owned_shape, self._ny_total = grid.owned.shape, grid.ny
        self.op = op
        self._fwd, self._inv, shift = _TRANSFORMS[tuple(op.ybc)]
        ny, hy = op.n_y, op.hy
        kk = np.arange(ny) + shift
        denom = 2 * ny if shift == 0 or op.ybc[0] == "D_cell" else 2 * (ny + 1)
        lam = -4.0 * np.sin(np.pi * kk / denom) ** 2 / hy ** 2
        comm = grid.comm.tompi4py()
        self._mpi = comm if comm.Get_size() > 1 else None
        P, r = comm.Get_size(), comm.Get_rank()
        if parallel == "auto":
            # (every rank has at least 3 columns -- MACGrid's rule -- so each block has a
            # distinct first and last unknown, as the reduced system needs)
            parallel = "partition" if P <= PARTITION_MAX_RANKS else "transpose"
        #: how the x-systems are solved across ranks ('serial' on one rank)
        self.parallel = "serial" if P == 1 else parallel
        if self.parallel == "partition":
            self._setup_partition(grid, op, lam, comm)
            return
        # this rank's share of the modes for the x-solves
        counts = [ny // P + (1 if q < ny % P else 0) for q in range(P)]
        self._kstart = np.concatenate([[0], np.cumsum(counts)]).astype(int)
        k0, k1 = self._kstart[r], self._kstart[r + 1]
        self._xr = grid.comm.tompi4py().allgather((grid.owned.xs, grid.owned.xe))
        lower, diag, upper = _x_systems(op, lam[k0:k1], slice(0, op.nx))
        factor(lower, diag, upper)
        self._lower, self._ipiv, self._cp = lower, diag, upper
        self._nmodes = k1 - k0

    # PETSc PCPYTHON protocol -------------------------------------------------------
    def setUp(self, pc):
        pass

    def apply(self, pc, x, y):
        op = self.op
        b = x.getArray(readonly=True).reshape(self._owned_shape)
        out = y.getArray().reshape(self._owned_shape)
        ny = op.n_y
        bhat = np.ascontiguousarray(self._fwd(b[:ny]))
        if self.parallel == "partition":
            out[:ny] = self._inv(self._partition_solve(bhat))
        else:
            lines = self._to_lines(bhat)
            tri_solve(self._lower, self._ipiv, self._cp, lines)
            out[:ny] = self._inv(self._from_lines(lines, bhat.shape))
        if ny < self._ny_total:  # dummy rows: identity scaled by the dummy diagonal
            out[ny:] = b[ny:] / op.dummy_diag if op.dummy_diag else 0.0

    # partition (spike) solve ----------------------------------------------------------
    def _setup_partition(self, grid, op, lam, comm):
        """Factor this rank's blocks, compute the spikes and the reduced system's rows."""
        P, r = comm.Get_size(), comm.Get_rank()
        xs, xe = grid.owned.xs, grid.owned.xe
        ny = op.n_y
        lower, diag, upper = _x_systems(op, lam, slice(xs, xe))
        # the couplings to the neighbours' unknowns: the block's first row's sub-diagonal
        # and its last row's super-diagonal (the Thomas sweeps never read these two)
        has_left, has_right = r > 0, r < P - 1
        cl, cu = lower[:, 0].copy(), upper[:, -1].copy()
        factor(lower, diag, upper)
        self._lower, self._ipiv, self._cp = lower, diag, upper
        m = xe - xs
        # (a missing neighbour's spike stays zero, so the correction needs no special case)
        v = np.zeros((ny, m))
        wsp = np.zeros((ny, m))
        if has_left:
            v[:, 0] = cl
            tri_solve(lower, diag, upper, v)
        if has_right:
            wsp[:, -1] = cu
            tri_solve(lower, diag, upper, wsp)
        self._v, self._w = v, wsp
        # reduced system per mode in z = (a_0, b_0, ..., a_{P-1}, b_{P-1}), a_q / b_q the
        # first / last unknown of rank q:  a_q + v_q[0] b_{q-1} + w_q[0] a_{q+1} = y_q[0],
        # b_q + v_q[-1] b_{q-1} + w_q[-1] a_{q+1} = y_q[-1]
        ends = np.stack([v[:, 0], v[:, -1], wsp[:, 0], wsp[:, -1]])      # (4, ny)
        allends = np.empty((P, 4, ny))
        comm.Allgather(np.ascontiguousarray(ends), allends)
        M = np.zeros((ny, 2 * P, 2 * P))
        for q in range(P):
            a, b = 2 * q, 2 * q + 1
            M[:, a, a] = M[:, b, b] = 1.0
            if q > 0:
                M[:, a, 2 * q - 1] = allends[q, 0]
                M[:, b, 2 * q - 1] = allends[q, 1]
            if q < P - 1:
                M[:, a, 2 * q + 2] = allends[q, 2]
                M[:, b, 2 * q + 2] = allends[q, 3]
        # this rank needs the left rank's last unknown and the right rank's first only:
        # two rows of M^-1 per mode, i.e. M^T Y = (e_left, e_right)
        need = [2 * r - 1 if has_left else 0, 2 * r + 2 if has_right else 0]
        E = np.zeros((ny, 2 * P, 2))
        E[:, need[0], 0] = E[:, need[1], 1] = 1.0
        Y = np.linalg.solve(M.transpose(0, 2, 1), E)                      # (ny, 2P, 2)
        self._rows = np.ascontiguousarray(Y.transpose(0, 2, 1))          # (ny, 2, 2P)
        self._ends_recv = np.empty((P, ny, 2))
        self._P = P

    def _partition_solve(self, bhat):
        """Solve every mode's x-system for this rank's columns ``bhat`` (ny, xm), in place."""
        tri_solve(self._lower, self._ipiv, self._cp, bhat)
        ends = np.ascontiguousarray(bhat[:, ::bhat.shape[1] - 1])      # (ny, 2): y[0], y[-1]
        self._mpi.Allgather(ends, self._ends_recv)
        g = self._ends_recv.transpose(1, 0, 2).reshape(bhat.shape[0], 2 * self._P)
        lr = np.einsum("kij,kj->ik", self._rows, g)                      # (2, ny)
        spike_correct(bhat, self._v, lr[0], self._w, lr[1])
        return bhat

    # transposes ---------------------------------------------------------------------
    def _to_lines(self, bhat):
        """(ny, xm) columns on every rank -> (modes of this rank, nx) full x-lines."""
        comm = self._mpi
        if comm is None:
            return bhat
        ks = self._kstart
        # rank q gets modes ks[q]:ks[q+1], consecutive rows of bhat: no packing needed
        send = bhat.ravel()
        scounts = [(ks[q + 1] - ks[q]) * bhat.shape[1] for q in range(comm.Get_size())]
        rcounts = [self._nmodes * (xe - xs) for xs, xe in self._xr]
        recv = np.empty(sum(rcounts))
        comm.Alltoallv([send, scounts], [recv, rcounts])
        lines = np.empty((self._nmodes, self.op.nx))
        off = 0
        for (xs, xe), c in zip(self._xr, rcounts):
            lines[:, xs:xe] = recv[off:off + c].reshape(self._nmodes, xe - xs)
            off += c
        return lines

    def _from_lines(self, lines, shape):
        comm = self._mpi
        if comm is None:
            return lines
        ks = self._kstart
        send = np.concatenate([lines[:, xs:xe].ravel() for xs, xe in self._xr])
        scounts = [self._nmodes * (xe - xs) for xs, xe in self._xr]
        rcounts = [(ks[q + 1] - ks[q]) * shape[1] for q in range(comm.Get_size())]
        recv = np.empty(sum(rcounts))
        comm.Alltoallv([send, scounts], [recv, rcounts])
        return recv.reshape(shape)
