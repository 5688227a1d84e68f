"""MAC staggered layout of the channel on one PETSc DMDA.

Conventions (used by every module and kernel of clot_petsc)
-----------------------------------------------------------
The channel [0, lx] x [0, ly] has nx x ny cells, hx = lx/nx, hy = ly/ny.  All three
fields live on *one* cell-indexed DMDA of nx x ny points, so their parallel layouts are
identical by construction (no alignment of three DMDAs to keep in step):

* ``p[j, i]``  cell centre        (x, y) = ((i + 1/2) hx, (j + 1/2) hy)
* ``u[j, i]``  right face of cell (x, y) = ((i + 1) hx,   (j + 1/2) hy);  i = nx-1 is the
  outflow face; the inflow face x = 0 carries a prescribed value and is not an unknown.
* ``v[j, i]``  top face of cell   (x, y) = ((i + 1/2) hx, (j + 1) hy);  j = ny-1 is the upper
  wall, where v = 0: that row is kept as a *dummy* unknown (identity row, value 0) so that
  v shares the layout of p and u.  The thesis's Table 3.I counts nx (ny - 1) v unknowns;
  we carry nx more, which costs nothing measurable and keeps every index map trivial.

Arrays are indexed ``[j, i]`` (y first), which is PETSc's memory order (x fastest), so a
local PETSc array is a zero-copy ``reshape``.  The DMDA is ``GHOSTED`` with a stencil
width of 3: advection needs 1, the widest delta kernel (6-point) needs 3.  Ghost points
outside the physical domain are filled by the boundary conditions (see ``fluid``).

By default the processes are laid out along x only, ``proc_sizes = (P, 1)``: channels are
long, and full columns on every rank let the fast-transform solver transform in y locally.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

STENCIL_WIDTH = 3


@dataclass(frozen=True)
class Extent:
    """Index range [start, stop) of the points a rank owns (or sees, with ghosts)."""

    xs: int
    xe: int
    ys: int
    ye: int

    @property
    def shape(self):
        return (self.ye - self.ys, self.xe - self.xs)


class MACGrid:
    """Channel geometry and its distribution over MPI ranks.

    Parameters
    ----------
    lx, ly : float
        Channel length and height (dimensionless).
    nx, ny : int
        Number of cells in x and y.
    comm : PETSc.Comm or mpi4py communicator, optional
        Communicator (default ``PETSc.COMM_WORLD``).
    proc_sizes : tuple of int, optional
        Process grid (Px, Py); default (size, 1).
    """

    def __init__(self, lx, ly, nx, ny, comm=None, proc_sizes=None):
        self.lx, self.ly = float(lx), float(ly)
        self.nx, self.ny = int(nx), int(ny)
        self.hx, self.hy = self.lx / self.nx, self.ly / self.ny
        comm = PETSc.COMM_WORLD if comm is None else comm
        if not isinstance(comm, PETSc.Comm):
            comm = PETSc.Comm(comm)
        self.comm = comm
        size = comm.getSize()
        if proc_sizes is None:
            proc_sizes = (size, 1)
        px, py = proc_sizes
        if px * py != size:
            raise ValueError(f"proc_sizes {proc_sizes} do not multiply to {size} ranks")
        if self.nx < px * STENCIL_WIDTH or self.ny < py * STENCIL_WIDTH:
            raise ValueError(
                f"grid {self.nx}x{self.ny} too small for {px}x{py} ranks "
                f"(each rank needs at least {STENCIL_WIDTH} cells per direction)")
        self.proc_sizes = (px, py)
        self.da = PETSc.DMDA().create(
            dim=2, dof=1, sizes=(self.nx, self.ny), proc_sizes=(px, py),
            boundary_type=(PETSc.DM.BoundaryType.GHOSTED, PETSc.DM.BoundaryType.GHOSTED),
            stencil_type=PETSc.DMDA.StencilType.BOX, stencil_width=STENCIL_WIDTH, comm=comm)
        self.da.setUp()
        (xs, ys), (xm, ym) = self.da.getCorners()
        (gxs, gys), (gxm, gym) = self.da.getGhostCorners()
        self.owned = Extent(xs, xs + xm, ys, ys + ym)
        self.ghosted = Extent(gxs, gxs + gxm, gys, gys + gym)
        self._ao = self.da.getAO()
        self._local = self.da.createLocalVec()

    # ------------------------------------------------------------------ sizes & ranks
    @property
    def rank(self):
        return self.comm.getRank()

    @property
    def size(self):
        return self.comm.getSize()

    @property
    def ranges(self):
        """Ownership ranges (lists of cell counts per process along x and y)."""
        return self.da.getOwnershipRanges()

    # ------------------------------------------------------------------ index maps
    def owned_indices(self):
        """Return (J, I) integer arrays of the owned points, shape ``owned.shape``."""
        o = self.owned
        J, I = np.meshgrid(np.arange(o.ys, o.ye), np.arange(o.xs, o.xe), indexing="ij")
        return J, I

    def petsc_index(self, j, i):
        """Global PETSc index of natural point(s) (j, i); -1 where outside the grid."""
        j = np.asarray(j, dtype=PETSc.IntType)
        i = np.asarray(i, dtype=PETSc.IntType)
        inside = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
        nat = np.where(inside, i + self.nx * j, 0).astype(PETSc.IntType)
        out = self._ao.app2petsc(nat.ravel().copy()).reshape(nat.shape)
        return np.where(inside, out, -1)

    # ------------------------------------------------------------------ coordinates
    def coords(self, field, extent=None):
        """Coordinates (X, Y), each shaped ``extent.shape``, of a field's points.

        Parameters
        ----------
        field : {'p', 'u', 'v'}
        extent : Extent, optional
            Default: the owned points.
        """
        e = self.owned if extent is None else extent
        i = np.arange(e.xs, e.xe, dtype=float)
        j = np.arange(e.ys, e.ye, dtype=float)
        sx, sy = {"p": (0.5, 0.5), "u": (1.0, 0.5), "v": (0.5, 1.0)}[field]
        return np.meshgrid((i + sx) * self.hx, (j + sy) * self.hy, indexing="xy")

    # ------------------------------------------------------------------ vectors & arrays
    def create_vec(self):
        """A new global vector (zeroed) on the grid layout."""
        v = self.da.createGlobalVec()
        v.set(0.0)
        return v

    def owned_array(self, vec):
        """Writable ``[j, i]`` view of a global vector's owned values.

        Writing through it does not tell PETSc that the vector changed: its cached norms
        stay stale (a KSP then sees the old ``||b||``).  Call :meth:`modified` after writing.
        """
        return vec.getArray().reshape(self.owned.shape)

    @staticmethod
    def modified(*vecs):
        """Mark vectors written through :meth:`owned_array` as changed (drops cached norms)."""
        for v in vecs:
            v.stateIncrease()

    def local_array(self, vec, out=None):
        """Ghosted ``[j, i]`` copy of a global vector (interior ghosts filled by MPI).

        The returned array covers ``self.ghosted``; ghost points outside the physical
        domain hold zeros and are for the caller to fill with boundary values.
        """
        loc = self._local if out is None else out
        self.da.globalToLocal(vec, loc, addv=PETSc.InsertMode.INSERT_VALUES)
        return loc.getArray().reshape(self.ghosted.shape)

    def gather(self, vec):
        """The whole field as an (ny, nx) numpy array on every rank (for output, tests)."""
        nat = self.da.createNaturalVec()
        self.da.globalToNatural(vec, nat)
        scatter, full = PETSc.Scatter.toAll(nat)
        scatter.scatter(nat, full, addv=PETSc.InsertMode.INSERT_VALUES)
        arr = full.getArray().copy().reshape(self.ny, self.nx)
        for obj in (scatter, full, nat):
            obj.destroy()
        return arr

    def set_from_function(self, vec, field, func):
        """Fill the owned values of ``vec`` with ``func(X, Y)`` at the field's points."""
        X, Y = self.coords(field)
        self.owned_array(vec)[...] = func(X, Y)
        if field == "v":  # the dummy upper-wall row stays zero
            self.zero_dummy_v(vec)
        vec.stateIncrease()

    def zero_dummy_v(self, vec):
        """Set the dummy v row (upper wall, j = ny - 1) to zero if this rank owns it."""
        if self.owned.ye == self.ny:
            self.owned_array(vec)[-1, :] = 0.0
            vec.stateIncrease()

    def __repr__(self):
        return (f"MACGrid(lx={self.lx}, ly={self.ly}, nx={self.nx}, ny={self.ny}, "
                f"ranks={self.proc_sizes})")
