"""An XDMF index of a run's HDF5 files, so ParaView opens fields and clot over time.

``results.xdmf`` is a temporal collection: at each saved step a grid of cell-centred
fields (|u| components and p~ on the cells, a 2-D CoRectMesh) and, with a clot, the bead
network as a polyline mesh (alive bonds) with the bead kind as a point attribute.  The
XDMF holds no data itself: it points into the ``fields_*.h5`` files, which stay the
single copy.  Written by rank 0 after the files exist; rewritten as the run goes on.
"""
from __future__ import annotations

import glob
import os
from pathlib import Path

import h5py

from .atomic import write_text


def _grid(fname, attrs, f):
    nx, ny = int(attrs["nx"]), int(attrs["ny"])
    hx, hy = attrs["lx"] / nx, attrs["ly"] / ny
    # one layer of cells of a 3-D co-rectilinear mesh, in the x-y plane where the clot's XY
    # geometry lies (XDMF's 2DCoRectMesh is placed in the y-z plane by VTK's readers);
    # geometry in double precision (the readers take single otherwise)
    dz = min(hx, hy)
    out = ['      <Grid Name="fluid" GridType="Uniform">',
           f'        <Topology TopologyType="3DCoRectMesh" Dimensions="2 {ny + 1} {nx + 1}"/>',
           '        <Geometry GeometryType="ORIGIN_DXDYDZ">',
           '          <DataItem Dimensions="3" NumberType="Float" Precision="8" '
           'Format="XML">0 0 0</DataItem>',
           '          <DataItem Dimensions="3" NumberType="Float" Precision="8" '
           f'Format="XML">{dz:.17g} {hy:.17g} {hx:.17g}</DataItem>',
           '        </Geometry>']
    for name in ("u_cell", "v_cell", "p"):
        if name in f:
            out += [f'        <Attribute Name="{name}" AttributeType="Scalar" Center="Cell">',
                    f'          <DataItem Dimensions="1 {ny} {nx}" NumberType="Float" '
                    f'Precision="8" Format="HDF">{fname}:/{name}</DataItem>',
                    '        </Attribute>']
    out.append('      </Grid>')
    if "beads" in f:
        n = f["beads"].shape[0]
        # only the alive bonds: a polyline per bond (2 points each)
        alive = f["bond_alive"][...].astype(bool)
        m = int(alive.sum())
        pairs = " ".join(f"{i} {j}" for i, j in f["bonds"][...][alive])
        out += ['      <Grid Name="clot" GridType="Uniform">',
                f'        <Topology TopologyType="Polyline" NodesPerElement="2" '
                f'NumberOfElements="{m}">',
                f'          <DataItem Dimensions="{m} 2" NumberType="Int" Format="XML">'
                f'{pairs}</DataItem>',
                '        </Topology>',
                '        <Geometry GeometryType="XY">',
                f'          <DataItem Dimensions="{n} 2" NumberType="Float" Precision="8" '
                f'Format="HDF">{fname}:/beads</DataItem>',
                '        </Geometry>',
                '        <Attribute Name="kind" AttributeType="Scalar" Center="Node">',
                f'          <DataItem Dimensions="{n}" NumberType="Int" Precision="1" '
                f'Format="HDF">{fname}:/bead_kind</DataItem>',
                '        </Attribute>',
                '      </Grid>']
    return out


def write_xdmf(run_dir):
    """(Re)write ``results.xdmf`` for every ``fields_NNNNNN.h5`` in ``run_dir``."""
    run_dir = Path(run_dir)
    files = sorted(glob.glob(str(run_dir / "fields_[0-9]*.h5")))
    final = run_dir / "fields_final.h5"
    if final.exists():
        with h5py.File(final, "r") as f:
            last = int(f.attrs["step"])
        if not (run_dir / f"fields_{last:06d}.h5").exists():
            files.append(str(final))
    lines = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', '  <Domain>',
             '    <Grid Name="run" GridType="Collection" CollectionType="Temporal">']
    for path in files:
        with h5py.File(path, "r") as f:
            attrs = dict(f.attrs)
            lines += ['    <Grid Name="step" GridType="Collection" CollectionType="Spatial">',
                      f'      <Time Value="{attrs["t"]:.17g}"/>']
            lines += _grid(os.path.basename(path), attrs, f)
            lines.append('    </Grid>')
    lines += ['    </Grid>', '  </Domain>', '</Xdmf>']
    write_text(run_dir / "results.xdmf", "\n".join(lines) + "\n")
    return run_dir / "results.xdmf"
