"""Checkpoints: everything a run needs to continue bit-for-bit where it stopped.

One HDF5 file, ``checkpoint.h5`` in the results directory, written as
``checkpoint.h5.tmp`` and renamed when complete (a kill at any moment leaves the previous
checkpoint intact).  Grid arrays are gathered to rank 0 (natural ``[j, i]`` order, so a
checkpoint can be read back on any number of ranks); replicated state (the clot, an
obstacle) is stored once; lists of records are stored as JSON text.

Every component that has state offers ``state() -> dict`` and ``set_state(dict)``; a
dict value is a numpy array, a number, or a JSON-able list/dict.
"""
from __future__ import annotations

import json
import os

import h5py
import numpy as np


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
    """Write a checkpoint.

    Parameters
    ----------
    components : dict name -> (state dict, grid_keys)
        ``grid_keys`` names the entries that are owned ``[j, i]`` grid arrays.
    """
    comm = grid.comm.tompi4py()
    gathered = {}
    for name, (state, grid_keys) in components.items():
        for k in grid_keys:
            if state.get(k) is not None:
                gathered[(name, k)] = _gather_owned(grid, state[k])
    if comm.Get_rank() == 0:
        tmp = str(path) + ".tmp"
        with h5py.File(tmp, "w") as f:
            f.attrs["scene"] = scene_toml
            for name, (state, grid_keys) in components.items():
                g = f.create_group(name)
                for k, v in state.items():
                    if k in grid_keys:
                        if v is not None:
                            g.create_dataset(k, data=gathered[(name, k)])
                    elif isinstance(v, np.ndarray):
                        g.create_dataset(k, data=v)
                    else:
                        g.attrs[k] = json.dumps(v)
        os.replace(tmp, path)
    comm.Barrier()


def load(path, grid):
    """Read a checkpoint: {name: state dict} with grid arrays cut to this rank's block."""
    o = grid.owned
    out = {}
    with h5py.File(path, "r") as f:
        scene = f.attrs["scene"]
        for name, g in f.items():
            st = {k: json.loads(v) for k, v in g.attrs.items()}
            for k, d in g.items():
                a = d[...]
                if a.ndim == 2 and a.shape == (grid.ny, grid.nx) and k.startswith("grid_"):
                    a = a[o.ys:o.ye, o.xs:o.xe].copy()
                st[k] = a
            out[name] = st
    return scene, out
