"""Emboli and debris: a free piece of at least clot.embolus_min_area (its beads' shares of
the rest area) is an embolus, a smaller one eroded debris; sizes, events, the summary,
the sweep row, the scene keys and a restart."""
import json
import math
import signal

import numpy as np
import pytest

from clot_petsc import detachment as D
from clot_petsc import physical as ph
from clot_petsc import scene as sc
from clot_petsc.clot import topology as tp
from clot_petsc.clot.records import ClotRecords
from clot_petsc.errors import SceneError
from clot_petsc.units import Scales
from conftest import run_cli
from test_topology import bond_index, hexagon

SQ3 = math.sqrt(3.0)
#: the hexagon's shares: the centre is a corner of six triangles of area sqrt(3)/4, each
#: ring bead of two
CENTRE, RING = SQ3 / 2, SQ3 / 6


def cut_hexagon():
    """The hexagon of test_topology (centre 0, ring 1..6 at 60 degrees apart, 1 and 2
    anchored) cut into: bead 4 alone, the piece {0, 5, 6} (triangle 0-5-6 intact), and
    the anchored rest {1, 2, 3}."""
    net = hexagon()
    rest = tp.bead_areas(net)
    for i, j in ((0, 4), (3, 4), (4, 5), (0, 1), (0, 2), (0, 3), (6, 1)):
        net.alive[bond_index(net, i, j)] = False
    tp.update_kinds(net)
    return net, rest


def test_bead_shares_add_up_to_the_area():
    net = hexagon()
    a = tp.bead_areas(net)
    np.testing.assert_allclose(a, [CENTRE] + [RING] * 6, rtol=1e-14)
    assert a.sum() == pytest.approx(6 * SQ3 / 4, rel=1e-14)   # the hexagon's area


def test_single_bead_is_debris_and_a_piece_is_an_embolus():
    net, rest = cut_hexagon()
    labels0 = tp.fragments(hexagon()).labels          # one fragment before the cut
    fr = tp.fragments(net, bead_area=rest, min_area=0.5)
    lone, piece, held = fr.labels[4], fr.labels[0], fr.labels[1]
    assert fr.n == 3 and fr.labels[5] == fr.labels[6] == piece
    # sizes: the beads' shares of the rest area, whatever is left of the triangles
    assert fr.size[lone] == pytest.approx(RING, rel=1e-14)
    assert fr.size[piece] == pytest.approx(CENTRE + 2 * RING, rel=1e-14)
    assert fr.size[held] == pytest.approx(3 * RING, rel=1e-14)
    assert fr.size.sum() == pytest.approx(6 * SQ3 / 4, rel=1e-14)
    assert fr.debris[lone] and not fr.embolus[lone]
    assert fr.embolus[piece] and not fr.debris[piece]
    assert not (fr.embolus[held] or fr.debris[held]) and fr.anchored[held]
    # the log: one 'fragment' (an embolus) and one 'debris' event, each with its size
    rec = ClotRecords(Scales.from_reynolds(100.0), labels0)
    rec.new_fragments(7, 0.07, fr, np.ones(net.n_beads, dtype=bool))
    kinds = sorted((e["event"], e["beads"]) for e in rec.events)
    assert kinds == [("debris", 1), ("fragment", 3)]
    emb, deb = rec.emboli(), rec.debris()
    assert len(emb) == 1 and emb[0]["embolus"] and emb[0]["area"] == pytest.approx(
        CENTRE + 2 * RING)
    assert len(deb) == 1 and deb[0]["area"] == pytest.approx(RING)
    assert rec.first()["first_debris"]["step"] == rec.first()["first_embolus"]["step"] == 7
    # the readers of the detachment map see the same split
    assert [e["beads"] for e in D.emboli_formed(rec.events)] == [3]
    assert [e["beads"] for e in D.debris_formed(rec.events)] == [1]
    # leaving through the outflow: counted by kind
    rec.exited(9, 0.09, 1, float(fr.size[lone]), embolus=False)
    rec.exited(9, 0.09, 3, float(fr.size[piece]), embolus=True)
    assert (rec.emboli_exited, rec.debris_exited) == (1, 1)
    assert [e["event"] for e in rec.events[-2:]] == ["debris_exit", "embolus_exit"]


