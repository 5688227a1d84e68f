"""The detachment map: what each run of a sweep did to its clot, aggregated over seeds,
and the bisection for a critical Re or stiffness factor.

* :func:`emboli_formed` reads a run's event log and returns the emboli formed (bead
  count, size, time): the free pieces of at least ``clot.embolus_min_area``, each logged
  once, when it broke off; :func:`debris_formed` returns the smaller free pieces (eroded
  debris: single beads and tiny pieces shed from the surface) the same way.
* :func:`aggregate` groups the rows of a sweep by every varied key except the seed of the
  interior beads (``clot.seed``): per cell of Re x stiffness factor (x pulsatile amplitude,
  x whatever else varies) the runs, the fraction that detached, the median time to the
  first embolus over the runs that detached, and so on; :func:`write_tables` writes them
  as ``detachment.csv`` and ``detachment.md``.
* :func:`bisect` brackets the value of ``flow.Re`` or ``clot.stiffness_factor`` at which a
  clot goes from holding to detaching.  Every probe is an ordinary sweep case folder, so a
  killed bisection resumed reruns none of the probes it had finished.

A run is *detached* when at least one embolus formed; debris alone is no detachment.
A run that stopped (blew up) before
any embolus formed has no outcome and is left out of the fractions (counted as
``stopped``); one that stopped after an embolus formed did detach, and counts.
"""
from __future__ import annotations

import csv
import json
import math
import statistics
from collections import defaultdict
from pathlib import Path

from .errors import SceneError, SimulationError
from .io.atomic import write_csv

#: the columns a cell of the map is keyed by, where they vary (``clot.seed`` never is)
MAP_KEYS = ("scene", "Re", "factor", "amplitude", "coupling")


# --------------------------------------------------------------------------- one run
def emboli_formed(events):
    """The emboli of an event log, in the order they formed.

    Parameters
    ----------
    events : list of dict
        A run's ``events.json``.

    Returns
    -------
    list of dict
        ``{"beads", "area", "step", "t_phys_s"}`` per embolus formed, as it was when it
        formed.
    """
    # the clot model logs one event per piece that breaks off, when it breaks off
    # (ClotRecords.new_fragments): an embolus that splits adds its smaller piece, one
    # leaving the channel adds nothing
    return [_piece(e) for e in events if e["event"] == "fragment" and e.get("embolus")]


def debris_formed(events):
    """The debris of an event log (free pieces below the embolus size), in the order it
    formed: ``{"beads", "area", "step", "t_phys_s"}`` per piece, as for
    :func:`emboli_formed`."""
    return [_piece(e) for e in events if e["event"] == "debris"]


def _piece(e):
    return {"beads": int(e["beads"]), "area": float(e["area"]), "step": int(e["step"]),
            "t_phys_s": float(e["t_phys"])}


def run_record(case_dir, summary):
    """The clot's part of a sweep row, from a run's folder and summary.

    Emboli, debris and times come from ``events.json`` (also for a run that stopped, whose
    summary has no clot part); the largest stretch from the summary, else
    ``diagnostics.csv``; the first time a boundary bead was held by a wall
    (``first_wall_contact_s``, '' if none did; docs/model.md, 'Wall contact') from
    ``diagnostics.csv``.
    Returns ``{}`` for a run with no clot records.
    """
    d = Path(case_dir)
    c = (summary or {}).get("clot")
    ev_path = d / "events.json"
    if ev_path.exists():
        events = json.loads(ev_path.read_text())
    elif c is None:
        return {}
    else:
        events = []
    snaps = [e for e in events if e["event"] == "snap"]
    emb, deb = emboli_formed(events), debris_formed(events)
    rec = {"first_snap_step": snaps[0]["step"] if snaps else "",
           "first_snap_s": snaps[0]["t_phys"] if snaps else "",
           "first_embolus_step": emb[0]["step"] if emb else "",
           "first_embolus_s": emb[0]["t_phys_s"] if emb else "",
           "emboli": len(emb),
           "largest_embolus_beads": max((e["beads"] for e in emb), default=""),
           "emboli_beads": ";".join(str(e["beads"]) for e in emb),
           "emboli_area": ";".join(f"{e['area']:.6g}" for e in emb),
           "debris": len(deb),
           "debris_area": sum(e["area"] for e in deb),
           "first_debris_s": deb[0]["t_phys_s"] if deb else ""}
    diag = d / "diagnostics.csv"
    rows = []
    if diag.exists():
        with open(diag) as f:
            rows = list(csv.DictReader(f))
    rec["first_wall_contact_s"] = next((float(r["t_phys"]) for r in rows
                                        if float(r.get("beads_on_wall") or 0) > 0), "")
    if c is not None:
        rec.update(t_phys_end_s=summary["t"] * c["time_scale_s"],
                   bonds=f"{c['bonds_alive']}/{c['bonds_initial']}",
                   max_stretch=c["max_stretch"], detached=bool(emb))
    else:  # stopped: an embolus before the stop is an outcome, none is not
        if diag.exists():
            rec["max_stretch"] = max((float(r["max_stretch"]) for r in rows), default="")
        rec["detached"] = True if emb else ""
    return rec


