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
solve: O(nx ny log ny), about 20x cheaper than CG + BoomerAMG (PETSC-NOTES.md).

Parallel: the grid must be split along x only (the default).  Each rank transforms its
full columns, an all-to-all transposes so that each rank holds whole x-lines of a subset
of modes, the tridiagonal solves run locally, and a second all-to-all transposes back.
"""
from __future__ import annotations

import numpy as np
import scipy.fft as sfft

from .._tridiag import factor, solve as tri_solve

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


class FastTransformPC:
    """PETSc ``PCPYTHON`` context that applies the exact inverse of an :class:`Operator2D`.

    Parameters
    ----------
    grid : MACGrid
    op : Operator2D
        The operator the KSP's matrix was assembled from (same closures, weights, dummy).
    """

    def __init__(self, grid, op):
        why = supports(grid, op)
        if why:
            raise ValueError(why)
        # keep no PETSc object here: a PCPYTHON context that holds one is released after
        # PETSc has finalised at exit, which crashes; plain shapes and arrays are safe
        self._owned_shape, self._ny_total = grid.owned.shape, grid.ny
        self.op = op
        self._fwd, self._inv, shift = _TRANSFORMS[tuple(op.ybc)]
        ny, hy = op.n_y, op.hy
        kk = np.arange(ny) + shift
        denom = 2 * ny if shift == 0 or op.ybc[0] == "D_cell" else 2 * (ny + 1)
        lam = -4.0 * np.sin(np.pi * kk / denom) ** 2 / hy ** 2
        # this rank's share of the modes for the x-solves
        comm = grid.comm.tompi4py()
        self._mpi = comm if comm.Get_size() > 1 else None
        P, r = comm.Get_size(), comm.Get_rank()
        counts = [ny // P + (1 if q < ny % P else 0) for q in range(P)]
        self._kstart = np.concatenate([[0], np.cumsum(counts)]).astype(int)
        k0, k1 = self._kstart[r], self._kstart[r + 1]
        self._xr = grid.comm.tompi4py().allgather((grid.owned.xs, grid.owned.xe))
        lx_, dx_, ux_ = op.x_part()
        w = op.row_weight
        m = k1 - k0
        lower = np.ascontiguousarray(np.broadcast_to(w * op.beta_x * lx_, (m, op.nx)))
        upper = np.ascontiguousarray(np.broadcast_to(w * op.beta_x * ux_, (m, op.nx)))
        diag = np.ascontiguousarray(
            w[None, :] * (op.alpha + op.beta_x * dx_[None, :] + op.beta_y * lam[k0:k1, None]))
        factor(lower, diag, upper)
        self._lower, self._ipiv, self._cp = lower, diag, upper
        self._nmodes = m

    # PETSc PCPYTHON protocol -------------------------------------------------------
    def setUp(self, pc):
        pass

    def apply(self, pc, x, y):
        op = self.op
        b = x.getArray(readonly=True).reshape(self._owned_shape)
        out = y.getArray().reshape(self._owned_shape)
        ny = op.n_y
        bhat = np.ascontiguousarray(self._fwd(b[:ny]))
        lines = self._to_lines(bhat)
        tri_solve(self._lower, self._ipiv, self._cp, lines)
        out[:ny] = self._inv(self._from_lines(lines, bhat.shape))
        if ny < self._ny_total:  # dummy rows: identity scaled by the dummy diagonal
            out[ny:] = b[ny:] / op.dummy_diag if op.dummy_diag else 0.0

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
