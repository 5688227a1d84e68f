"""The stability suite at reduced size: extremes of Re, stiffness, dt, grid and marker
density.  Every case must end clean, refused up front, or stopped with a diagnostic."""
import pytest

from clot_petsc.stability import classify

CASES = [
    # (scene, overrides, steps, allowed outcomes)
    ("channel_quick", ["flow.Re=1"], 100, {"clean"}),
    ("channel_quick", ["flow.Re=2000", "flow.inflow=poiseuille"], 300, {"clean", "stopped"}),
    ("channel_quick", ["flow.Re=2000", "flow.inflow=poiseuille", "time.dt=0.05"], 100,
     {"clean", "stopped"}),
    ("channel_quick", ["time.dt=0.2"], 100, {"refused"}),           # beyond the CFL limit
    ("channel_quick", ["time.dt=0.2", "time.check_stability=false"], 200, {"stopped"}),
    ("channel_quick", ["domain.nx=240", "domain.ny=48", "flow.Re=2000",
                       "flow.inflow=poiseuille"], 100, {"clean", "stopped"}),
    ("clot_quick", ["clot.stiffness_factor=1e2", "flow.Re=1"], 100, {"clean"}),
    ("clot_quick", ["clot.stiffness_factor=1e6", "flow.Re=2000", "flow.inflow=poiseuille"],
     100, {"clean", "stopped"}),
    ("clot_quick", ["clot.stiffness_factor=1e6", "flow.Re=2000", "clot.coupling=explicit"],
     100, {"stopped"}),
    # eta* grows like 1/Re: at Re 1 even factor 1e2 is far past the explicit limit
    ("clot_quick", ["clot.stiffness_factor=1e2", "flow.Re=1", "clot.coupling=explicit",
                    "flow.inflow=poiseuille"], 100, {"stopped"}),
    ("clot_quick", ["clot.n_boundary=12", "clot.marker_spacing=0",
                    "clot.markers_per_edge=1"], 100, {"refused"}),                                                   # sparse markers
    ("clot_quick", ["clot.n_boundary=12", "clot.marker_spacing=0.5"], 100,
     {"clean"}),                                       # sparse beads, dense markers
    ("clot_quick", ["clot.n_boundary=240", "flow.Re=100"], 100, {"clean"}),  # dense
    ("clot_quick", ["clot.stiffness_factor=1e2", "time.dt=1e-4"], 200, {"clean"}),
]


@pytest.mark.parametrize("scene,overrides,steps,allowed", CASES)
def test_extreme_case_ends_clean_refused_or_stopped(scene, overrides, steps, allowed):
    outcome, detail = classify(scene, overrides, steps)
    assert outcome != "garbage", detail
    assert outcome in allowed, (outcome, detail)
    if outcome == "refused":
        assert "limit" in detail["why"] or "need" in detail["why"]


def test_refusal_names_the_predicted_limit():
    outcome, detail = classify("channel_quick", ["time.dt=0.2"], 10)
    assert outcome == "refused" and "dt <= 0.0556" in detail["why"]
