"""hypre PFMG (structured multigrid) as the preconditioner of CG on the MAC operators.

PFMG needs its matrix as a MATHYPRESTRUCT, which PETSc (3.18 and current) builds only
from a *3-D* DMDA, while every vector of the scheme lives on the 2-D DMDA of the
:class:`~clot_petsc.grid.MACGrid`.  This module builds a 3-D DMDA of nx x ny x 1 points
with the 2-D grid's ownership ranges, assembles the same :class:`~.operators.Operator2D`
on it from the operator's own five-point stencil (:meth:`Operator2D.stencil`: closures,
the 1/2 weight of the outflow u row and the dummy v row come from the same code as the
AIJ matrix), and applies one PFMG V-cycle as a ``PCPYTHON`` on the 2-D KSP.

Why a preconditioner on the 2-D KSP, and not a KSP on the 3-D DM that the 2-D vectors
are copied into:

* the KSP the rest of the code holds is an ordinary KSP on the AIJ operator of record,
  so ``solvers.solve``, ``-pressure_ksp_monitor``, ``-log_view`` and the convergence test
  see the same matrix and the same true residual as every other family;
* a structured copy that differed from the AIJ matrix would only slow CG down, never change
  the answer (the tests check that the two matrices are equal anyway);
* its price is the copies in and out and the Python call around each V-cycle, and an
  outer CG that reads the AIJ matrix: a solve costs somewhat more than CG run directly
  on the structured matrix, which would need a stand-in object for the KSP everywhere
  the code holds one.

With equal ownership ranges, split over (Px, Py, 1) processes, a rank owns the same
points in both DMDAs and both store them x fastest, then y: the owned part of a 2-D
vector *is* the owned part of the 3-D one, element for element (checked in
:class:`StructuredOperator`).  Both splits work, along x (the default) and along y.

CG needs a symmetric positive definite operator and a symmetric preconditioner: every
operator of :mod:`.operators` is symmetric (the outflow u row is weighted by 1/2 for that
reason), the velocity operators are I - nu dt Lap, and the pressure operator has
p~ = 0 at the outflow, so none has a null space; an operator without any Dirichlet
closure and alpha = 0 (singular) is refused.  One V-cycle of PFMG from a zero guess, with
Galerkin coarse operators and a post-smoother that is the adjoint of the pre-smoother
(weighted Jacobi, or hypre's *symmetric* red/black Gauss-Seidel, which reverses the
colours after the coarse grid), is a fixed symmetric positive linear map (tested).

Defaults, under the KSP's prefix: one V-cycle (PETSc's ``-pressure_pc_pfmg_its 1``), one
pre- and one post-smoothing sweep, symmetric red/black Gauss-Seidel
(``-pressure_pc_pfmg_relax_type``; one CG iteration fewer than PETSc's weighted Jacobi
here) and ``-pressure_pc_pfmg_tol 0``.  PCPFMG has no setters, so the last two enter the
options database for the inner ``setFromOptions`` only, where it has no value of its own:
the command line wins, and nothing leaks into later objects.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np
from petsc4py import PETSc

#: defaults of the inner PCPFMG, given only where the options database has no value
PFMG_DEFAULTS = {"pc_pfmg_relax_type": "symmetric-red/black-gauss-seidel",
                 # a tolerance means nothing for one V-cycle; 0 spares hypre two global
                 # inner products per application
                 "pc_pfmg_tol": "0"}

_DIRICHLET = ("D_cell", "D_node")


def _has_hypre():
    return PETSc.Sys.hasExternalPackage("hypre")


def unsupported(grid, op):
    """Why the PFMG family cannot solve ``op`` on ``grid``, or None if it can."""
    if not _has_hypre():
        return "this PETSc is built without hypre (PFMG is part of hypre)"
    if np.dtype(PETSc.ScalarType) != np.float64:
        return "hypre's structured interface needs real double-precision scalars"
    if op.alpha == 0.0 and not any(c in _DIRICHLET for c in tuple(op.xbc) + tuple(op.ybc)):
        return "the operator is singular (no Dirichlet closure and alpha = 0)"
    if op.n_y < op.ny and op.dummy_diag == 0.0:
        return "the dummy v row has a zero diagonal (singular)"
    return None


class StructuredOperator:
    """An :class:`Operator2D` assembled as a MATHYPRESTRUCT on a 3-D DMDA (nx, ny, 1).

    Parameters
    ----------
    grid : MACGrid
    op : Operator2D

    Attributes
    ----------
    da : PETSc.DMDA
        3-D, STAR stencil of width 1, ownership ranges of ``grid``.
    mat : PETSc.Mat
        Type ``hyprestruct``, the same matrix as ``operators.assemble(grid, op)``.
    """

    def __init__(self, grid, op):
        lx, ly = grid.ranges
        px, py = grid.proc_sizes
        self.da = PETSc.DMDA().create(
            dim=3, dof=1, sizes=(grid.nx, grid.ny, 1), proc_sizes=(px, py, 1),
            ownership_ranges=(lx, ly, (1,)), stencil_type=PETSc.DMDA.StencilType.STAR,
            stencil_width=1, comm=grid.comm)
        self.da.setMatType("hyprestruct")
        self.da.setUp()
        (xs, ys, _), (xm, ym, _) = self.da.getCorners()
        o = grid.owned
        if (xs, xs + xm, ys, ys + ym) != (o.xs, o.xe, o.ys, o.ye):
            # the zero-copy correspondence of the 2-D and 3-D vectors rests on this
            raise AssertionError(f"3-D DMDA owns x {xs}:{xs + xm}, y {ys}:{ys + ym}; "
                                 f"the MAC grid owns {o}")
        self.mat = self.da.createMatrix()
        self._fill(grid, op)

    def _fill(self, grid, op):
        """Insert the five-point rows, grouped by which neighbours exist.

        MATHYPRESTRUCT takes rows through MatSetValuesLocal in the DMDA's ghosted local
        numbering, and a column must be a point of that numbering: a boundary row may not
        name its missing neighbour even with a zero coefficient.  Rows with the same set
        of neighbours (interior, each edge, each corner: at most 9 sets) go in one
        ``setValuesLocalRCV`` call, which loops in C.
        """
        (gxs, gys, _), (gxm, _, _) = self.da.getGhostCorners()
        J, I = grid.owned_indices()
        C, W, E, S, N = op.stencil(J, I)
        entries = [(0, 0, C), (0, -1, W), (0, 1, E), (-1, 0, S), (1, 0, N)]
        present = [(J + dj >= 0) & (J + dj < grid.ny) & (I + di >= 0) & (I + di < grid.nx)
                   for dj, di, _ in entries]
        key = sum(m.astype(np.int64) << k for k, m in enumerate(present))

        def local(j, i):
            return ((j - gys) * gxm + (i - gxs)).astype(PETSc.IntType)

        for kval in np.unique(key):
            sel = key == kval
            ks = [k for k in range(len(entries)) if (kval >> k) & 1]
            rows = local(J[sel], I[sel]).reshape(-1, 1)
            cols = np.stack([local(J[sel] + entries[k][0], I[sel] + entries[k][1])
                             for k in ks], axis=1)
            vals = np.stack([np.broadcast_to(entries[k][2], J.shape)[sel] for k in ks],
                            axis=1).astype(PETSc.ScalarType)
            self.mat.setValuesLocalRCV(rows, np.ascontiguousarray(cols),
                                       np.ascontiguousarray(vals))
        self.mat.assemble()

    def create_vec(self):
        """A global vector of the 3-D DMDA (same owned points as a MAC grid vector)."""
        return self.da.createGlobalVec()

    def destroy(self):
        for obj in (self.mat, self.da):
            obj.destroy()


@contextmanager
def _options(prefix, defaults, hidden=()):
    """Options seen by one ``setFromOptions``: ``defaults`` where the database has none,
    ``hidden`` keys removed; the database is restored afterwards.

    Defaults go in only for the call, so they do not leak into objects made later with
    the same prefix.  ``pc_type`` is hidden because the inner PC shares the prefix of the
    outer KSP, whose ``-<prefix>pc_type`` (e.g. ``python``) is not meant for it.
    """
    opts = PETSc.Options(prefix)
    added = [k for k in defaults if not opts.hasName(k)]
    for k in added:
        opts[k] = defaults[k]
    saved = {k: opts.getString(k) for k in hidden if opts.hasName(k)}
    for k in saved:
        opts.delValue(k)
    try:
        yield
    finally:
        for k in added:
            opts.delValue(k)
        for k, v in saved.items():
            opts[k] = v


class PFMGPC:
    """PETSc ``PCPYTHON`` context: one hypre PFMG V-cycle on the structured copy.

    The structured matrix and the PFMG set-up are made in :meth:`setUp`, that is only if
    the KSP keeps this PC after ``setFromOptions`` (``-pressure_pc_type gamg`` builds
    nothing here).

    Parameters
    ----------
    grid : MACGrid
    op : Operator2D
        The operator the KSP's matrix was assembled from.
    prefix : str
        Options prefix of the KSP; the inner PCPFMG reads ``-<prefix>pc_pfmg_*``.
    """

    def __init__(self, grid, op, prefix):
        self._grid, self._op, self._prefix = grid, op, prefix
        self._sop = self._pc = self._b3 = self._x3 = None

    # PETSc PCPYTHON protocol -------------------------------------------------------
    def setUp(self, pc):
        if self._pc is not None:
            return
        self._sop = StructuredOperator(self._grid, self._op)
        inner = PETSc.PC().create(comm=self._grid.comm)
        inner.setOptionsPrefix(self._prefix)
        inner.setOperators(self._sop.mat)
        inner.setType(PETSc.PC.Type.PFMG)
        with _options(self._prefix, PFMG_DEFAULTS, hidden=("pc_type",)):
            inner.setFromOptions()
        inner.setUp()
        self._pc = inner
        self._b3, self._x3 = self._sop.create_vec(), self._sop.create_vec()

    def apply(self, pc, x, y):
        # same owned points, same order: a flat copy is the transfer between the DMDAs
        self._b3.getArray()[:] = x.getArray(readonly=True)
        self._b3.stateIncrease()
        self._pc.apply(self._b3, self._x3)
        y.getArray()[:] = self._x3.getArray(readonly=True)
        y.stateIncrease()

    def view(self, pc, viewer):
        if self._pc is not None:
            self._pc.view(viewer)

    def destroy(self, pc):
        # called by PCDestroy (and when a context replaces this one): release the hypre
        # objects while PETSc is alive; grid and op stay, so a later setUp rebuilds
        for obj in (self._pc, self._b3, self._x3):
            if obj is not None:
                obj.destroy()
        if self._sop is not None:
            self._sop.destroy()
        self._sop = self._pc = self._b3 = self._x3 = None
