"""Time `make run`'s command (run + figures + clot.gif) and write docs/default_run.md.

Runs exactly the two commands of the Makefile's run target on 2 ranks (the default scene,
clot_petsc.cli.DEFAULT_SCENE, into results/<scene>), times the whole and each part, and
copies the run's summary numbers, snapshots.png, clot.gif, wall_shear_stress.png,
adhesion.png, bonds_emboli.png and stress.png into docs/figures/ (default_*), so that every number
README.md quotes is in a committed file.

    .venv/bin/python bench/default_run.py              # the default run only
    .venv/bin/python bench/default_run.py --refined    # and the scene at twice the grid
"""
import csv
import json
import platform
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
from clot_petsc.cli import DEFAULT_SCENE  # noqa: E402

PY = str(ROOT / ".venv/bin/python")
OUT = ROOT / "results" / DEFAULT_SCENE
FIGS = ("snapshots.png", "clot.gif", "wall_shear_stress.png", "adhesion.png",
        "bonds_emboli.png", "stress.png")


def timed(cmd):
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def refined(nx=750, ny=100):
    """The default scene at twice the grid (2 ranks, until its first embolus): its
    summary's clot part, and the wall seconds."""
    out = ROOT / "results" / f"{DEFAULT_SCENE}_{nx}x{ny}"
    t = timed([str(ROOT / "run/mpiexec"), "-n", "2", PY, "-m", "clot_petsc", "run",
               DEFAULT_SCENE, f"domain.nx={nx}", f"domain.ny={ny}", "output.plots=false",
               "--out", str(out), "--overwrite", "--quiet"])
    return json.loads((out / "summary.json").read_text())["clot"], t, f"{nx} x {ny}"


def refined_lines(c, ref):
    """The lines comparing the default grid's events (``c``, the summary's clot part)
    with the refined run's (``ref``: :func:`refined`'s result, or None)."""
    if ref is None:
        return ["Times of the first snap and embolus are for this grid (375 x 50, "
                "h = 0.12 mm); `bench/default_run.py --refined` measures them at twice "
                "the resolution.", ""]
    r, t, grid = ref
    def rel(name):
        a, b = c[name], r[name]
        if not (a and b):
            return "-"
        d = 100 * (a["t_phys_s"] - b["t_phys_s"]) / b["t_phys_s"]
        return f"{b['t_phys_s'] * 1e3:.1f} ms ({d:+.1f} % here)"
    beads = ", ".join(str(b) for b in r["emboli_beads"]) or "-"
    return [f"The same scene at {grid} (h = 0.06 mm, 2 ranks, {t:.0f} s), the 'refined' "
            f"run: first snap {rel('first_snap')}, first embolus {rel('first_embolus')} "
            f"({beads} beads), {r['debris_formed']} debris before it.", ""]


