"""The clot's load on the wall (wall_load.py): its three parts add up to what the flow
around the clot says it carries, on every step."""
import numpy as np
import pytest

from clot_petsc.coupling.schemes import make_coupling
from clot_petsc.grid.mac import MACGrid
from clot_petsc.scene import resolve
from clot_petsc.simulation import Simulation

QUIET = ["output.plots=false", "output.progress=0", "output.interval=0",
         "output.snapshots=[]"]


@pytest.mark.parametrize("kernel", ["peskin4", "cosine4", "peskin6", "roma3", "hat2"])
def test_wall_share_of_a_force_by_its_distance_from_the_wall(kernel):
    """A force on the no-slip wall goes to the wall whole, one away from it not at all;
    for the hat kernel a quarter cell up the shares follow by hand: the u face half a
    cell up takes 3/4, its image -1/4 (u odd), so the wall has 1/2; the v face a cell
    up takes 1/4, so the wall has 3/4."""
    g = MACGrid(2.0, 1.0, 40, 20)
    sc = make_coupling("explicit", g, "clot", 1e-3, kernel=kernel)
    ex, ey = np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    for X, share in (([0.5, 0.5], 0.0), ([1.0, 0.0], 1.0), ([1.5, 1.0], 1.0)):
        X = np.array([X])
        assert sc.wall_share(X, ex, 0) == pytest.approx([share, 0.0], abs=1e-13)
        assert sc.wall_share(X, ey, 0) == pytest.approx([0.0, share], abs=1e-13)
    X = np.array([[1.3, 0.25 * g.hy]])
    sx, sy = sc.wall_share(X, ex, 0)[0], sc.wall_share(X, ey, 0)[1]
    assert 0.3 < sx < 0.7 and 0.6 < sy < 0.8
    if kernel == "hat2":
        assert (sx, sy) == pytest.approx((0.5, 0.75), abs=1e-13)


def _check_every_step(scene, overrides, steps):
    """Run ``steps`` steps; on each compare the wall load (anchors + enclosed fluid on
    the feet + the kernel's wall share) with the momentum balance of the same box with
    the fluid's momentum change taken off.  Returns the worst misfits relative to the
    force on the fluid: with and without the enclosed fluid's part."""
    sim = Simulation(resolve(scene, QUIET + overrides))
    st, wl = sim.stepper, sim.wall_load
    tol = sim.scene["clot"]["balance_tol"]
    worst, without, boxes = 0.0, 0.0, set()
    for _ in range(steps):
        prev = (st.u.copy(), st.v.copy())
        sim.step()
        h = sim.clot.history[-1]
        tf = st.t - (st.dt if st.scheme == "chorin" else 0.5 * st.dt)
        exact, feet = wl.probe(st.u, st.v, st.p, st.inflow.driving(tf), prev)
        boxes.add(wl.probe.box.extent)
        wall = np.array([h["wall_load_x"], h["wall_load_y"]])
        parts = np.array([h["adhesion_x"] + h["image_x"], h["adhesion_y"] + h["image_y"]])
        assert np.allclose(wall, parts + [h["enclosed_x"], h["enclosed_y"]], rtol=1e-12)
        assert np.allclose(feet, [h["enclosed_x"], h["enclosed_y"]], rtol=1e-12)
        F = np.hypot(h["force_x"], h["force_y"])
        worst = max(worst, np.abs(wall - exact).max() / F)
        without = max(without, np.abs(parts - exact).max() / F)
    return worst, without, tol, boxes


def test_wall_load_is_the_load_the_flow_carries_on_every_step():
    """The stiff thesis clot in developed flow with the default markers: the wall load
    differs from the box's exact balance by at most the force balance's tolerance (the
    anchors' force against the force the fluid received) and a little of the time
    levels' mismatch; without the enclosed fluid's force on the feet it misses by far
    more (that fluid carries the suction of the leak onto the wall)."""
    worst, without, tol, _ = _check_every_step(
        "thesis_re346_f1e5", ["domain.nx=125", "domain.ny=25", "flow.inflow=poiseuille",
                              "clot.marker_spacing=0.5", "clot.markers_per_edge=4"], 150)
    assert worst < tol + 2e-3
    assert without > 20 * (tol + 2e-3)


def test_wall_load_of_a_porous_clot_on_every_step():
    """The porous surface at the literature's permeability (a slip too small to relax
    the leak's suction): the force balance, and with it the wall load, holds on every
    step there too (the chord corrections of the end-of-step force, folded through the
    slip)."""
    worst, without, tol, _ = _check_every_step(
        "thesis_re346_f1e5", ["domain.nx=125", "domain.ny=25", "flow.inflow=poiseuille",
                              "clot.surface=porous"], 150)
    assert worst < tol + 2e-3
    assert without > 20 * (tol + 2e-3)


def test_wall_load_follows_a_soft_clot_that_bends_out_of_its_first_box():
    """The default scene's soft clot bends downstream beyond the box its rest shape
    needs; the box follows it and the balance still closes on every step, snaps
    included."""
    worst, _, tol, boxes = _check_every_step("carotid_soft_clot", [], 200)
    assert len(boxes) > 1
    assert worst < tol + 3e-3


def test_the_box_keeps_within_the_channel_on_a_coarse_grid():
    """On 50 x 10 the clot's box, rounded outward to whole multiples of four cells, would
    reach the inflow: it stops two cells from it instead (and its sides land on cell
    boundaries despite round-off), so the wall load is measured from the first step."""
    sim = Simulation(resolve("clot_quick", QUIET + [
        "domain.nx=50", "domain.ny=10", "clot.n_boundary=30", "time.dt=5e-3",
        "flow.inflow=poiseuille"]))
    for _ in range(3):
        sim.step()
    h = sim.clot.history[-1]
    assert sim.wall_load.probe is not None
    assert sim.wall_load.probe.box.i0 >= 2
    assert np.isfinite([h["wall_load_x"], h["wall_load_y"], h["transmitted_x"]]).all()


def test_summary_peaks_skip_steps_without_a_measurement():
    from clot_petsc.wall_load import summary
    rows = [dict(wall_load_x_N_per_m=x, wall_load_y_N_per_m=y)
            for x, y in ((1.0, -2.0), (np.nan, np.nan), (3.0, 4.0))]
    assert summary(rows) == dict(max_wall_load_N_per_m=5.0, max_wall_load_x_N_per_m=3.0,
                                 max_wall_load_y_N_per_m=4.0)
    assert summary(rows[1:2]) == {} and summary([{}]) == {}
