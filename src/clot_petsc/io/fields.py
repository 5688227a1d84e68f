"""Write the flow fields to HDF5, in parallel where h5py has MPI, atomically.

Each field is stored on its own points (``u`` on vertical faces, ``v`` on horizontal
faces, ``p`` at cell centres, all ``[j, i]`` arrays of shape (ny, nx); see
clot_petsc.grid.mac) and, for viewing, the velocity averaged to cell centres.  The file is
written as ``NAME.tmp`` and renamed when complete, so a kill at any moment leaves either
the previous file or the new one, never a torn one; a failed write leaves neither a
torn file nor its temporary.
"""
from __future__ import annotations

import os

import h5py
import numpy as np

from .atomic import agree, describe, on_rank0, remove_quietly, write_hdf5


def _cell_centred(grid, U, V, u_in):
    """Velocity at cell centres from full (ny, nx) face arrays."""
    uw = np.concatenate([u_in[:, None], U[:, :-1]], axis=1)
    uc = 0.5 * (uw + U)
    vs = np.concatenate([np.zeros((1, grid.nx)), V[:-1]], axis=0)
    vc = 0.5 * (vs + V)
    return uc, vc


def write_fields(path, grid, fields, attrs=None, inflow=None, t=0.0, extra=None):
    """Write named global vectors (``{'u': vec, ...}``) and attributes to ``path``.

    Collective.  A failed write (a full disk, say) leaves no temporary file and raises
    the same :class:`clot_petsc.io.atomic.OutputError` on every rank.

    Parameters
    ----------
    path : str or Path
    grid : MACGrid
    fields : dict of str -> PETSc.Vec
    attrs : dict, optional
        Stored as file attributes (numbers and strings).
    inflow : callable, optional
        ``inflow(t, y)``; with it and fields 'u', 'v' the cell-centred velocity is added.
    extra : dict of str -> ndarray, optional
        Replicated arrays (the same on every rank, e.g. the clot's beads), written once.
    """
    path = str(path)
    comm = grid.comm.tompi4py()
    if comm.Get_size() > 1 and h5py.get_config().mpi:
        return _write_parallel(path, grid, fields, attrs, inflow, t, extra)
    full = {name: grid.gather(vec) for name, vec in fields.items()}

    def fill(f):
        for name, arr in full.items():
            f.create_dataset(name, data=arr)
        if inflow is not None and "u" in full and "v" in full:
            uc, vc = _cell_centred(grid, full["u"], full["v"],
                                   inflow(t, (np.arange(grid.ny) + 0.5) * grid.hy))
            f.create_dataset("u_cell", data=uc)
            f.create_dataset("v_cell", data=vc)
        for name, arr in (extra or {}).items():
            f.create_dataset(name, data=np.asarray(arr))
        _attributes(f, grid, attrs)
    on_rank0(comm, write_hdf5, path, fill)


def _attributes(f, grid, attrs):
    f.attrs["lx"], f.attrs["ly"] = grid.lx, grid.ly
    f.attrs["nx"], f.attrs["ny"] = grid.nx, grid.ny
    for k, v in (attrs or {}).items():
        f.attrs[k] = v


def _write_parallel(path, grid, fields, attrs, inflow, t, extra):
    """write_fields through h5py's MPI driver: each rank writes its own block."""
    tmp = path + ".tmp"
    comm = grid.comm.tompi4py()
    o = grid.owned
    error = None
    try:
        f = h5py.File(tmp, "w", driver="mpio", comm=comm)
        try:
            for name, vec in fields.items():
                d = f.create_dataset(name, (grid.ny, grid.nx), dtype="f8")
                d[o.ys:o.ye, o.xs:o.xe] = grid.owned_array(vec)
            if inflow is not None and "u" in fields and "v" in fields:
                full = {"u": grid.gather(fields["u"]), "v": grid.gather(fields["v"])}
                uc, vc = _cell_centred(grid, full["u"], full["v"],
                                       inflow(t, (np.arange(grid.ny) + 0.5) * grid.hy))
                for name, arr in (("u_cell", uc), ("v_cell", vc)):
                    d = f.create_dataset(name, (grid.ny, grid.nx), dtype="f8")
                    d[o.ys:o.ye, o.xs:o.xe] = arr[o.ys:o.ye, o.xs:o.xe]
            for name, arr in (extra or {}).items():
                arr = np.asarray(arr)
                d = f.create_dataset(name, arr.shape, dtype=arr.dtype)  # collective
                if comm.Get_rank() == 0:  # one rank writes the replicated data
                    d[...] = arr
            _attributes(f, grid, attrs)
        finally:
            f.close()
    except Exception as exc:
        error = describe(path, exc)
    errors = [e for e in comm.allgather(error) if e]
    if comm.Get_rank() == 0:
        if errors:
            remove_quietly(tmp)
        else:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                errors = [describe(path, exc)]
    agree(comm, errors[0] if errors else None)


def read_fields(path):
    """All datasets and attributes of a fields file as numpy arrays and a dict."""
    with h5py.File(path, "r") as f:
        return {k: f[k][...] for k in f.keys()}, dict(f.attrs)