# --------------------------------------------------------------------------- the map
def varies(rows):
    """Whether rows of clot runs differ in Re, stiffness factor or seed (a map to make)."""
    clot = [r for r in rows if r.get("factor", "") != ""]
    return len({(r["Re"], r["factor"], r.get("seed", "")) for r in clot}) > 1


def _median(xs):
    xs = [float(x) for x in xs if x != "" and x is not None]
    return statistics.median(xs) if xs else ""


def aggregate(rows, by=None):
    """Rows of single runs -> one record per cell of the map (every key but the seed).

    Parameters
    ----------
    rows : list of dict
        Sweep rows (:func:`clot_petsc.sweep.run_sweep`), with at least ``Re``, ``factor``,
        ``detached`` (True, False, or '' when unknown), ``first_embolus_s``,
        ``first_snap_s``, ``emboli``, ``max_stretch`` (and ``debris`` where known).
    by : list of str, optional
        Columns that key a cell.  Default: those of :data:`MAP_KEYS` present in the rows,
        plus every other column named like a scene key (``section.key``) except
        ``clot.seed``.

    Returns
    -------
    list of dict
        Sorted by the key columns.  ``runs`` all runs of the cell; ``stopped`` those with
        no outcome; ``detached`` how many detached; ``p_detach`` detached / (runs -
        stopped); ``median_first_embolus_s`` over the detached runs (``detached`` of them);
        ``snapped`` and ``median_first_snap_s`` over the runs where a bond snapped;
        ``mean_emboli`` and ``mean_debris`` (pieces below the embolus size) over the
        runs with an outcome; ``median_max_stretch`` over all; ``wall_contacts`` the runs
        in which a boundary bead reached a wall (``first_wall_contact_s``).
    """
    rows = [r for r in rows if r.get("factor", "") != ""]
    if by is None:
        present = {k for r in rows for k in r}
        by = [k for k in MAP_KEYS if k in present]
        by += sorted(k for k in present if "." in k and k != "clot.seed")
    cells = defaultdict(list)
    for r in rows:
        cells[tuple(r.get(k, "") for k in by)].append(r)
    out = []
    for key in sorted(cells, key=lambda t: tuple((isinstance(v, str), v) for v in t)):
        rs = cells[key]
        known = [r for r in rs if r.get("detached", "") != ""]
        det = [r for r in known if _truth(r["detached"])]
        snapped = [r for r in rs if r.get("first_snap_s", "") != ""]
        rec = dict(zip(by, key))
        rec.update(runs=len(rs), stopped=len(rs) - len(known), detached=len(det),
                   p_detach=len(det) / len(known) if known else "",
                   median_first_embolus_s=_median(r["first_embolus_s"] for r in det),
                   snapped=len(snapped),
                   median_first_snap_s=_median(r["first_snap_s"] for r in snapped),
                   mean_emboli=(statistics.fmean(float(r.get("emboli") or 0) for r in known)
                                if known else ""),
                   mean_debris=(statistics.fmean(float(r.get("debris") or 0) for r in known)
                                if known else ""),
                   median_max_stretch=_median(r.get("max_stretch", "") for r in rs),
                   wall_contacts=sum(r.get("first_wall_contact_s", "") not in ("", None)
                                     for r in rs))
        out.append(rec)
    return out


