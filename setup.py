"""Build the Cython kernels in csrc/ into the clot_petsc package.

Every ``csrc/NAME.pyx`` becomes the extension module ``clot_petsc._NAME``.  Most kernels
take numpy arrays (PETSc local arrays handed over as numpy views); those on the clot's
per-step path also ``cimport petsc4py.PETSc`` and call PETSc's C API on the petsc4py
objects (``csrc/petsc_capi.pxd``), so every kernel is compiled against PETSc's and
MPI's headers and linked to libpetsc, found where petsc4py was built
(``petsc4py.get_config()``) and from mpi4py's MPI compiler wrapper.
"""
import glob
import os
import re
import shlex
import subprocess

import numpy
from setuptools import Extension, setup

try:
    from Cython.Build import cythonize
except ImportError as exc:  # pragma: no cover - a clear message beats a traceback
    raise SystemExit("clot_petsc needs Cython to build its kernels (Debian: cython3)") from exc


def _petsc():
    """(include dirs, library dirs, libraries) of the PETSc petsc4py was built with."""
    try:
        import petsc4py
    except ImportError as exc:  # pragma: no cover
        raise SystemExit("clot_petsc's kernels need petsc4py (Debian: python3-petsc4py); "
                         "run run/setup.sh") from exc
    conf = petsc4py.get_config()
    base = [conf["PETSC_DIR"]]
    if conf.get("PETSC_ARCH"):
        base.insert(0, os.path.join(conf["PETSC_DIR"], conf["PETSC_ARCH"]))
    inc = [petsc4py.get_include()] + [os.path.join(b, "include") for b in base]
    libdirs = [os.path.join(b, "lib") for b in base]
    libs = ["petsc"]
    for b in base:   # the library's name (Debian: petsc_real) from PETSc's own variables
        var = os.path.join(b, "lib", "petsc", "conf", "petscvariables")
        if os.path.exists(var):
            m = re.search(r"^PETSC_LIB_BASIC\s*=\s*(.*)$", open(var).read(), re.M)
            if m:
                libs = [f[2:] for f in shlex.split(m.group(1)) if f.startswith("-l")]
                break
    if not any(os.path.exists(os.path.join(d, "petsc.h")) for d in inc):
        raise SystemExit(f"clot_petsc: PETSc's headers (petsc.h) are not in {inc[1:]} "
                         "(Debian: libpetsc-real-dev; run run/setup.sh)")
    return inc, [d for d in libdirs if os.path.isdir(d)], libs


def _mpi_include_dirs():
    """MPI's include dirs (petsc.h includes mpi.h), from mpi4py's compiler wrapper."""
    try:
        import mpi4py
        mpicc = mpi4py.get_config().get("mpicc", "mpicc")
    except ImportError:  # pragma: no cover
        mpicc = "mpicc"
    for flag in (["--showme:compile"], ["-show"]):   # Open MPI, then MPICH
        try:
            out = subprocess.run([mpicc] + flag, capture_output=True, text=True, check=True)
        except (OSError, subprocess.CalledProcessError):
            continue
        dirs = [f[2:] for f in shlex.split(out.stdout) if f.startswith("-I")]
        if dirs:
            return dirs
    if os.path.exists("/usr/include/mpi.h"):
        return []
    raise SystemExit(f"clot_petsc: MPI's headers (mpi.h) not found: '{mpicc} --showme:compile'"
                     " and '-show' failed (Debian: libopenmpi-dev; run run/setup.sh)")


def _include_dirs():
    dirs = [numpy.get_include()]
    try:
        import mpi4py
        dirs.append(mpi4py.get_include())
    except ImportError:  # pragma: no cover
        pass
    return dirs + _PETSC[0] + _mpi_include_dirs()


_PETSC = _petsc()


here = os.path.dirname(os.path.abspath(__file__))
extensions = [
    Extension(
        "clot_petsc._" + os.path.splitext(os.path.basename(pyx))[0],
        [os.path.relpath(pyx, here)],
        include_dirs=_include_dirs(),
        library_dirs=_PETSC[1],
        runtime_library_dirs=_PETSC[1],
        libraries=_PETSC[2],
        define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
        extra_compile_args=["-O3"],
    )
    for pyx in sorted(glob.glob(os.path.join(here, "csrc", "*.pyx")))
]

setup(
    ext_modules=cythonize(
        extensions,
        include_path=[os.path.join(here, "csrc")],   # (csrc/petsc_capi.pxd)
        compiler_directives={
            "language_level": 3,
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
        },
    ),
)
