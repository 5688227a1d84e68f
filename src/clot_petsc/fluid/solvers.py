"""Linear solvers for the velocity and pressure operators, each a KSP with its own prefix.

A scene names a solver *family* per operator; the family configures the KSP and PC, then
``setFromOptions`` runs once under the operator's prefix (``velocity_`` or ``pressure_``),
so any command-line option wins
(``-pressure_ksp_type gmres``, ``-velocity_pc_type gamg``, ``-pressure_ksp_monitor``...).

Families (timed per solve in docs/benchmarks/solvers.md, per run in
docs/benchmarks/trade.md):

``fft``     preonly + the exact fast-transform PC (uniform grid, split along x only);
``direct``  preonly + Cholesky computed once and reused (MUMPS on several ranks);
``amg``     CG + hypre BoomerAMG, converged on the true (unpreconditioned) residual,
            because BoomerAMG's preconditioned norm stops early;
``pfmg``    CG + one hypre PFMG V-cycle (structured multigrid on a 3-D DMDA copy of the
            operator, :mod:`.pfmg`), converged on the true residual like ``amg``; the
            PFMG options are ``-<prefix>pc_pfmg_*``;
``jacobi``  CG + Jacobi (cheap for the well-conditioned velocity Helmholtz operators).
"""
from __future__ import annotations

import atexit
import weakref

from petsc4py import PETSc

from ..errors import SceneError
from .fastsolve import FastTransformPC, supports
from .pfmg import PFMGPC, unsupported as pfmg_unsupported

FAMILIES = ("fft", "direct", "amg", "pfmg", "jacobi")

# A KSP whose PC has a Python context must be destroyed before PETSc finalises, or the
# context is released into a finalised PETSc at interpreter exit and the process crashes.
# atexit runs handlers last-in first-out, and this module is imported after petsc4py
# registered its own, so this runs first.
_PYTHON_PC_KSPS = []


@atexit.register
def _destroy_python_pcs():
    for ref in _PYTHON_PC_KSPS:
        ksp = ref()
        if ksp is not None:
            ksp.destroy()


def _configure(ksp, family, nranks, rtol):
    """Set a family's defaults programmatically, before ``setFromOptions``.

    Setting them on the objects (not in the options database) keeps one KSP's defaults
    from leaking into another built later with the same prefix; the command line still
    wins because ``setFromOptions`` runs afterwards.
    """
    pc = ksp.getPC()
    if family == "fft":
        ksp.setType("preonly")
        return
    if family == "direct":
        ksp.setType("preonly")
        pc.setType("cholesky")
        if nranks > 1:
            pc.setFactorSolverType("mumps")
        return
    if family not in ("amg", "pfmg", "jacobi"):
        raise SceneError(f"solver: unknown family {family!r}; allowed: {', '.join(FAMILIES)}")
    ksp.setType("cg")
    # the vector solved into holds the previous step's solution: a good first guess
    ksp.setInitialGuessNonzero(True)
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=rtol, atol=1e-50, max_it=10000)
    if family == "amg":
        pc.setType("hypre")
        pc.setHYPREType("boomeramg")
    elif family == "jacobi":
        pc.setType("jacobi")
    # pfmg: its python PC is attached by make_ksp


def make_ksp(grid, mat, op, prefix, family, rtol=1e-10):
    """A configured KSP for ``mat`` (assembled from ``op``) under options ``prefix``.

    Parameters
    ----------
    grid : MACGrid
    mat : PETSc.Mat
    op : Operator2D
        Needed by the ``fft`` family to build its transform and by ``pfmg`` for its
        structured copy of the matrix.
    prefix : str
        Options prefix, e.g. ``'pressure_'``.
    family : str
        One of :data:`FAMILIES`.
    rtol : float
        Relative tolerance of the iterative families.
    """
    if family == "fft":
        why = supports(grid, op)
        if why:
            raise SceneError(f"solver: 'fft' is not possible here: {why}; use amg or direct")
    if family == "pfmg":
        why = pfmg_unsupported(grid, op)
        if why:
            raise SceneError(f"solver: 'pfmg' is not possible here: {why}; use amg or direct")
    ksp = PETSc.KSP().create(comm=grid.comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setOperators(mat)
    _configure(ksp, family, grid.size, rtol)
    ctx = None
    if family == "fft":
        ctx = FastTransformPC(grid, op)
    elif family == "pfmg":
        ctx = PFMGPC(grid, op, prefix)
    if ctx is not None:
        ksp.getPC().setType(PETSc.PC.Type.PYTHON)
        ksp.getPC().setPythonContext(ctx)
    ksp.setFromOptions()
    if ctx is not None and ksp.getPC().getType() == PETSc.PC.Type.PYTHON:
        # setFromOptions may reset a python PC; the user may also have chosen another PC
        ksp.getPC().setPythonContext(ctx)
    ksp.setUp()
    if ksp.getPC().getType() == PETSc.PC.Type.PYTHON:
        _PYTHON_PC_KSPS.append(weakref.ref(ksp))
    return ksp


def solve(ksp, b, x, what, step=None):
    """Solve and raise on divergence, naming the operator and the step."""
    ksp.solve(b, x)
    reason = ksp.getConvergedReason()
    if reason < 0:
        from ..errors import SimulationError
        names = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int)}
        at = f" at step {step}" if step is not None else ""
        raise SimulationError(f"{what} solve diverged{at}: {names.get(reason, reason)} "
                              f"after {ksp.getIterationNumber()} iterations")
    return ksp.getIterationNumber()
