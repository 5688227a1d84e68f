"""``sweep``: many scenes (or one scene over a grid of values) as one job, then compared.

Cases are the built-in scenes or files named (shell-style patterns match built-in names:
``'thesis_*'`` is the eight thesis cases) times the product of the ``--vary key=a,b,...``
lists.  They run one after another on all ranks of the job, each into its own folder
``OUT/<case>/`` with the usual results; a case whose ``summary.json`` says it finished is
skipped, so a killed sweep resubmitted picks up where it stopped and never redoes a
finished case.  A case that blows up is a result ("stopped: ..."), not the end of the
sweep.  At the end rank 0 writes ``sweep.csv``, ``sweep.md`` and the comparison figures
``sweep_panels.png`` (final clot over |u| for every case, laid out Re x stiffness when
those vary) and ``sweep_speed.png`` (mean boundary-bead speed against physical time).
"""
from __future__ import annotations

import csv
import fnmatch
import itertools
import json
from pathlib import Path

from . import scene as sc
from .errors import SceneError, SimulationError
from .io.console import log


def expand_scenes(names):
    """Scene names/paths, with patterns matched against the built-in scene names."""
    builtin = [n for n, _ in sc.builtin_scenes()]
    out = []
    for name in names:
        if any(ch in name for ch in "*?["):
            hits = fnmatch.filter(builtin, name)
            if not hits:
                raise SceneError(f"sweep: pattern {name!r} matches no built-in scene")
            out += sorted(hits)
        else:
            out.append(name)
    return out


def parse_vary(items):
    """``key=a,b,c`` -> (key, [text values]) for each item."""
    grid = []
    for it in items:
        if "=" not in it:
            raise SceneError(f"sweep --vary {it!r}: expected key=value1,value2,...")
        key, vals = it.split("=", 1)
        values = [v for v in vals.split(",") if v != ""]
        if not values:
            raise SceneError(f"sweep --vary {key}: no values given")
        grid.append((key, values))
    return grid


def cases(scenes, vary, overrides):
    """(case name, resolved scene) for every scene x combination of varied values."""
    grid = parse_vary(vary)
    out = []
    for name in expand_scenes(scenes):
        for combo in itertools.product(*[v for _, v in grid]):
            extra = [f"{k}={v}" for (k, _), v in zip(grid, combo)]
            scene = sc.resolve(name, list(overrides) + extra)
            tag = "".join(f"__{k.split('.')[-1]}-{v}" for (k, _), v in zip(grid, combo))
            out.append((scene["scene"]["name"] + tag, scene))
    names = [c for c, _ in out]
    if len(set(names)) != len(names):
        raise SceneError("sweep: two cases would share a folder; give distinct scenes")
    return out


def finished(case_dir):
    s = Path(case_dir) / "summary.json"
    if not s.exists():
        return None
    d = json.loads(s.read_text())
    return d if not d.get("interrupted") else None


def run_sweep(scenes, vary, overrides, outdir, rank, only=None, collect=False):
    """Run every case not yet finished; then tabulate and plot (rank 0).

    ``only`` runs just that case index (one task of a job array) and tabulates nothing;
    ``collect`` runs nothing and tabulates what has finished.
    """
    from .simulation import Simulation
    out = Path(outdir)
    from .checks import enforce
    todo = cases(scenes, vary, overrides)  # all validated before anything runs
    for _, scene in todo:
        enforce(scene, log.warning)
    if only is not None:
        if not 0 <= only < len(todo):
            raise SceneError(f"sweep --case {only}: the sweep has cases 0..{len(todo) - 1}")
        todo = [todo[only]]
    rows = []
    for name, scene in todo:
        if collect:
            done = finished(out / name)
            if done is None and (out / name / "stopped.txt").exists():
                done = {"stopped": (out / name / "stopped.txt").read_text().strip()}
            rows.append(_row(name, scene, done or {"stopped": "not run yet"}))
            continue
        d = out / name
        done = finished(d)
        if done is not None:
            log.info(f"sweep: {name}: finished earlier, kept")
        else:
            log.info(f"sweep: {name}: running")
            scene["output"]["plots"] = True
            try:
                done = Simulation(scene).run(d)
            except SimulationError as exc:
                done = {"stopped": str(exc)}
                if rank == 0:
                    d.mkdir(parents=True, exist_ok=True)
                    (d / "stopped.txt").write_text(str(exc) + "\n")
        rows.append(_row(name, scene, done))
    if rank == 0 and only is None:
        out.mkdir(parents=True, exist_ok=True)
        _write_table(out, rows)
        from .io.plots import sweep_figures
        sweep_figures(out, rows)
    return rows


def _row(name, scene, s):
    r = {"case": name, "Re": scene["flow"]["Re"],
         "factor": scene["clot"]["stiffness_factor"] if scene["clot"]["enabled"] else "",
         "coupling": scene["clot"]["coupling"] if scene["clot"]["enabled"] else "",
         "steps": s.get("steps", ""), "stopped": s.get("stopped", "")}
    c = s.get("clot")
    if c:
        snap, emb = c["first_snap"], c["first_embolus"]
        r.update(t_phys_end_s=s["t"] * c["time_scale_s"],
                 first_snap_step=snap["step"] if snap else "",
                 first_snap_s=snap["t_phys_s"] if snap else "",
                 first_embolus_step=emb["step"] if emb else "",
                 first_embolus_s=emb["t_phys_s"] if emb else "",
                 emboli=c["emboli_formed"], bonds=f"{c['bonds_alive']}/{c['bonds_initial']}",
                 max_stretch=c["max_stretch"], detached=bool(c["emboli_formed"]))
    return r


def _write_table(out, rows):
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    tmp = out / "sweep.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(out / "sweep.csv")
    cols = ["case", "Re", "factor", "coupling", "steps", "t_phys_end_s", "first_snap_step",
            "first_snap_s", "first_embolus_step", "first_embolus_s", "emboli", "bonds",
            "max_stretch", "stopped"]

    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    tmp = out / "sweep.md.tmp"
    tmp.write_text("# Sweep\n\n" + "\n".join(lines) + "\n")
    tmp.replace(out / "sweep.md")
