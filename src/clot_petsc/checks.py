"""``check``: the resolved scene, stability estimates and a memory estimate; runs nothing."""
from __future__ import annotations

from .scene import to_toml


def estimates(scene):
    """Predicted limits and costs of a scene, as a dict of numbers."""
    d, fl, tm = scene["domain"], scene["flow"], scene["time"]
    hx, hy = d["lx"] / d["nx"], d["ly"] / d["ny"]
    umax = 1.5 * fl["mean_speed"] * (1.0 + fl["pulse_amplitude"])  # Poiseuille peak
    cfl = tm["dt"] * umax / min(hx, hy)
    n = d["nx"] * d["ny"]
    # ~20 grid vectors, 9 assembled matrices of <= 5 nonzeros a row (12 bytes each)
    mem = n * (20 * 8 + 9 * 5 * 12)
    return {"hx": hx, "hy": hy, "cell_reynolds": fl["Re"] * umax * max(hx, hy),
            "advective_cfl": cfl, "dt_advective_limit": min(hx, hy) / umax,
            "memory_bytes": mem}


def report(scene):
    e = estimates(scene)
    lines = [to_toml(scene).rstrip(), "", "# estimates"]
    lines.append(f"# advective CFL at the Poiseuille peak: {e['advective_cfl']:.3f} "
                 f"(dt limit {e['dt_advective_limit']:.3g}; the viscous terms are implicit)")
    lines.append(f"# cell Reynolds number: {e['cell_reynolds']:.3g}"
                 + ("  (> 2: central advection may oscillate; flow.upwind adds damping)"
                    if e["cell_reynolds"] > 2 else ""))
    lines.append(f"# memory: about {e['memory_bytes'] / 2**20:.1f} MiB in total")
    if e["advective_cfl"] > 1.0:
        lines.append("# WARNING: dt exceeds the advective limit; the run will likely blow up")
    return "\n".join(lines)
