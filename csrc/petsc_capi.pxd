# cython: language_level=3
"""The few PETSc C functions the kernels call on petsc4py objects directly.

Why: inside a time step each petsc4py method call (``Vec.getArray``, ``Vec.set``, a
Python residual callback for SNES) costs microseconds of dispatch and cache misses,
several times the C work for the thesis clot's hundred markers.  The kernels take the
petsc4py objects (``Vec``, ``SNES``) and call PETSc on their handles (``.vec``,
``.snes``) themselves.  Every call returns PETSc's error code; :func:`check` turns a
nonzero one into a Python error.
"""
from petsc4py.PETSc cimport PetscVec, PetscSNES

cdef extern from "petsc.h" nogil:
    ctypedef int PetscErrorCode
    ctypedef double PetscScalar
    ctypedef int PetscInt
    enum:
        PETSC_ERR_USER
        PETSC_ERR_ARG_SIZ
    PetscErrorCode VecGetArray(PetscVec, PetscScalar**)
    PetscErrorCode VecRestoreArray(PetscVec, PetscScalar**)
    PetscErrorCode VecGetArrayRead(PetscVec, const PetscScalar**)
    PetscErrorCode VecRestoreArrayRead(PetscVec, const PetscScalar**)
    PetscErrorCode VecGetLocalSize(PetscVec, PetscInt*)
    PetscErrorCode VecSet(PetscVec, PetscScalar)
    ctypedef enum NormType:
        NORM_2
    PetscErrorCode VecNorm(PetscVec, NormType, double*)
    ctypedef PetscErrorCode (*SNESFunction)(PetscSNES, PetscVec, PetscVec, void*) noexcept
    PetscErrorCode SNESSetFunction(PetscSNES, PetscVec, SNESFunction, void*)
    PetscErrorCode SNESSetInitialFunction(PetscSNES, PetscVec)
    ctypedef enum SNESConvergedReason:
        SNES_CONVERGED_ITERATING
    PetscErrorCode SNESGetConvergedReason(PetscSNES, SNESConvergedReason*)
    PetscErrorCode SNESGetIterationNumber(PetscSNES, PetscInt*)
    PetscErrorCode SNESGetFunctionNorm(PetscSNES, double*)


cdef inline int check(PetscErrorCode ierr) except -1:
    """Raise RuntimeError on a nonzero PETSc error code."""
    if ierr != 0:
        raise RuntimeError(f"PETSc error {ierr}")
    return 0
