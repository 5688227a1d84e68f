"""Checkpoints: everything a run needs to continue bit-for-bit where it stopped.

One HDF5 file, ``checkpoint.h5`` in the results directory, with the bodies' per-step
record files beside it (diagnostics.csv, obstacle.csv): those grow by a row a step, so
the checkpoint keeps only how many rows they held when it was written
(:mod:`clot_petsc.io.rowfile`), and its size does not grow with the run.  It is written as
``checkpoint.h5.tmp`` and renamed when complete (a kill at any moment leaves the previous
checkpoint intact; a failed write, e.g. on a full disk, removes the temporary file and
stops every rank alike with :class:`clot_petsc.io.atomic.OutputError`).  Grid arrays are
gathered to rank 0 (natural ``[j, i]`` order, so a checkpoint can be read back on any
number of ranks); replicated state (the clot, an obstacle) is stored once; the event
log and other lists are stored as JSON text.

The file says what it is (attribute ``format``) and every array carries a CRC-32 of its
bytes (attribute ``crc32``): :func:`load` refuses a file that is not a checkpoint, that
is truncated or corrupted, or whose contents are impossible (a negative step count, a
grid of another size, non-finite fields), with one line (:class:`CheckpointError`).

Every component that has state offers ``state() -> dict`` and ``set_state(dict)``; a
dict value is a numpy array, a number, or a JSON-able list/dict.
"""
from __future__ import annotations

import json
import math
import zlib

import h5py
import numpy as np

from ..errors import SceneError
from .atomic import agree, describe, on_rank0, write_hdf5

#: the ``format`` attribute of a checkpoint file: 2 counts the per-step records in the
#: record files beside it, 1 carried them itself (still read)
FORMAT = "clot_petsc checkpoint 2"
FORMATS = ("clot_petsc checkpoint 1", FORMAT)


class CheckpointError(SceneError):
    """A checkpoint that cannot be continued from (one line: the file and why)."""


def _crc(a):
    return zlib.crc32(np.ascontiguousarray(a).tobytes()) & 0xFFFFFFFF


def _gather_owned(grid, arr):
    """Full (ny, nx) array on rank 0 from each rank's owned block (None elsewhere)."""
    comm = grid.comm.tompi4py()
    o = grid.owned
    parts = comm.gather((o.ys, o.ye, o.xs, o.xe, np.ascontiguousarray(arr)), root=0)
    if comm.Get_rank() != 0:
        return None
    full = np.empty((grid.ny, grid.nx))
    for ys, ye, xs, xe, a in parts:
        full[ys:ye, xs:xe] = a
    return full


def save(path, grid, components, scene_toml):
    """Write a checkpoint (collective).

    Parameters
    ----------
    components : dict name -> (state dict, grid_keys)
        ``grid_keys`` names the entries that are owned ``[j, i]`` grid arrays.

    Raises
    ------
    OutputError
        On every rank, if rank 0 could not write the file; the previous checkpoint is
        then intact and no temporary file is left.
    """
    comm = grid.comm.tompi4py()
    gathered = {}
    for name, (state, grid_keys) in components.items():
        for k in grid_keys:
            if state.get(k) is not None:
                gathered[(name, k)] = _gather_owned(grid, state[k])

    def fill(f):
        f.attrs["format"] = FORMAT
        f.attrs["scene"] = scene_toml
        for name, (state, grid_keys) in components.items():
            g = f.create_group(name)
            for k, v in state.items():
                if k in grid_keys:
                    if v is not None:
                        d = g.create_dataset(k, data=gathered[(name, k)])
                        d.attrs["crc32"] = _crc(d[...])
                elif isinstance(v, np.ndarray):
                    d = g.create_dataset(k, data=v)
                    d.attrs["crc32"] = _crc(d[...])
                else:
                    g.attrs[k] = json.dumps(v)
    on_rank0(comm, write_hdf5, path, fill)


