"""Discrete operators of the MAC scheme, assembled once as PETSc matrices.

Every operator here is built from 1-D three-point operators along x and along y
(a Kronecker sum), with the thesis's ghost-cell closures (thesis section 3.1.2; as
derived here, docs/model.md, 'Closures') applied in 1-D.  Two consumers share that
description:

* :func:`assemble` turns it into a distributed AIJ matrix (the operator of record);
* the fast-transform solver diagonalises the y-part with a sine/cosine transform and
  solves the x-part as tridiagonal systems, exactly, because the same 1-D pieces are used.

Closures (``left``/``right`` of a 1-D operator)
-----------------------------------------------
``'N_cell'``  boundary half a cell beyond the last point, Neumann: ghost = interior.
``'D_cell'``  boundary half a cell beyond, homogeneous Dirichlet: ghost = -interior.
``'D_node'``  boundary one spacing beyond, at a grid node of the field: its (known) value
              is moved to the right-hand side; homogeneous part drops out.
``'N_node'``  the last point lies *on* the boundary, Neumann by central difference:
              ghost beyond it = the point before it (thesis eq. for the outflow u).

The u-operator's outflow row (``N_node``) is not symmetric as derived; it is multiplied by
1/2 (the row weight ``w``), which makes every matrix here symmetric so that CG applies.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

CLOSURES = ("N_cell", "D_cell", "D_node", "N_node")


def lap1d(n, h, left, right):
    """Three-point second derivative with closures, as (lower, diag, upper) arrays.

    ``lower[i]`` multiplies point i-1 in row i (``lower[0]`` unused), ``upper[i]`` point i+1
    (``upper[n-1]`` unused).
    """
    if left not in CLOSURES or right not in CLOSURES:
        raise ValueError(f"closure must be one of {CLOSURES}")
    ih2 = 1.0 / (h * h)
    lower = np.full(n, ih2)
    upper = np.full(n, ih2)
    diag = np.full(n, -2.0 * ih2)
    lower[0] = 0.0
    upper[-1] = 0.0
    for end, closure, nb in ((0, left, upper), (n - 1, right, lower)):
        if closure == "N_cell":
            diag[end] += ih2
        elif closure == "D_cell":
            diag[end] -= ih2
        elif closure == "N_node":
            nb[end] = 2.0 * ih2
    return lower, diag, upper


@dataclass
class Operator2D:
    """``w[i] * (alpha + beta_x Lx + beta_y Ly)`` on the field's unknowns.

    Attributes
    ----------
    n_x, n_y : int
        Unknowns along x and y (``n_y`` may be ny - 1 for v; the remaining dummy row is
        identity ``dummy_diag`` in the assembled matrix).
    """

    nx: int
    ny: int
    hx: float
    hy: float
    xbc: tuple
    ybc: tuple
    alpha: float = 0.0
    beta_x: float = 1.0
    beta_y: float = 1.0
    n_y: int = None
    row_weight: np.ndarray = field(default=None)
    dummy_diag: float = 0.0

    def __post_init__(self):
        if self.n_y is None:
            self.n_y = self.ny
        if self.row_weight is None:
            self.row_weight = np.ones(self.nx)

    def x_part(self):
        return lap1d(self.nx, self.hx, *self.xbc)

    def y_part(self):
        return lap1d(self.n_y, self.hy, *self.ybc)

    def stencil(self, J, I):
        """Five-point coefficients (C, W, E, S, N) at points (J, I), each like J."""
        lx, dx, ux = self.x_part()
        ly, dy, uy = self.y_part()
        w = self.row_weight[I]
        real = J < self.n_y
        Jc = np.minimum(J, self.n_y - 1)
        C = np.where(real, w * (self.alpha + self.beta_x * dx[I] + self.beta_y * dy[Jc]),
                     self.dummy_diag)
        Wc = np.where(real, w * self.beta_x * lx[I], 0.0)
        Ec = np.where(real, w * self.beta_x * ux[I], 0.0)
        Sc = np.where(real, w * self.beta_y * ly[Jc], 0.0)
        Nc = np.where(real, w * self.beta_y * uy[Jc], 0.0)
        return C, Wc, Ec, Sc, Nc


def assemble_stencil(grid, entries):
    """Distributed AIJ matrix from per-point stencil coefficients on the owned rows.

    Parameters
    ----------
    grid : MACGrid
    entries : list of (dj, di, coef)
        ``coef`` has the owned shape; entry (row (j, i), column (j+dj, i+di)) = coef[j, i].
        Zero coefficients are dropped; a non-zero one pointing outside the grid is a bug.
    """
    J, I = grid.owned_indices()
    rows = grid.petsc_index(J, I).ravel()
    cols, vals = [], []
    for dj, di, coef in entries:
        c = grid.petsc_index(J + dj, I + di).ravel()
        v = np.broadcast_to(coef, J.shape).ravel().astype(float)
        if np.any((c < 0) & (v != 0.0)):
            raise AssertionError("stencil reaches outside the grid")
        cols.append(c)
        vals.append(v)
    cols = np.stack(cols, axis=1)
    vals = np.stack(vals, axis=1)
    keep = vals != 0.0
    # keep the diagonal slot even when zero so the matrix has a full diagonal
    keep |= cols == rows[:, None]
    order = np.argsort(np.where(keep, cols, np.iinfo(cols.dtype).max), axis=1, kind="stable")
    cols = np.take_along_axis(cols, order, axis=1)
    vals = np.take_along_axis(vals, order, axis=1)
    keep = np.take_along_axis(keep, order, axis=1)
    indptr = np.concatenate([[0], np.cumsum(keep.sum(axis=1))]).astype(PETSc.IntType)
    n_loc = rows.size
    N = grid.nx * grid.ny
    # rows are owned and contiguous in PETSc order, already sorted by construction
    A = PETSc.Mat().createAIJ(size=((n_loc, N), (n_loc, N)),
                              csr=(indptr, cols[keep].astype(PETSc.IntType), vals[keep]),
                              comm=grid.comm)
    A.assemble()
    return A


def assemble(grid, op: Operator2D):
    """Assemble a five-point :class:`Operator2D` on the grid (with its dummy rows)."""
    J, I = grid.owned_indices()
    C, Wc, Ec, Sc, Nc = op.stencil(J, I)
    return assemble_stencil(grid, [(0, 0, C), (0, -1, Wc), (0, 1, Ec), (-1, 0, Sc), (1, 0, Nc)])


# ----------------------------------------------------------------------- the fields
def u_weight(nx):
    """Row weights of the u operators: 1/2 on the outflow face (symmetrises N_node)."""
    w = np.ones(nx)
    w[-1] = 0.5
    return w


def laplacian_u(grid, alpha=0.0, beta=1.0, weighted=False):
    """``alpha + beta * Lap`` on u with homogeneous closures (inflow value is a BC term)."""
    return Operator2D(grid.nx, grid.ny, grid.hx, grid.hy, ("D_node", "N_node"),
                      ("D_cell", "D_cell"), alpha, beta, beta,
                      row_weight=u_weight(grid.nx) if weighted else None)


def laplacian_v(grid, alpha=0.0, beta=1.0, dummy_diag=0.0):
    """``alpha + beta * Lap`` on v (walls and v = 0 at inflow/outflow); dummy top row."""
    return Operator2D(grid.nx, grid.ny, grid.hx, grid.hy, ("D_cell", "D_cell"),
                      ("D_node", "D_node"), alpha, beta, beta, n_y=grid.ny - 1,
                      dummy_diag=dummy_diag)


def neg_laplacian_p(grid):
    """``-Lap`` on p~: Neumann at inflow and walls, p~ = 0 at the outflow (SPD)."""
    return Operator2D(grid.nx, grid.ny, grid.hx, grid.hy, ("N_cell", "D_cell"),
                      ("N_cell", "N_cell"), 0.0, -1.0, -1.0)


def gradient(grid):
    """(Gx, Gy): p~ at cell centres -> its gradient on u faces and v faces.

    On the outflow face p~ = 0 lies on the face itself, half a cell from the centre:
    (0 - p)/(hx/2).  Walls and inflow carry no gradient (their velocity is prescribed).
    """
    J, I = grid.owned_indices()
    hx, hy, nx, ny = grid.hx, grid.hy, grid.nx, grid.ny
    out = I == nx - 1
    Gx = assemble_stencil(grid, [(0, 0, np.where(out, -2.0 / hx, -1.0 / hx)),
                                 (0, 1, np.where(out, 0.0, 1.0 / hx))])
    top = J == ny - 1
    Gy = assemble_stencil(grid, [(0, 0, np.where(top, 0.0, -1.0 / hy)),
                                 (1, 0, np.where(top, 0.0, 1.0 / hy))])
    return Gx, Gy


def divergence(grid):
    """(Du, Dv): face velocities -> divergence at cell centres (homogeneous part).

    The inflow face's known u enters through :func:`inflow_divergence_weight`; v on the
    walls is zero (the dummy top row of v is never read).
    """
    J, I = grid.owned_indices()
    hx, hy, ny = grid.hx, grid.hy, grid.ny
    Du = assemble_stencil(grid, [(0, 0, 1.0 / hx), (0, -1, np.where(I > 0, -1.0 / hx, 0.0))])
    Dv = assemble_stencil(grid, [(0, 0, np.where(J < ny - 1, 1.0 / hy, 0.0)),
                                 (-1, 0, np.where(J > 0, -1.0 / hy, 0.0))])
    return Du, Dv
