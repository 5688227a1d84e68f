"""The projection of a probe made on boxes of cells (Stepper.probe_pressure,
probe_projected, add_probes) against the whole grid's (project_probe, and the
combination of its projected increments): shared by tests/test_probe_boxes.py (1 rank)
and tests/mpi/probe_boxes_check.py."""
import numpy as np

from clot_petsc.fluid.stepper import Stepper
from clot_petsc.grid import MACGrid
from clot_petsc.grid.mac import Extent
from clot_petsc.verification import ManufacturedFlow

NX, NY = 48, 16
#: boxes inside the channel, at the inflow and the bottom wall, at the outflow and the
#: upper wall (where the operators' closures differ), and across the middle of it (the
#: boundary between 2 ranks)
CASES = {
    "inside": [Extent(6, 14, 4, 11)],
    "inflow and bottom wall": [Extent(0, 7, 0, 6)],
    "outflow and upper wall": [Extent(40, 48, 9, 16)],
    "two boxes, one across the middle": [Extent(3, 9, 2, 8), Extent(20, 29, 5, 13)],
    # (on 2 ranks every box of a call then reads ghosted copies: the closures there too)
    "at the walls and the outflow, one across the middle": [
        Extent(0, 7, 0, 6), Extent(20, 29, 10, 16), Extent(40, 48, 0, 5)],
}


def stepper(comm):
    g = MACGrid(3.0, 1.0, NX, NY, comm=comm)
    return g, Stepper(g, 50.0, 0.01, ManufacturedFlow(50.0, 3.0, 1.0), rtol=1e-13)


def increment(g, boxes, seed):
    """Random (du, dv) on the faces of the boxes, a cell to spare on the sides within
    the grid (as the coupling's boxes have; up to the grid's edges where a box reaches
    one, as a spread force does at a wall), the upper-wall dummy v row zero; the same
    numbers on every rank count."""
    rng = np.random.default_rng(seed)
    full_u, full_v = np.zeros((NY, NX)), np.zeros((NY, NX))
    for b in boxes:
        sl = (slice(b.ys + (b.ys > 0), b.ye - (b.ye < NY)),
              slice(b.xs + (b.xs > 0), b.xe - (b.xe < NX)))
        full_u[sl] = rng.standard_normal(full_u[sl].shape)
        full_v[sl] = rng.standard_normal(full_v[sl].shape)
    full_v[-1] = 0.0
    o = g.owned
    du, dv = g.create_vec(), g.create_vec()
    g.owned_array(du)[...] = full_u[o.ys:o.ye, o.xs:o.xe]
    g.owned_array(dv)[...] = full_v[o.ys:o.ye, o.xs:o.xe]
    g.modified(du, dv)
    return du, dv


def compare(comm):
    """Largest differences, relative to the fields' size, between the two ways: the
    pressure, the projected increment on the boxes' faces, and the flow after adding
    a combination of two probes each way (u, v, p~)."""
    worst = {}
    for name, boxes in CASES.items():
        g, st = stepper(comm)
        probes_new, probes_old = [], []
        for seed in (1, 2):
            du, dv = increment(g, boxes, seed)
            phi = g.create_vec()
            st.probe_pressure(du, dv, phi, boxes)
            pu, pv = g.create_vec(), g.create_vec()
            st.probe_projected(du, dv, phi, boxes, pu, pv)
            iu, iv = du.copy(), dv.copy()      # (in place, as the coupling's N w does)
            st.probe_projected(iu, iv, phi, boxes, iu, iv)
            same = max(abs((iu - pu).norm(3)), abs((iv - pv).norm(3)))
            ou, ov = du.copy(), dv.copy()
            ophi = g.create_vec()
            st.project_probe(ou, ov, ophi)
            probes_new.append((du, dv, phi))
            probes_old.append((ou, ov, ophi))
            full = [g.gather(x) for x in (pu, pv, phi, ou, ov, ophi)]
            inside = np.zeros((NY, NX), bool)
            for b in boxes:
                inside[b.ys:b.ye, b.xs:b.xe] = True
            scale = max(np.abs(full[3]).max(), np.abs(full[4]).max())
            d = max(np.abs(full[0] - full[3])[inside].max(),
                    np.abs(full[1] - full[4])[inside].max()) / scale
            out = max(np.abs(full[0])[~inside].max(initial=0.0),
                      np.abs(full[1])[~inside].max(initial=0.0))
            dp = np.abs(full[2] - full[5]).max() / np.abs(full[5]).max()
            worst[name] = max(worst.get(name, 0.0), d, dp, out, same)
        # the flow: the same combination each way, from the same start
        c = [0.7, -1.3]
        fields = []
        for x in (st.u, st.v, st.p):
            x.set(0.0)
        st.add_probes(c, probes_new)
        fields.append([g.gather(x) for x in (st.u, st.v, st.p)])
        # (the whole grid's: the combination of the projected increments and pressures)
        fields.append([g.gather(sum((ck * pr[i] for ck, pr in zip(c, probes_old)),
                                    g.create_vec())) for i in range(3)])
        for a, b in zip(*fields):
            worst[name] = max(worst[name], np.abs(a - b).max() / np.abs(b).max())
    return worst