def test_threshold_zero_makes_every_free_piece_an_embolus():
    net, rest = cut_hexagon()
    fr = tp.fragments(net, bead_area=rest, min_area=0.0)
    assert fr.embolus[fr.labels[4]] and fr.embolus[fr.labels[0]] and not fr.debris.any()
    # a threshold above both pieces: both debris, and no detachment
    fr = tp.fragments(net, bead_area=rest, min_area=2.0)
    assert fr.debris[fr.labels[4]] and fr.debris[fr.labels[0]] and not fr.embolus.any()


def test_embolus_size_keys_are_validated_and_derived():
    assert sc.resolve("clot_quick")["clot"]["embolus_min_area"] == 0.0053
    for bad in ("-1", "-0.001", "'big'"):
        with pytest.raises(SceneError, match=r"^clot\.embolus_min_area = .*>= 0"):
            sc.resolve("clot_quick", [f"clot.embolus_min_area={bad}"])
    with pytest.raises(SceneError, match=r"^clot\.embolus_min_area_mm2 = .*>= 0 \(mm\^2\)"):
        sc.resolve("carotid_soft_clot", ["clot.embolus_min_area_mm2=-1"])
    # the physical key belongs to physical scenes, which derive the dimensionless one
    with pytest.raises(SceneError, match="embolus_min_area_mm2: physical keys need"):
        sc.resolve("clot_quick", ["clot.embolus_min_area_mm2=0.1"])
    with pytest.raises(SceneError, match="embolus_min_area = 0.1: a physical scene derives"):
        sc.resolve("carotid_soft_clot", ["clot.embolus_min_area=0.1"])
    s = sc.resolve("carotid_soft_clot", ["clot.embolus_min_area_mm2=0.09"])
    assert s["clot"]["embolus_min_area"] == pytest.approx(0.09 / 36.0, rel=1e-11)   # H 6 mm
    d = sc.resolve("carotid_soft_clot")["clot"]["embolus_min_area"]
    assert d * 36.0 == pytest.approx(math.pi * 0.1 ** 2, rel=1e-5)   # a disc 0.2 mm across
    # the dimensionless twin carries the derived value, not the physical key
    t = ph.dimensionless_twin(s)
    assert t["clot"]["embolus_min_area"] == s["clot"]["embolus_min_area"]
    assert "embolus_min_area_mm2" not in t["clot"]


#: a clot_quick run that sheds single beads (debris) from step 133 and pieces of 2 to 30
#: beads (emboli, at the default size) from step 188 (a few seconds on one rank; the
#: boundary beads as the markers, the discretisation the scenario was found with)
SHEDS = ["domain.nx=50", "domain.ny=10", "clot.n_boundary=30", "time.dt=5e-3",
         "flow.inflow=poiseuille", "output.progress=0", "clot.stiffness_factor=1e-2",
         "clot.marker_spacing=0", "clot.markers_per_edge=1", "output.plots=false", "--quiet"]


def test_summary_events_and_sweep_row_report_emboli_and_debris(tmp_path):
    out = tmp_path / "r"
    p = run_cli(["run", "clot_quick", "time.steps=240", *SHEDS, "--out", out])
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())["clot"]
    ev = json.loads((out / "events.json").read_text())
    emb = [e for e in ev if e["event"] == "fragment" and e["embolus"]]
    deb = [e for e in ev if e["event"] == "debris"]
    assert emb and deb and all(e["beads"] == 1 for e in deb[:1])
    assert s["embolus_min_area"] == 0.0053
    assert all(e["area"] >= 0.0053 for e in emb) and all(e["area"] < 0.0053 for e in deb)
    assert s["emboli_formed"] == len(emb) and s["emboli_beads"] == [e["beads"] for e in emb]
    assert s["emboli_area"] == [e["area"] for e in emb]
    assert s["debris_formed"] == len(deb) and s["debris_beads"] == sum(e["beads"] for e in deb)
    assert s["debris_area"] == pytest.approx(sum(e["area"] for e in deb), rel=1e-12)
    assert s["debris_t_phys_s"] == [e["t_phys"] for e in deb]
    assert s["first_debris"]["step"] == deb[0]["step"] < s["first_embolus"]["step"]
    L_mm = Scales.from_reynolds(346.0).L * 1e3
    assert s["debris_area_mm2"] == pytest.approx(s["debris_area"] * L_mm ** 2, rel=1e-12)
    # the diagnostics count both, present and gone
    import csv
    last = list(csv.DictReader(open(out / "diagnostics.csv")))[-1]
    assert int(float(last["emboli"])) + int(float(last["emboli_exited"])) == len(emb)
    assert int(float(last["debris"])) + int(float(last["debris_exited"])) == len(deb)
    # the sweep row of this run
    row = D.run_record(out, json.loads((out / "summary.json").read_text()))
    assert row["emboli"] == len(emb) and row["debris"] == len(deb) and row["detached"]
    assert row["first_debris_s"] == deb[0]["t_phys"]
    # stop_at_emboli counts emboli, not debris: the run ends at its first embolus
    p = run_cli(["run", "clot_quick", "time.steps=240", "clot.stop_at_emboli=1", *SHEDS,
                 "--out", tmp_path / "stop"])
    assert p.returncode == 0, p.stderr
    t = json.loads((tmp_path / "stop" / "summary.json").read_text())
    assert t["steps"] == t["clot"]["first_embolus"]["step"] == emb[0]["step"]
    assert t["clot"]["debris_formed"] == sum(e["step"] <= emb[0]["step"] for e in deb)