def main():
    run = [str(ROOT / "run/mpiexec"), "-n", "2", PY, "-m", "clot_petsc", "run",
           DEFAULT_SCENE, "output.plots=false", "--out", str(OUT), "--overwrite", "--quiet"]
    plot = [PY, "-m", "clot_petsc", "plot", str(OUT), "--gif"]
    ref = refined() if "--refined" in sys.argv[1:] else None
    t_run = timed(run)
    t_plot = timed(plot)
    s = json.loads((OUT / "summary.json").read_text())
    c = s["clot"]
    ev = json.loads((OUT / "events.json").read_text())
    emb = [e for e in ev if e["event"] == "fragment" and e.get("embolus")]
    with open(OUT / "diagnostics.csv") as f:
        rows = list(csv.DictReader(f))
    def mag(r, name="wall_load"):   # the clot's load on the wall, or the anchors' share
        return (float(r[f"{name}_x_N_per_m"]) ** 2 + float(r[f"{name}_y_N_per_m"]) ** 2) ** 0.5
    f_start = mag(rows[0])          # the impulsive start of the inflow
    # the adhesion as the first piece leaves: an embolus, else debris (none: the last step)
    first = c["first_embolus"] or c.get("first_debris")
    r_emb = next((r for r in rows if first and int(r["step"]) == first["step"]), rows[-1])
    f_emb, a_emb = mag(r_emb), mag(r_emb, "adhesion")
    what = ("the first embolus" if c["first_embolus"] else
            "the first debris" if first else "the last step")

    def when(e):
        return f"step {e['step']}, t = {e['t_phys_s'] * 1e3:.1f} ms" if e else "none"
    with open(OUT / "wall_shear_stress.csv") as f:
        w = list(csv.DictReader(f))
    tau_in = float(w[0]["tau_lower_Pa"])
    tau_max = max(float(r["tau_lower_Pa"]) for r in w)
    scene = (OUT / "scene.toml").read_text()
    depth_um = 1e6 / float(next(ln.split("=")[1] for ln in scene.splitlines()
                                if ln.startswith("stiffness_factor")))
    res = tomllib.loads(scene)            # the resolved scene's physical keys
    mu, U, H = (res["blood"]["viscosity_Pa_s"], res["flow"]["mean_velocity_m_s"],
                res["vessel"]["height_mm"] * 1e-3)
    figs = ROOT / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    for name in FIGS:
        shutil.copyfile(OUT / name, figs / f"default_{name}")
    lines = [
        "# The default run (`make run`)",
        "",
        f"Written by `bench/default_run.py` on {time.strftime('%Y-%m-%d')} "
        f"({platform.node() or 'this machine'}, {len(__import__('os').sched_getaffinity(0))} "
        "cores, shared with other jobs: times vary by up to 2x).  Scene "
        f"`{DEFAULT_SCENE}` (src/clot_petsc/scenes/{DEFAULT_SCENE}.toml), 2 ranks.",
        "",
        "| what | value |",
        "|---|---|",
        f"| `make run`'s two commands, total | {t_run + t_plot:.1f} s |",
        f"| the run (mpiexec -n 2) | {t_run:.1f} s ({s['wall_seconds']:.1f} s in the time loop) |",
        f"| figures and clot.gif (`plot --gif`) | {t_plot:.1f} s |",
        f"| steps run | {s['steps']} (ended early: {s['ended_early'] or 'no'}) |",
        f"| physical time simulated | {float(rows[-1]['t_phys']):.4g} s |",
        f"| first bond snap | step {c['first_snap']['step']}, "
        f"t = {c['first_snap']['t_phys_s'] * 1e3:.1f} ms |",
        f"| first embolus (a free piece of at least {c['embolus_min_area_mm2']:.3g} mm^2) | "
        f"{when(c['first_embolus'])} |",
        f"| emboli formed | {c['emboli_formed']} (beads each: "
        f"{', '.join(str(e['beads']) for e in emb) or '-'}; area each: "
        f"{', '.join(f'{a:.3g}' for a in c['emboli_area_mm2']) or '-'} mm^2) |",
        f"| debris formed (smaller free pieces) | {c['debris_formed']} ({c['debris_beads']} "
        f"beads, {c['debris_area_mm2']:.3g} mm^2 in all; first: {when(c['first_debris'])}) |",
        f"| bonds | {c['bonds_initial']} at start, {c['bonds_alive']} at the end |",
        f"| the clot's load on the wall at {what} (its adhesion: diagnostics.csv "
        f"`wall_load_*`, docs/model.md) | {f_emb:.3g} N per m of depth = "
        f"{f_emb * depth_um:.3g} uN for the clot's depth of {depth_um:.3g} um |",
        f"| of which its anchors hold (`adhesion_*`; the fluid inside the clot presses on "
        f"the wall under it with the rest) | {a_emb:.3g} N per m of depth |",
        f"| the clot's load on the wall at the first step (the inflow starts impulsively) | "
        f"{f_start:.3g} N per m of depth |",
        f"| the largest load on the wall over the run (summary.json) | "
        f"{c['max_wall_load_N_per_m']:.3g} N per m of depth |",
        f"| wall shear stress at the inflow (Poiseuille: 6 mu U / H = "
        f"{6 * mu * U / H:.3g} Pa) | "
        f"{tau_in:.3g} Pa |",
        f"| largest wall shear stress on the clot's wall (any saved step) | {tau_max:.3g} Pa |",
        f"| the clot's stress at {what}: von Mises of the mean, largest von Mises of a "
        f"triangle | {float(r_emb['stress_mean_von_mises_Pa']):.3g} Pa, "
        f"{float(r_emb['stress_max_von_mises_Pa']):.3g} Pa |",
        f"| the clot's largest triangle stress (von Mises, any step), largest bond strain | "
        f"{c['max_stress_von_mises_Pa']:.3g} Pa, {c['max_bond_strain']:.3g} |",
        "",
        *refined_lines(c, ref),
        "## Why this scene",
        "",
        "A 6 mm vessel (common-carotid size), 45 mm long, blood (1060 kg/m^3, 3.5 mPa s) "
        "at a steady mean velocity of 0.25 m/s entering as a parabola (Re 454; within the "
        "carotid's cycle-mean range of 0.2-0.4 m/s), and a semi-elliptic clot 3 mm long and "
        "1.5 mm high of E = 12 Pa, eta_E = 0.24 Pa s (retardation time 20 ms) whose bonds "
        "break at a stretch of 2.5 (crosslinked fibrin fibres rupture at 2.5 times their "
        "length, uncrosslinked ones at 3.3: Liu et al. 2010, J Thromb Haemost 8:1030).  The "
        "modulus is at the very soft end, below the 0.1-1 kPa of fibrin gels at "
        "physiological fibrinogen: chosen so that the run shows a piece breaking away within "
        "a laptop minute.  An embolus is a free piece of at least the physical default "
        "0.0314 mm^2 (a 0.2 mm disc, docs/scenes.md 'Emboli and debris'): several beads, "
        "never a single one on this network.",
        "",
        "The clot's immersed-boundary markers are the converged settings of the detachment "
        "study (docs/benchmarks/snap_convergence.md): at most half a cell apart and at least "
        "four to a boundary edge, the edges from the clot's feet to the wall included "
        "(`clot.marker_spacing = 0.5`, `clot.markers_per_edge = 4`, the defaults).  The "
        "grid is the thesis's cell, for looking: the comparison above with twice the "
        "resolution says how far its event times are from converged (the coarse grid "
        "erodes this clot faster at these Reynolds numbers).",
        "",
        "The steady mean velocity, not the carotid waveform, because the waveform's systolic "
        "peak (3.3 x the mean) would cut the step 3.3-fold.  `time.scheme = ab2cn` because "
        "the Chorin scheme blew up in the clot's wake at these Re.  The vessel is 45 mm, not "
        "30, so that the wake does not reach the outflow within the run.  "
        "`clot.stop_at_emboli = 1` ends the run at the first embolus to keep `make run` "
        "within a minute.",
        "",
        "![snapshots](figures/default_snapshots.png)",
        "",
        "![clot.gif](figures/default_clot.gif)",
        "",
        "![wall shear stress](figures/default_wall_shear_stress.png)",
        "",
        "![adhesion](figures/default_adhesion.png) ![bonds](figures/default_bonds_emboli.png)",
        "",
        "![stress](figures/default_stress.png)",
        "",
    ]
    (ROOT / "docs" / "default_run.md").write_text("\n".join(lines))
    print("\n".join(lines[5:20]))


if __name__ == "__main__":
    main()
