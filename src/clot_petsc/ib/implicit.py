"""Implicit immersed-boundary force with a linear stiffness, solved in marker space.

Why (MODEL.md section 8): with the thesis's parameters the bond dashpot, coupled
explicitly, amplifies itself by a factor of order 100 per step.  Here the markers' force
over the step is taken at the end of the step, linearised,

    F = F0 - dt K U,      U = J u^{n+1}   (marker velocity, interpolated),

with K symmetric positive semi-definite (the network's material stiffness, see
clot_petsc.clot.stiffness).  F0 is spread as an ordinary explicit body force.  The
implicit part acts on the *projected* velocity u_p, because a dashpot applied before
the projection is undone by it (markers pinned in u** are set moving again by the
pressure).  With P the discrete projection and C = dt^2 K / (hx hy)
(``J^T / (hx hy)`` is the spreading operator, the adjoint of ``J``):

    u^{n+1} = u_p - P J^T C U,    (I + N C) U = J u_p,    N = J P J^T.

Then J u^{n+1} = U: the velocity the force used is the velocity the markers get, and
u^{n+1} = (I + P J^T C J P)^{-1} u_p is a contraction -- stable for any eta, dt, grid.
Viscous diffusion within the step is neglected in this correction (it spreads momentum
over sqrt(dt/Re), far below the grid spacing: MODEL.md section 8), an O(dt nu / h^2)
splitting error.  N, the projected overlap of the markers' delta functions, costs one
pressure solve per marker component; it depends only on the marker positions, so it is
rebuilt only when markers have moved by more than ``refresh`` grid cells or the marker
set changed.  Each step costs one extra projection and a small dense solve.

J here is the delta interpolation restricted to faces inside the channel (zero beyond
walls, inflow and outflow) so that it is exactly the adjoint of spreading.  It is built
in global (natural) indexing on every rank from the replicated marker positions; each
rank applies the columns it owns and marker-space vectors are summed over ranks.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from mpi4py import MPI

from ..timing import phases
from .kernels import get_kernel


def delta_matrix(X, grid, field, kernel):
    """Sparse (n, nx*ny) interpolation weights from the field's faces to the markers.

    Parameters
    ----------
    X : (n, 2)
    grid : MACGrid
    field : {'u', 'v'}
    kernel : Kernel or str

    Returns
    -------
    scipy.sparse.csr_matrix
        Column ``j * nx + i`` is face (i, j); faces outside the channel are left out.
    """
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    ox, oy = {"u": (1.0, 0.5), "v": (0.5, 1.0)}[field]
    nyf = grid.ny if field == "u" else grid.ny - 1
    npts = k.npoints
    offs = np.arange(npts)
    sx, sy = X[:, 0] / grid.hx - ox, X[:, 1] / grid.hy - oy
    i0 = np.floor(sx - k.support).astype(np.int64) + 1
    j0 = np.floor(sy - k.support).astype(np.int64) + 1
    I = i0[:, None] + offs[None, :]                     # (n, npts)
    Jj = j0[:, None] + offs[None, :]
    wx = k.phi(sx[:, None] - I)
    wy = k.phi(sy[:, None] - Jj)
    W = wy[:, :, None] * wx[:, None, :]                 # (n, npts_y, npts_x)
    II = np.broadcast_to(I[:, None, :], W.shape)
    JJ = np.broadcast_to(Jj[:, :, None], W.shape)
    rows = np.broadcast_to(np.arange(len(X))[:, None, None], W.shape)
    inside = (II >= 0) & (II < grid.nx) & (JJ >= 0) & (JJ < nyf) & (W != 0.0)
    return sp.csr_matrix((W[inside], (rows[inside], (JJ * grid.nx + II)[inside])),
                         shape=(len(X), grid.nx * grid.ny))


class ImplicitForce:
    """The implicit marker-force correction of the projected velocity.

    Parameters
    ----------
    grid : MACGrid
    kernel : str
        Delta kernel (as in clot_petsc.ib.kernels).
    refresh : float
        Rebuild N when a marker has moved more than this many grid cells since it was
        built.
    """

    def __init__(self, grid, kernel="peskin4", refresh=0.05):
        self.grid, self.kernel = grid, get_kernel(kernel)
        self.refresh = float(refresh)
        self._mpi = grid.comm.tompi4py()
        J, I = grid.owned_indices()
        self._owned_cols = (J * grid.nx + I).ravel()
        self._du, self._dv = grid.create_vec(), grid.create_vec()
        self._N_at = self._K_at = None
        self.n = 0
        self.rebuilds = 0
        #: wall seconds of the correction's projection (a pressure solve: fluid-solver work
        #: that the implicit coupling adds), apart from the marker-space arithmetic
        self.timers = {}
        self._ph = phases(self.timers, "ib projection")

    def _build_J(self, X):
        g = self.grid
        Ju = delta_matrix(X, g, "u", self.kernel)
        Jv = delta_matrix(X, g, "v", self.kernel)
        self.Ju_loc = Ju[:, self._owned_cols].tocsr()
        self.Jv_loc = Jv[:, self._owned_cols].tocsr()
        # the spreading operators, transposed once per rebuild: a transpose made inside
        # every product re-validates a new sparse matrix each step
        self.JuT_loc = self.Ju_loc.T.tocsr()
        self.JvT_loc = self.Jv_loc.T.tocsr()

    def stale(self, X, K=None):
        """Whether N must be rebuilt for markers X (moved too far, or a new set)."""
        g = self.grid
        if self._N_at is None or self._N_at.shape != X.shape:
            return True
        if K is not None and K is not self._K_at:
            return True
        return np.abs(X - self._N_at).max() > self.refresh * min(g.hx, g.hy)

    def prepare(self, X, K, dt, stepper):
        """Set this step's markers X (n, 2) and stiffness K (2n, 2n, bead-major)."""
        g = self.grid
        X = np.ascontiguousarray(X, dtype=float)
        self.n = n = len(X)
        if n == 0:
            return
        if self.stale(X, K):  # also true whenever K is a new matrix
            self.C = (dt * dt / (g.hx * g.hy)) * K
            self._build_J(X)
            self._build_N(stepper)
            self._N_at, self._K_at = X.copy(), K
            self.rebuilds += 1
            # N and K (hence C) are both lagged together, so the whole marker-space map
            # z -> C U = C (I + N C)^{-1} z is one dense matrix per rebuild: one product per
            # step instead of a triangular solve and a product
            self._CA = la.solve((np.eye(2 * n) + self.N @ self.C).T, self.C.T).T

    def _build_N(self, stepper):
        """N = J P J^T, one projection per marker component.

        A loop over marker components, each iteration a full distributed pressure solve:
        the Python overhead is negligible beside the solve.
        """
        n = self.n
        N = np.empty((2 * n, 2 * n))
        e = np.zeros(2 * n)
        for k in range(2 * n):
            e[k] = 1.0
            self._spread_into(e, self._du, self._dv)
            stepper.project_increment(self._du, self._dv, add_pressure=False)
            N[:, k] = self.interpolate(self._du, self._dv)
            e[k] = 0.0
        self.N = 0.5 * (N + N.T)

    def _spread_into(self, G, du, dv):
        g = self.grid
        g.owned_array(du)[...] = (self.JuT_loc @ G[0::2]).reshape(g.owned.shape)
        g.owned_array(dv)[...] = (self.JvT_loc @ G[1::2]).reshape(g.owned.shape)
        g.zero_dummy_v(dv)
        g.modified(du, dv)

    def interpolate(self, u, v):
        """J (u, v): marker-space vector (2n,), bead-major, summed over ranks."""
        g = self.grid
        z = np.empty(2 * self.n)
        z[0::2] = self.Ju_loc @ g.owned_array(u).ravel()
        z[1::2] = self.Jv_loc @ g.owned_array(v).ravel()
        if self._mpi.Get_size() > 1:
            self._mpi.Allreduce(MPI.IN_PLACE, z, op=MPI.SUM)
        return z

    def correct(self, stepper):
        """u^{n+1} = u_p - P J^T C U with (I + N C) U = J u_p, in place.

        N and K are lagged (the markers have moved less than ``refresh`` cells since they
        were built), so the map C (I + N C)^{-1} made in :meth:`prepare` is reused; this
        step's C U is kept as ``self.CU`` (the implicit force is -C U hx hy / dt^2).

        Returns
        -------
        U : (n, 2)
            The marker velocities J u^{n+1} (after the correction, measured).
        """
        if self.n == 0:
            return np.zeros((0, 2))
        u, v = stepper.u, stepper.v
        z = self.interpolate(u, v)
        #: C U of this step, U the end-of-step marker velocity the force assumed
        self.CU = self._CA @ z
        self._spread_into(-self.CU, self._du, self._dv)
        with self._ph["ib projection"]:
            stepper.project_increment(self._du, self._dv)
        u.axpy(1.0, self._du)
        v.axpy(1.0, self._dv)
        return self.interpolate(u, v).reshape(-1, 2)
