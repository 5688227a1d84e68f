"""Stability and cost estimates of a scene, for ``check`` and for the start of a run.

* Advective CFL at the peak of the inflow profile: the advection terms are explicit, so a
  step above CFL 1 is refused before anything runs (``time.check_stability = false``
  lets it through, for studies of the instability itself).
* The explicit (thesis) clot coupling's dashpot limit, MODEL.md section 8:
  eta_c = 2 h^2 / (C dt).  ``C_DASHPOT`` is calibrated on the measured onset
  (docs/benchmarks/coupling_stability.md: stable at eta* = 2.85, unstable at 9.5 with
  h = 0.02, dt = 1e-3), taking the stable side, so the prediction errs towards caution.
  The explicit coupling past this limit gets a warning with the numbers (it is kept to
  reproduce the thesis); the default implicit coupling has no such limit.
* Viscosity is implicit in both schemes: no diffusive limit.
"""
from __future__ import annotations

from .errors import SceneError
from .scene import boundary_spacing, to_toml

#: C of eta_c = 2 h^2 / (C dt), from the measured onset (see module docstring)
C_DASHPOT = 0.28


def estimates(scene):
    """Predicted limits and costs of a scene, as a dict of numbers."""
    d, fl, tm = scene["domain"], scene["flow"], scene["time"]
    hx, hy = d["lx"] / d["nx"], d["ly"] / d["ny"]
    h = min(hx, hy)
    peak = {"uniform": 1.0}.get(fl["inflow"], 1.5)  # Poiseuille peak / mean
    umax = peak * fl["mean_speed"] * (1.0 + fl["pulse_amplitude"])
    n = d["nx"] * d["ny"]
    # ~20 grid vectors, 9 assembled matrices of <= 5 nonzeros a row (12 bytes each)
    mem = n * (20 * 8 + 9 * 5 * 12)
    e = {"hx": hx, "hy": hy, "cell_reynolds": fl["Re"] * umax * max(hx, hy),
         "advective_cfl": tm["dt"] * umax / h, "dt_advective_limit": h / umax,
         "memory_bytes": mem}
    c = scene["clot"]
    if c["enabled"]:
        from .units import Scales
        u = scene["units"]
        sc = Scales.from_reynolds(fl["Re"], rho=u["rho"], mu=u["mu"], D=u["D"], Q=u["Q"],
                                  kappa=u["kappa"], eta=u["eta"])
        f = c["stiffness_factor"]
        eta_c = 2.0 * h * h / (C_DASHPOT * tm["dt"])
        ds = boundary_spacing(c)
        nb = c["n_boundary"]
        # dense marker-space matrices (N, K_eff, LU of I + N C): 3 of (2 nb)^2 doubles
        e.update(kappa_star=sc.kappa_star(f), eta_star=sc.eta_star(f), eta_explicit_limit=eta_c,
                 factor_explicit_limit=eta_c / sc.eta_star(1.0), time_scale_s=sc.T,
                 marker_spacing_over_h=(ds / h) if ds else None,
                 memory_bytes=mem + 3 * (2 * nb) ** 2 * 8)
    return e


def enforce(scene, warn):
    """Refuse a scene whose step breaks the advective limit; warn on an unstable
    explicit coupling.  ``warn(msg)`` reports a warning (rank 0 logs it)."""
    e = estimates(scene)
    if scene["time"]["check_stability"] and e["advective_cfl"] > 1.0:
        raise SceneError(f"time.dt = {scene['time']['dt']:g}: advective CFL "
                         f"{e['advective_cfl']:.2f} > 1 at the inflow peak; the limit is "
                         f"dt <= {e['dt_advective_limit']:.3g} (set time.check_stability = "
                         "false to run anyway)")
    c = scene["clot"]
    if c["enabled"] and c["coupling"] == "explicit" and e["eta_star"] > e["eta_explicit_limit"]:
        warn(f"clot_petsc: explicit coupling with eta* = {e['eta_star']:.3g} beyond its "
             f"predicted limit {e['eta_explicit_limit']:.3g} (factor "
             f"{e['factor_explicit_limit']:.3g}); expect a blow-up within a few steps; "
             "clot.coupling = 'implicit' has no such limit")
    return e


def report(scene):
    e = estimates(scene)
    lines = [to_toml(scene).rstrip(), "", "# estimates"]
    lines.append(f"# advective CFL at the inflow peak: {e['advective_cfl']:.3f} "
                 f"(dt limit {e['dt_advective_limit']:.3g}; the viscous terms are implicit)")
    lines.append(f"# cell Reynolds number: {e['cell_reynolds']:.3g}"
                 + ("  (> 2: central advection may oscillate; flow.upwind adds damping)"
                    if e["cell_reynolds"] > 2 else ""))
    if "eta_star" in e:
        lines.append(f"# clot: kappa* = {e['kappa_star']:.4g}, eta* = {e['eta_star']:.4g}; "
                     f"time scale T = {e['time_scale_s']:.4g} s, the run covers "
                     f"{scene['time']['steps'] * scene['time']['dt'] * e['time_scale_s']:.4g}"
                     " s of physical time")
        lines.append(f"# explicit-coupling dashpot limit eta* < {e['eta_explicit_limit']:.3g} "
                     f"(stiffness factor < {e['factor_explicit_limit']:.3g}); coupling "
                     f"'{scene['clot']['coupling']}'"
                     + (" -> UNSTABLE" if scene["clot"]["coupling"] == "explicit" and
                        e["eta_star"] > e["eta_explicit_limit"] else ""))
        if e["marker_spacing_over_h"]:
            lines.append(f"# boundary bead spacing / h = {e['marker_spacing_over_h']:.2f}")
    lines.append(f"# memory: about {e['memory_bytes'] / 2**20:.1f} MiB in total")
    if e["advective_cfl"] > 1.0:
        lines.append("# WARNING: dt exceeds the advective limit; `run` refuses it")
    return "\n".join(lines)