def _truth(v):
    return v is True or (isinstance(v, str) and v.lower() == "true")


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def write_tables(out, cells):
    """``detachment.csv`` and ``detachment.md`` in ``out``, each written then renamed."""
    out = Path(out)
    keys = list(cells[0]) if cells else ["Re", "factor"]
    # the Markdown table leaves out key columns that are the same in every cell
    stats = keys[keys.index("runs"):] if "runs" in keys else []
    shown = [k for k in keys if k in stats or k in ("Re", "factor")
             or len({c[k] for c in cells}) > 1]
    write_csv(out / "detachment.csv", cells, keys)
    lines = ["# Detachment map", "",
             "One row per cell (every varied key but the seed of the interior beads).  "
             "`p_detach`: runs where at least one embolus formed / runs with an outcome "
             "(`runs - stopped`: a run that blew up before any embolus has none).  "
             "`median_first_embolus_s`: physical seconds, over the `detached` runs; "
             "`median_first_snap_s` over the `snapped` runs; `mean_emboli` (free pieces "
             "of at least `clot.embolus_min_area`) and `mean_debris` (smaller free pieces: "
             "single beads and bits eroded from the surface, no detachment) over the runs "
             "with an outcome.", "",
             "| " + " | ".join(shown) + " |", "|" + "---|" * len(shown)]
    lines += ["| " + " | ".join(_fmt(c[k]) for k in shown) + " |" for c in cells]
    same = [f"{k} = {_fmt(cells[0][k])}" for k in keys if k not in shown] if cells else []
    if same:
        lines += ["", "In every cell: " + ", ".join(same) + "."]
    tmp = out / "detachment.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out / "detachment.md")


# --------------------------------------------------------------------------- bisection
#: keys a bisection may move, and how it splits a bracket
BISECT_KEYS = {"flow.Re": "arithmetic", "clot.stiffness_factor": "geometric"}


def parse_bisect(text):
    """``key=LO,HI`` -> (key, lo, hi), or a one-line SceneError."""
    if "=" not in text:
        raise SceneError(f"sweep --bisect {text!r}: expected KEY=LO,HI with KEY one of "
                         f"{', '.join(BISECT_KEYS)}")
    key, vals = text.split("=", 1)
    key = key.strip()
    if key not in BISECT_KEYS:
        raise SceneError(f"sweep --bisect {key}: can bisect only {', '.join(BISECT_KEYS)}")
    parts = vals.split(",")
    try:
        lo, hi = (float(p) for p in parts) if len(parts) == 2 else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
        raise SceneError(f"sweep --bisect {key}={vals}: expected two numbers LO,HI")
    if not 0 < lo < hi:
        raise SceneError(f"sweep --bisect {key}={vals}: need 0 < LO < HI")
    return key, lo, hi


def probe_text(v):
    """The text a probe value is passed (and its folder named) with: 6 significant digits,
    so that a resumed bisection computes the very same probes."""
    return f"{v:.6g}"


def split_points(lo, hi, n, spacing):
    """``n`` points that split (lo, hi) into n + 1 equal parts (in log for geometric)."""
    if spacing == "geometric":
        r = hi / lo
        return [lo * r ** ((k + 1) / (n + 1)) for k in range(n)]
    return [lo + (hi - lo) * (k + 1) / (n + 1) for k in range(n)]


def outcome_text(row):
    """'detached (first embolus at ... s)', 'held' or 'stopped: ...' for a probe row."""
    if row.get("detached", "") == "":
        return f"stopped: {row.get('stopped') or 'no result'}"
    if _truth(row["detached"]):
        t = row.get("first_embolus_s", "")
        return "detached" + (f" (first embolus at {t:.4g} s)" if isinstance(t, float) else "")
    return "held"


def _probe(text, row):
    return dict(value=float(text), case=row["case"], outcome=outcome_text(row),
                detached=row.get("detached", ""),
                **{k: row.get(k, "") for k in ("first_snap_s", "first_embolus_s", "emboli",
                                               "debris", "max_stretch", "stopped")})