def test_aggregate_counts_debris():
    rows = [dict(Re=100.0, factor=1.0, seed=k, detached=det, first_embolus_s=0.01 if det
                 else "", first_snap_s=0.005, emboli=int(det), debris=nd, max_stretch=2.0,
                 first_wall_contact_s=wall)
            for k, (det, nd, wall) in enumerate([(True, 4, ""), (False, 3, 0.2),
                                                 (False, 0, 0.3)])]
    (c,) = D.aggregate(rows)
    assert c["p_detach"] == pytest.approx(1 / 3) and c["mean_debris"] == pytest.approx(7 / 3)
    assert c["mean_emboli"] == pytest.approx(1 / 3) and c["wall_contacts"] == 2


def test_sweep_row_gives_the_first_time_a_bead_was_on_a_wall(tmp_path):
    # a stopped run (no summary): its sweep row reads diagnostics.csv for the largest
    # stretch and the first step with a boundary bead on a wall
    (tmp_path / "events.json").write_text("[]")
    rows = ["step,t,t_phys,max_stretch,beads_on_wall",
            "1,0.1,0.002,1.5,0", "2,0.2,0.004,2.5,0", "3,0.3,0.006,2.0,2", "4,0.4,0.008,1.0,1"]
    (tmp_path / "diagnostics.csv").write_text("\n".join(rows) + "\n")
    row = D.run_record(tmp_path, None)
    assert row["first_wall_contact_s"] == 0.006 and row["max_stretch"] == 2.5
    (tmp_path / "diagnostics.csv").write_text("\n".join(rows[:3]) + "\n")
    assert D.run_record(tmp_path, None)["first_wall_contact_s"] == ""


def _pieces(run):
    return [(e["event"], e["step"], e["beads"], e["area"], e.get("embolus"))
            for e in json.loads((run / "events.json").read_text())
            if e["event"] in ("fragment", "debris", "embolus_exit", "debris_exit")]


def test_restart_keeps_emboli_and_debris(tmp_path):
    """Stopped between the first debris (step 133) and the first embolus, then
    continued: the same pieces (kind, step, beads, size) and counts as a run never
    interrupted.  (That the whole run is bit for bit is tests/test_restart.py's.)"""
    args = ["run", "clot_quick", "time.steps=240", *SHEDS]
    full, part = tmp_path / "full", tmp_path / "part"
    assert run_cli(args + ["--out", full]).returncode == 0
    p = run_cli(args + ["--out", part, "--stop-after", "150"])
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    import h5py
    with h5py.File(part / "checkpoint.h5") as f:   # the records went into the checkpoint
        st = {k: json.loads(v) for k, v in f["clot"].attrs.items()}
    assert any(e["event"] == "debris" for e in st["events"]) and "debris_exited" in st
    p = run_cli(["run", "--restart", part, "--quiet"])
    assert p.returncode == 0, p.stderr
    assert _pieces(full) == _pieces(part)
    a, b = (json.loads((d / "summary.json").read_text())["clot"] for d in (full, part))
    for k in ("emboli_formed", "emboli_exited", "debris_formed", "debris_exited",
              "debris_area", "emboli_area", "first_debris", "first_embolus"):
        assert a[k] == b[k], k
    assert a["debris_formed"] >= 1 and a["emboli_formed"] >= 1
