"""results.xdmf opened by VTK's own XDMF readers, its arrays checked against the HDF5.

Debian's python3-vtk9 (VTK 9.1) is built without the IOXdmf2/IOXdmf3 modules, so
vtkXdmfReader and vtkXdmf3Reader come from python3-paraview, which installs them into
the same vtkmodules package; without either the tests are skipped and say so.
"""
import importlib

import h5py
import numpy as np
import pytest

from clot_petsc import scene as sc


def _reader(module, name):
    try:
        return getattr(importlib.import_module(f"vtkmodules.{module}"), name)
    except (ImportError, AttributeError) as exc:
        pytest.skip(f"vtkmodules.{module}.{name} unavailable ({exc}); Debian's python3-vtk9 "
                    "has no XDMF reader, python3-paraview provides it")


READERS = [("vtkIOXdmf2", "vtkXdmfReader"), ("vtkIOXdmf3", "vtkXdmf3Reader")]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from clot_petsc.simulation import Simulation
    out = tmp_path_factory.mktemp("xdmf") / "run"
    scene = sc.resolve("clot_quick", ["time.steps=2", "output.interval=1",
                                      "output.plots=false"])
    Simulation(scene).run(out)
    return out


def _blocks(obj):
    """Every leaf data set of a (nested) multiblock output."""
    if hasattr(obj, "GetNumberOfBlocks"):
        for i in range(obj.GetNumberOfBlocks()):
            yield from _blocks(obj.GetBlock(i))
    elif obj is not None:
        yield obj


def _read(reader_cls, path, t):
    """(time steps, fluid grids, clot meshes) at time ``t``; every number is copied out
    while the reader is alive (VTK owns the arrays)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
    r = reader_cls()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = list(r.GetOutputInformation(0).Get(SDDP.TIME_STEPS()) or ())
    r.UpdateTimeStep(t)
    grids, clots = [], []
    for b in _blocks(r.GetOutputDataObject(0)):
        if b.GetClassName() in ("vtkImageData", "vtkUniformGrid"):
            cd = b.GetCellData()
            grids.append(dict(dims=b.GetDimensions(), bounds=b.GetBounds(),
                              cells=b.GetNumberOfCells(),
                              arrays={cd.GetArrayName(i): vtk_to_numpy(cd.GetArray(i)).copy()
                                      for i in range(cd.GetNumberOfArrays())}))
        elif b.GetClassName() == "vtkUnstructuredGrid":
            clots.append(dict(points=b.GetNumberOfPoints(), bounds=b.GetBounds()))
    return times, grids, clots


@pytest.mark.parametrize("module, name", READERS)
def test_reader_reads_fields_equal_to_hdf5(run_dir, module, name):
    R = _reader(module, name)
    files = sorted(run_dir.glob("fields_0*.h5"))
    assert len(files) == 2
    for f in files:
        with h5py.File(f, "r") as h:
            t, nx, ny = float(h.attrs["t"]), int(h.attrs["nx"]), int(h.attrs["ny"])
            ref = {k: h[k][...] for k in ("u_cell", "v_cell", "p")}
        times, grids, clots = _read(R, run_dir / "results.xdmf", t)
        assert times == pytest.approx([0.001, 0.002], rel=1e-12)
        assert len(grids) == 1
        g = grids[0]
        cells = sorted(d - 1 for d in g["dims"] if d > 2)   # a 1-cell slab is 2-D too
        assert cells == sorted((nx, ny)) and g["cells"] == nx * ny
        for k, a in ref.items():
            assert a.shape == (ny, nx)
            got = g["arrays"].get(k)
            assert got is not None, k
            assert got.shape == (nx * ny,)
            assert np.array_equal(got, a.ravel()), k     # [j, i] order, bit for bit
        assert len(clots) == 1 and clots[0]["points"] == 170


@pytest.mark.parametrize("module, name", READERS)
def test_fluid_and_clot_share_the_xy_plane(run_dir, module, name):
    R = _reader(module, name)
    _, grids, clots = _read(R, run_dir / "results.xdmf", 0.002)
    x0, x1, y0, y1, _, _ = grids[0]["bounds"]
    assert (x1 - x0, y1 - y0) == pytest.approx((5.0, 1.0), rel=1e-6)
    assert clots[0]["bounds"][4:] == (0.0, 0.0)