def _read(path, grid):
    """The checkpoint's scene text and {name: state dict} with whole grid arrays;
    CheckpointError if it is not a complete, intact, possible checkpoint."""
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise CheckpointError(f"{path} cannot be read as a checkpoint (truncated, corrupted "
                              f"or not HDF5: {describe(path, exc).split(': ', 1)[-1]}); "
                              "start the run again, or restore a copy") from None
    try:
        with f:
            fmt = f.attrs.get("format")
            if "scene" not in f.attrs or "fluid" not in f or (fmt is not None
                                                                and fmt not in FORMATS):
                raise CheckpointError(f"{path} is not a clot_petsc checkpoint "
                                      f"(format {fmt!r}, groups {sorted(f.keys())[:4]})")
            scene = f.attrs["scene"]
            out = {}
            for name, g in f.items():
                st = {k: json.loads(v) for k, v in g.attrs.items()}
                for k, d in g.items():
                    a = d[...]
                    if "crc32" in d.attrs and _crc(a) != int(d.attrs["crc32"]):
                        raise CheckpointError(f"{path} is corrupted ({name}/{k} fails its "
                                              "checksum); restore a copy or start again")
                    st[k] = a
                out[name] = st
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise CheckpointError(f"{path} is corrupted or truncated ("
                              f"{describe(path, exc).split(': ', 1)[-1]}); restore a copy "
                              "or start again") from None
    _check_fluid(path, out["fluid"], grid)
    return scene, out


def _check_fluid(path, st, grid):
    """Refuse impossible flow state: the step count, the time, the grid arrays."""
    for key in ("t", "step_count", "grid_u", "grid_v", "grid_p"):
        if key not in st:
            raise CheckpointError(f"{path} is incomplete: fluid/{key} is missing")
    n, t = st["step_count"], st["t"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise CheckpointError(f"{path} is impossible: step count {n!r} (must be a whole "
                              "number >= 0)")
    if not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
        raise CheckpointError(f"{path} is impossible: time {t!r} (must be a number >= 0)")
    for k, a in st.items():
        if not k.startswith("grid_") or a is None:
            continue
        if getattr(a, "shape", None) != (grid.ny, grid.nx):
            raise CheckpointError(f"{path} holds a grid of {getattr(a, 'shape', '?')} "
                                  f"cells (ny, nx); the scene has ({grid.ny}, {grid.nx})")
        if not np.all(np.isfinite(a)):
            raise CheckpointError(f"{path} is impossible: fluid/{k} is not finite")


def load(path, grid):
    """Read a checkpoint: {name: state dict} with grid arrays cut to this rank's block.

    Collective: every rank reads the file, and if any rank finds it unusable every rank
    raises the same :class:`CheckpointError`.

    Returns
    -------
    scene : str
        The TOML text of the scene the checkpoint was written by.
    components : dict
    """
    o = grid.owned
    error, scene, out = None, None, {}
    try:
        scene, out = _read(path, grid)
    except CheckpointError as exc:
        error = str(exc)
    try:
        agree(grid.comm.tompi4py(), error)
    except Exception as exc:
        raise CheckpointError(str(exc)) from None
    for st in out.values():
        for k, a in st.items():
            if isinstance(a, np.ndarray) and a.ndim == 2 and a.shape == (grid.ny, grid.nx) \
                    and k.startswith("grid_"):
                st[k] = a[o.ys:o.ye, o.xs:o.xe].copy()
    return scene, out


def scene_text(path, comm=None):
    """The TOML text of the scene a checkpoint was written by (collective where ``comm``
    is given): a :class:`CheckpointError` on every rank alike for a file that is not a
    readable checkpoint."""
    error, text = None, None
    try:
        with h5py.File(path, "r") as f:
            if "scene" not in f.attrs or "fluid" not in f:
                raise CheckpointError(f"{path} is not a clot_petsc checkpoint "
                                      f"(groups {sorted(f.keys())[:4]})")
            text = f.attrs["scene"]
            text = text.decode() if isinstance(text, bytes) else str(text)
    except CheckpointError as exc:
        error = str(exc)
    except Exception as exc:
        error = (f"{path} cannot be read as a checkpoint (truncated, corrupted or not "
                 f"HDF5: {describe(path, exc).split(': ', 1)[-1]}); start the run again, "
                 "or restore a copy")
    try:
        agree(comm, error)
    except Exception as exc:
        raise CheckpointError(str(exc)) from None
    return text