def bisect(key, lo, hi, run_probes, tol=0.05, max_probes=10, width=1, write=None):
    """Bracket the critical value of ``key`` between ``lo`` and ``hi``.

    Parameters
    ----------
    key : str
        ``flow.Re`` (split arithmetically) or ``clot.stiffness_factor`` (geometrically).
    lo, hi : float
        The bracket to start from; the runs at both ends must differ in ``detached``.
    run_probes : callable
        ``run_probes([value text, ...]) -> [row, ...]``: runs (or finds finished) one case
        per value and returns its sweep row, on every rank.
    tol : float
        Stop once (hi - lo) / lo <= tol.
    max_probes : int
        At most this many probes besides the two ends.
    width : int
        Probes per round (the number of rank groups): they split the bracket into
        ``width + 1`` parts and run side by side; 1 is plain bisection.
    write : callable, optional
        ``write(result)`` after every round (rank 0 writes the files), so a killed
        bisection leaves what it had.

    Returns
    -------
    dict
        The probes in the order they ran, the final bracket, its width, the outcome
        below and above, and whether it met ``tol``.
    """
    spacing = BISECT_KEYS[key]
    los, his = probe_text(lo), probe_text(hi)
    if float(los) >= float(his):
        raise SceneError(f"sweep --bisect {key}={lo:g},{hi:g}: LO and HI agree to 6 "
                         "significant digits")
    ends = run_probes([los, his])
    probes = [_probe(t, r) for t, r in zip((los, his), ends)]
    res = dict(key=key, spacing=spacing, tol=tol, max_probes=max_probes, probes=probes,
               bracket=[float(los), float(his)], status="running")
    a, b = probes
    if "" in (a["detached"], b["detached"]) or _truth(a["detached"]) == _truth(b["detached"]):
        res["status"] = "no bracket"
        if write:
            write(res)
        raise SceneError(f"sweep --bisect {key}: the ends must differ in detachment; "
                         f"{key}={los}: {a['outcome']}, {key}={his}: {b['outcome']}; "
                         "give a wider bracket")
    below = _truth(a["detached"])
    used = 0
    lo_v, hi_v = float(los), float(his)
    status = "converged"
    while (hi_v - lo_v) / lo_v > tol:
        if used >= max_probes:
            status = "stopped at --bisect-max"
            break
        n = min(width, max_probes - used)
        texts = [probe_text(v) for v in split_points(lo_v, hi_v, n, spacing)]
        texts = [t for t in dict.fromkeys(texts) if lo_v < float(t) < hi_v]
        if not texts:
            status = "stopped: the bracket is as narrow as 6 significant digits"
            break
        rows = run_probes(texts)
        used += len(texts)
        new = [_probe(t, r) for t, r in zip(texts, rows)]
        probes += new
        stopped = [p for p in new if p["detached"] == ""]
        if stopped:
            why = (f"probe {key}={probe_text(stopped[0]['value'])} has no outcome "
                   f"({stopped[0]['outcome']})")
            res["status"] = "stopped: " + why
            if write:
                write(res)
            raise SimulationError(f"sweep --bisect: {why}; the bracket so far is "
                                  f"[{lo_v:g}, {hi_v:g}]")
        # the bracket's new ends: the first probe whose outcome differs from the low end's
        for p in sorted(new, key=lambda p: p["value"]):
            if _truth(p["detached"]) != below:
                hi_v = p["value"]
                break
            lo_v = p["value"]
        res.update(bracket=[lo_v, hi_v], monotone=_monotone(probes))
        if write:
            write(res)
    res.update(status=status, bracket=[lo_v, hi_v], relative_width=(hi_v - lo_v) / lo_v,
               estimate=(math.sqrt(lo_v * hi_v) if spacing == "geometric"
                         else 0.5 * (lo_v + hi_v)),
               below="detached" if below else "held", above="held" if below else "detached",
               monotone=_monotone(probes))
    if write:
        write(res)
    return res


def _monotone(probes):
    """Whether the outcome changes exactly once along the probes sorted by value."""
    outs = [_truth(p["detached"]) for p in sorted(probes, key=lambda p: p["value"])]
    return sum(x != y for x, y in zip(outs, outs[1:])) == 1


def write_bisect(out, res, command=""):
    """``bisect.json`` and ``bisect.md`` in ``out``, each written then renamed."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "bisect.json.tmp"
    tmp.write_text(json.dumps(dict(res, command=command), indent=2) + "\n")
    tmp.replace(out / "bisect.json")
    key = res["key"]
    lo, hi = res["bracket"]
    lines = [f"# Bisection of {key}", ""]
    if command:
        lines += ["    " + command, ""]
    lines.append(f"Status: {res['status']}.  Bracket of the critical {key}: "
                 f"[{lo:g}, {hi:g}] (relative width {(hi - lo) / lo:.3g}, tolerance "
                 f"{res['tol']:g}; {res['spacing']} splitting).")
    if "below" in res:
        lines.append(f"Below it the clot {res['below']}, above it {res['above']}; estimate "
                     f"{res['estimate']:.6g}.")
    if res.get("monotone") is False:
        lines.append("The outcomes along the probes are NOT monotone in "
                     f"{key}: the bracket is that of the first change from the low end.")
    lines += ["", "| order | " + key + " | outcome | case |", "|---|---|---|---|"]
    lines += [f"| {k} | {p['value']:g} | {p['outcome']} | {p['case']} |"
              for k, p in enumerate(res["probes"])]
    tmp = out / "bisect.md.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out / "bisect.md")
