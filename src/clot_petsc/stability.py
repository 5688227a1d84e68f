"""The stability suite: every extreme case must end clean, refused, or stopped -- never as
silent garbage (``tests/test_stability_suite.py`` runs a reduced set in CI,
``bench/stability_map.py`` the full map).

A case is a built-in scene plus overrides.  Outcomes:

``clean``    ran all its steps: every field finite, kinetic energy within the bound that
             the health check enforces, divergence at solver tolerance, SNES residuals
             below tolerance;
``refused``  stopped before running by a one-line scene error (the predicted limit:
             advective CFL, marker spacing, fit in the channel);
``stopped``  stopped while running with a diagnostic (blow-up, solver failure).
Anything else -- a run that finishes with NaN, a huge energy or a divergence far above
tolerance -- is ``garbage``, and the suite fails on it.
"""
from __future__ import annotations

import math

import numpy as np

from . import scene as sc
from .checks import enforce
from .errors import SceneError, SimulationError


def classify(scene_name, overrides, steps):
    """(outcome, detail dict) of one case run in-process for ``steps`` steps."""
    from .simulation import Simulation
    try:
        scene = sc.resolve(scene_name, list(overrides) + [f"time.steps={steps}"])
        enforce(scene, lambda msg: None)
        sim = Simulation(scene)
    except (SceneError, ValueError) as exc:
        return "refused", {"why": str(exc)}
    try:
        for n in range(steps):
            sim.step()
            if n % 10 == 9 or n == steps - 1:
                sim.check_health()
    except SimulationError as exc:
        return "stopped", {"why": str(exc), "step": sim.stepper.step_count}
    except Exception as exc:  # anything else is a failure to report, not a diagnostic
        return "garbage", {"why": f"unexpected {type(exc).__name__}: {exc}",
                           "step": sim.stepper.step_count}
    st, g = sim.stepper, sim.grid
    div = float(sim.grid.comm.tompi4py().allreduce(np.abs(st.divergence()).max(),
                                                   op=_max()))
    u = np.concatenate([g.owned_array(st.u).ravel(), g.owned_array(st.v).ravel()])
    detail = {"kinetic_energy": getattr(sim, "kinetic_energy", math.nan),
              "max_divergence": div, "max_speed": float(np.abs(u).max())}
    ok = np.all(np.isfinite(u)) and div < 1e-6
    if sim.clot is not None:
        h = sim.clot.history
        detail["max_stretch"] = max(r["max_stretch"] for r in h)
        ok = ok and all(r["snes_residual"] <= r["snes_tolerance"] for r in h)
    return ("clean" if ok else "garbage"), detail


def _max():
    from mpi4py import MPI
    return MPI.MAX
