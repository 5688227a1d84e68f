"""Build the Cython kernels in csrc/ into the clot_petsc package.

Every ``csrc/NAME.pyx`` becomes the extension module ``clot_petsc._NAME``.  The kernels
take numpy arrays (PETSc local arrays are handed over as numpy views), so they need only
numpy's headers; petsc4py's and mpi4py's include directories are added so that a kernel
may ``cimport petsc4py.PETSc`` when it needs a PETSc object directly.
"""
import glob
import os

import numpy
from setuptools import Extension, setup

try:
    from Cython.Build import cythonize
except ImportError as exc:  # pragma: no cover - a clear message beats a traceback
    raise SystemExit("clot_petsc needs Cython to build its kernels (Debian: cython3)") from exc


def _include_dirs():
    dirs = [numpy.get_include()]
    for mod in ("petsc4py", "mpi4py"):
        try:
            dirs.append(__import__(mod).get_include())
        except ImportError:
            pass
    return dirs


here = os.path.dirname(os.path.abspath(__file__))
extensions = [
    Extension(
        "clot_petsc._" + os.path.splitext(os.path.basename(pyx))[0],
        [os.path.relpath(pyx, here)],
        include_dirs=_include_dirs(),
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
        extra_compile_args=["-O3"],
    )
    for pyx in sorted(glob.glob(os.path.join(here, "csrc", "*.pyx")))
]

setup(
    ext_modules=cythonize(
        extensions,
        compiler_directives={
            "language_level": 3,
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
        },
    ),
)
