"""Scenes: the parameters of a run, resolved defaults -> scene file -> command line.

A scene is a TOML file of sections (``[domain]``, ``[flow]``, ...).  Every key is declared
once in :data:`SCHEMA` with its type, default, allowed range and meaning, so that

* an unknown section or key is an error that names the nearest valid one,
* a value out of range is an error that names the key and what is allowed,
* the resolved scene (every key, defaults included) can be written next to the results.

Command-line overrides are ``section.key=value`` (or ``key=value`` when the key name is
unique); the value is read as a TOML value, so ``flow.inflow=poiseuille`` and
``time.dt=5e-4`` both work.  Physics a scene does not name is never built (see
:mod:`clot_petsc.simulation`).
"""
from __future__ import annotations

import copy
import difflib
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .errors import SceneError

SCENE_DIR = Path(__file__).with_name("scenes")


@dataclass(frozen=True)
class Key:
    """Declaration of one scene parameter."""

    type: type
    default: Any
    allowed: str                       # human words for the allowed values
    check: Callable[[Any], bool] = lambda v: True
    doc: str = ""


def _positive(v):
    return v > 0 and math.isfinite(v)


def _choice(*names, doc=""):
    """A string key that takes one of ``names``; the first is the default."""
    return Key(str, names[0], "one of " + ", ".join(repr(n) for n in names),
               lambda v: v in names, doc)


def _vertices(doc):
    """A polygon outline: a list of [x, y] number pairs."""
    return Key(list, [], "a list of [x, y] pairs (polygon shape)",
               lambda v: all(isinstance(p, list) and len(p) == 2 and
                             all(isinstance(c, (int, float)) for c in p) for p in v), doc)


SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key(str, "unnamed", "a string", doc="short name, used for the results folder"),
        "description": Key(str, "", "a string", doc="one line shown by `scenes`"),
    },
    "domain": {
        "lx": Key(float, 5.0, "a number > 0", _positive, "channel length"),
        "ly": Key(float, 1.0, "a number > 0", _positive, "channel height"),
        "nx": Key(int, 250, "an integer >= 6", lambda v: v >= 6, "cells along x"),
        "ny": Key(int, 50, "an integer >= 6", lambda v: v >= 6, "cells along y"),
    },
    "flow": {
        "Re": Key(float, 346.0, "a number > 0", _positive, "Reynolds number"),
        "inflow": _choice("startup_poiseuille", "poiseuille", "uniform", "pulsatile",
                          doc="inflow profile by name (see clot_petsc.fluid.inflow)"),
        "mean_speed": Key(float, 1.0, "a number > 0", _positive, "mean inflow speed"),
        "pulse_amplitude": Key(float, 0.0, "a number >= 0", lambda v: v >= 0,
                               "pulsatile driving A2 / A1"),
        "pulse_frequency": Key(float, 1.0, "a number > 0", _positive,
                               "pulsatile driving frequency (cycles per unit time)"),
        "upwind": Key(float, 0.0, "a number in [0, 1]", lambda v: 0 <= v <= 1,
                      "donor-cell blend of advection (0 = central, 2nd order)"),
    },
    "time": {
        "dt": Key(float, 1e-3, "a number > 0", _positive, "time step"),
        "steps": Key(int, 1000, "an integer >= 0", lambda v: v >= 0, "number of steps"),
        "check_stability": Key(bool, True, "true or false",
                               doc="refuse a dt beyond the advective limit (see `check`)"),
        "scheme": _choice("chorin", "ab2cn",
                          doc="chorin: thesis, 1st order; ab2cn: AB2/Crank-Nicolson, 2nd order"),
    },
    "solver": {
        "pressure": _choice("auto", "fft", "direct", "amg", "pfmg", "jacobi",
                            doc="pressure solver family (auto: fastest measured)"),
        "velocity": _choice("auto", "fft", "direct", "amg", "pfmg", "jacobi",
                            doc="velocity solver family (auto: fastest measured)"),
        "rtol": Key(float, 1e-10, "a number in (0, 1)", lambda v: 0 < v < 1,
                    "relative tolerance of iterative solvers"),
    },
    "clot": {
        "enabled": Key(bool, False, "true or false",
                       doc="a scene that has a [clot] section gets a clot unless false"),
        "shape": _choice("semi_ellipse", "polygon", "points",
                         doc="semi_ellipse (cx, a, b), polygon (vertices) or points (file)"),
        "cx": Key(float, 1.0, "a number > 0", _positive, "centre of the base on the wall"),
        "a": Key(float, 0.25, "a number > 0", _positive, "half-length of the base"),
        "b": Key(float, 0.25, "a number > 0", _positive, "height"),
        "vertices": _vertices("outline of a polygon clot; edges on y = 0 become anchors"),
        "points_file": Key(str, "", "a path to .npy/.csv/.txt rows x, y, kind",
                           doc="user bead cloud (points shape)"),
        "n_boundary": Key(int, 100, "an integer >= 8", lambda v: v >= 8,
                          "boundary beads along the outline"),
        "interior_spacing": Key(float, 2.0, "a number >= 0.5", lambda v: v >= 0.5,
                                "minimum interior bead spacing / boundary bead spacing"),
        "seed": Key(int, 0, "an integer >= 0", lambda v: v >= 0, "seed of the interior beads"),
        "stiffness_factor": Key(float, 1e5, "a number > 0", _positive,
                                "multiplies kappa* and eta* (thesis: 1e4 or 1e5)"),
        "snap_ratio": Key(float, 3.0, "a number > 1", lambda v: v > 1 and math.isfinite(v),
                          "a bond snaps for good at this stretch l / L0"),
        "tension_only": Key(bool, False, "true or false", doc="bonds resist only stretch"),
        "kernel": _choice("peskin4", "cosine4", "roma3", "hat2", "peskin6",
                          doc="immersed-boundary delta kernel"),
        "interpolation": _choice("delta", "bilinear",
                                 doc="marker velocity: delta (adjoint of spreading) or "
                                     "bilinear (thesis; explicit coupling only)"),
        "jacobian_lag": Key(int, 30, "an integer >= 1", lambda v: v >= 1,
                            "Newton iterations a factorised Jacobian of the interior "
                            "equilibrium is reused for (1: fresh every iteration)"),
        "coupling": _choice("implicit", "explicit",
                            doc="implicit (stable, default) or explicit (the thesis's)"),
        "centers": Key(list, [], "a list of x positions (numbers) on the lower wall",
                       lambda v: all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                     and math.isfinite(x) for x in v),
                       "several clots of this one shape, their bases centred at these x "
                       "(clot k seeded with seed + k); empty: one clot (semi-ellipse at "
                       "cx, polygon where its vertices are)"),
        "implicit_solver": _choice("auto", "dense", "krylov",
                                   doc="marker system of the implicit coupling: dense "
                                       "(N built, 2 projections per boundary bead per "
                                       "rebuild), krylov (GMRES, one projection per "
                                       "iteration, nothing of size n^2 beyond K), auto "
                                       "(dense up to 1000 boundary beads)"),
        "implicit_rtol": Key(float, 1e-8, "a number in (0, 0.1]", lambda v: 0 < v <= 0.1,
                             "relative residual at which the krylov marker solve stops"),
        "stop_at_emboli": Key(int, 0, "an integer >= 0", lambda v: v >= 0,
                              "end the run once this many emboli have formed (0: never); "
                              "for detachment studies, which need only the first ones"),
        "implicit_refresh": Key(float, 0.05, "a number in (0, 1]", lambda v: 0 < v <= 1,
                                "rebuild the implicit coupling's marker mobility (and the "
                                "condensed stiffness) once a boundary bead has moved this "
                                "many grid cells; larger is cheaper for clots that deform "
                                "fast (bench/snap_convergence.py measures the effect)"),
    },
    "obstacle": {
        "enabled": Key(bool, False, "true or false",
                       doc="a scene that has an [obstacle] section gets one unless false"),
        "shape": _choice("circle", "polygon", doc="circle (cx, cy, radius) or polygon"),
        "cx": Key(float, 1.5, "a number > 0", _positive, "circle centre x"),
        "cy": Key(float, 0.5, "a number > 0", _positive, "circle centre y"),
        "radius": Key(float, 0.1, "a number > 0", _positive, "circle radius"),
        "vertices": _vertices("outline of a polygon obstacle"),
        "spacing": Key(float, 0.5, "a number in (0, 1]", lambda v: 0 < v <= 1,
                       "marker spacing / grid spacing"),
        "stiffness": Key(float, 1e4, "a number > 0", _positive, "tether constant"),
        "kernel": _choice("peskin4", "cosine4", "roma3", "hat2", "peskin6",
                          doc="immersed-boundary delta kernel"),
    },
    "lysis": {
        "enabled": Key(bool, False, "true or false",
                       doc="a scene that has a [lysis] section degrades its bonds"),
        "rate_per_s": Key(float, 1.0 / 600.0, "a number >= 0", lambda v: v >= 0,
                          "degradation rate of an exposed bond, 1/s (physical)"),
        "stretch_factor": Key(float, 1.0, "a number >= 0", lambda v: v >= 0,
                              "faster degradation of stretched bonds: x (1 + c strain)"),
        "interior_fraction": Key(float, 0.0, "a number in [0, 1]", lambda v: 0 <= v <= 1,
                                 "relative rate of bonds not at the clot surface"),
    },
    "brownian": {
        "enabled": Key(bool, False, "true or false",
                       doc="a scene that has a [brownian] section kicks its boundary beads"),
        "temperature_K": Key(float, 310.0, "a number > 0", _positive, "absolute temperature"),
        "bead_radius_m": Key(float, 3.5e-6, "a number > 0", _positive,
                             "radius of a bead (a blood cell), m"),
        "seed": Key(int, 0, "an integer >= 0", lambda v: v >= 0, "seed of the random forces"),
    },
    "units": {
        "rho": Key(float, 1035.0, "a number > 0", _positive, "blood density, kg/m^3"),
        "mu": Key(float, 1.4e-3, "a number > 0", _positive, "blood viscosity, Pa s"),
        "D": Key(float, 6.3e-3, "a number > 0", _positive, "vessel diameter, m"),
        "Q": Key(float, 6.0e-6, "a number > 0", _positive, "mean flow rate, m^3/s"),
        "kappa": Key(float, 0.013, "a number > 0", _positive, "fibrin stiffness, N/m"),
        "eta": Key(float, 4.6e-3, "a number > 0", _positive, "fibrin viscosity, N s/m"),
    },
    "output": {
        "dir": Key(str, "", "a path (empty: results/<scene name>)"),
        "interval": Key(int, 0, "an integer >= 0", lambda v: v >= 0,
                        "steps between field outputs (0: final fields only)"),
        "snapshots": Key(list, [2000, 4000, 6000, 7900, 8200, 8800, 9400],
                         "a list of step numbers",
                         lambda v: all(isinstance(k, int) and k > 0 for k in v),
                         "extra steps with field output (the thesis's snapshot steps)"),
        "plots": Key(bool, True, "true or false", doc="make the figures at the end of a run"),
        "checkpoint": Key(int, 1000, "an integer >= 0", lambda v: v >= 0,
                          "steps between checkpoints (0: only on SIGTERM/SIGINT)"),
        "progress": Key(int, 100, "an integer >= 0", lambda v: v >= 0,
                        "steps between progress lines (0: none)"),
    },
}

#: sections that switch a part of the model on by being present in a scene
OPTIONAL_SECTIONS = ("clot", "obstacle", "lysis", "brownian")


def _nearest(word, choices):
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {near[0]!r}?" if near else f"; valid: {', '.join(choices)}"


def _coerce(section, key, value):
    spec = SCHEMA[section][key]
    name = f"{section}.{key}"
    if spec.type is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if spec.type is int and isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, spec.type) or (spec.type is not bool and isinstance(value, bool)):
        raise SceneError(f"{name} = {value!r}: expected {spec.allowed}")
    if not spec.check(value):
        raise SceneError(f"{name} = {value!r}: must be {spec.allowed}")
    return value


def defaults():
    """The scene with every key at its default value."""
    return {s: {k: copy.copy(spec.default) for k, spec in keys.items()}
            for s, keys in SCHEMA.items()}


def merge(scene, updates, where="scene"):
    """Validate ``updates`` (nested dict) and apply it to ``scene`` in place."""
    if not isinstance(updates, dict):
        raise SceneError(f"{where}: expected a table of sections")
    for section, table in updates.items():
        if section not in SCHEMA:
            raise SceneError(f"{where}: unknown section [{section}]{_nearest(section, SCHEMA)}")
        if not isinstance(table, dict):
            raise SceneError(f"{where}: [{section}] must be a table of keys")
        for key, value in table.items():
            if key not in SCHEMA[section]:
                raise SceneError(f"{where}: unknown key {section}.{key}"
                                 f"{_nearest(key, SCHEMA[section])}")
            scene[section][key] = _coerce(section, key, value)
        if section in OPTIONAL_SECTIONS and "enabled" not in table:
            scene[section]["enabled"] = True
    return scene


def find_scene_file(name):
    """Path of a scene given as a file path or the name of a built-in scene."""
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    builtin = SCENE_DIR / f"{name}.toml"
    if builtin.exists():
        return builtin
    names = sorted(q.stem for q in SCENE_DIR.glob("*.toml"))
    raise SceneError(f"scene {name!r}: no such file or built-in scene"
                     f"{_nearest(str(name), names)}")


def read_file(path):
    """Parse a TOML scene file; a syntax error becomes a one-line SceneError."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: malformed TOML: {exc}") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc.strerror}") from None


def parse_override(text):
    """``section.key=value`` -> (section, key, value); bare unique keys allowed."""
    if "=" not in text:
        raise SceneError(f"override {text!r}: expected key=value")
    lhs, rhs = text.split("=", 1)
    lhs = lhs.strip()
    if "." in lhs:
        section, key = lhs.split(".", 1)
    else:
        owners = [s for s, keys in SCHEMA.items() if lhs in keys]
        if len(owners) != 1:
            allk = sorted(f"{s}.{k}" for s, ks in SCHEMA.items() for k in ks)
            if not owners:
                raise SceneError(f"override {text!r}: unknown key {lhs!r}{_nearest(lhs, allk)}")
            raise SceneError(f"override {text!r}: {lhs!r} is ambiguous; write "
                             + " or ".join(f"{s}.{lhs}" for s in owners))
        section, key = owners[0], lhs
    try:
        value = tomllib.loads(f"v = {rhs}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs  # a bare word is a string: flow.inflow=poiseuille
    return section, key, value


def resolve(scene_name=None, overrides=()):
    """Defaults, then the scene file (if any), then the command-line overrides."""
    scene = defaults()
    if scene_name is not None:
        path = find_scene_file(scene_name)
        merge(scene, read_file(path), where=str(path))
        if scene["scene"]["name"] == "unnamed":
            scene["scene"]["name"] = path.stem
    for text in overrides:
        section, key, value = parse_override(text)
        merge(scene, {section: {key: value}}, where="command line")
    validate(scene)
    return scene


def boundary_spacing(clot):
    """Arc length between boundary beads of a clot section (semi-ellipse or polygon)."""
    if clot["shape"] == "semi_ellipse":
        a, b = clot["a"], clot["b"]  # half of Ramanujan's ellipse perimeter
        per = 0.5 * math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    elif clot["shape"] == "polygon":
        V = clot["vertices"] + clot["vertices"][:1]
        per = sum(math.dist(p, q) for p, q in zip(V[:-1], V[1:]))
    else:
        return None
    return per / clot["n_boundary"]


def validate(scene):
    """Rules that involve several keys: bodies must fit the channel and the grid."""
    _validate_obstacle(scene)
    for part in ("lysis", "brownian"):
        if scene[part]["enabled"] and not scene["clot"]["enabled"]:
            raise SceneError(f"{part}: a [{part}] section needs a clot ([clot] section)")
    d, c = scene["domain"], scene["clot"]
    if not c["enabled"]:
        return
    h = max(d["lx"] / d["nx"], d["ly"] / d["ny"])
    if c["shape"] == "semi_ellipse":
        x0, x1, top = c["cx"] - c["a"], c["cx"] + c["a"], c["b"]
    elif c["shape"] == "polygon":
        if len(c["vertices"]) < 3:
            raise SceneError("clot.vertices: a polygon needs at least 3 [x, y] vertices")
        xs = [p[0] for p in c["vertices"]]
        ys = [p[1] for p in c["vertices"]]
        if min(ys) < 0:
            raise SceneError(f"clot.vertices: y = {min(ys)} is below the wall y = 0")
        x0, x1, top = min(xs), max(xs), max(ys)
    else:
        if not c["points_file"]:
            raise SceneError("clot.points_file: the points shape needs a file of x, y, kind")
        if c["centers"]:
            raise SceneError("clot.centers: several clots need the semi_ellipse or polygon "
                             "shape, not points (put every clot's beads in the one file)")
        return
    margin = 4 * h  # the delta kernel's support plus a cell, clear of inflow and outflow
    if c["centers"]:
        _validate_centers(c, d, x0, x1, margin)
    elif x0 < margin:
        raise SceneError(f"clot: starts at x = {x0:g}, overlapping the inflow region; "
                         f"must start at x >= {margin:g} (4 cells)")
    elif x1 > d["lx"] - margin:
        raise SceneError(f"clot: ends at x = {x1:g}; must end at x <= {d['lx'] - margin:g} "
                         f"(4 cells before the outflow)")
    if top > d["ly"] - margin:
        raise SceneError(f"clot: reaches y = {top:g}; must stay below y = "
                         f"{d['ly'] - margin:g} (4 cells under the upper wall)")
    ds = boundary_spacing(c)
    if ds > h:
        need = math.ceil(c["n_boundary"] * ds / h)
        raise SceneError(f"clot.n_boundary = {c['n_boundary']}: boundary beads {ds:.3g} apart "
                         f"on a grid of h = {h:.3g} let fluid leak through; need spacing "
                         f"<= h, i.e. n_boundary >= {need}")


def clot_spans(clot):
    """[(x0, x1), ...]: the wall span of each clot of a [clot] section (one if no centers)."""
    if clot["shape"] == "semi_ellipse":
        x0, x1 = clot["cx"] - clot["a"], clot["cx"] + clot["a"]
    elif clot["shape"] == "polygon" and clot["vertices"]:
        xs = [p[0] for p in clot["vertices"]]
        x0, x1 = min(xs), max(xs)
    else:
        return []
    if not clot["centers"]:
        return [(x0, x1)]
    half = 0.5 * (x1 - x0)
    return [(float(x) - half, float(x) + half) for x in clot["centers"]]


def _validate_centers(c, d, x0, x1, margin):
    """Several clots: each inside the channel's margins, none closer than 4 cells."""
    spans = clot_spans(c)
    lo, hi = margin, d["lx"] - margin
    for k, (a, b) in enumerate(spans):
        if a < lo or b > hi:
            raise SceneError(f"clot.centers: clot {k + 1} (x = {c['centers'][k]:g}) spans "
                             f"[{a:g}, {b:g}]; every clot must lie within [{lo:g}, {hi:g}] "
                             f"(4 cells clear of the inflow and the outflow), i.e. centres "
                             f"in [{lo + 0.5 * (x1 - x0):g}, {hi - 0.5 * (x1 - x0):g}]")
    order = sorted(range(len(spans)), key=lambda k: spans[k][0])
    for k, j in zip(order[:-1], order[1:]):
        if spans[j][0] - spans[k][1] < margin:
            raise SceneError(f"clot.centers: clots {k + 1} and {j + 1} (x = "
                             f"{c['centers'][k]:g}, {c['centers'][j]:g}) overlap or nearly "
                             f"touch: spans [{spans[k][0]:g}, {spans[k][1]:g}] and "
                             f"[{spans[j][0]:g}, {spans[j][1]:g}]; centres must be at "
                             f"least {x1 - x0 + margin:g} apart (base {x1 - x0:g} plus "
                             f"4 cells)")


def to_toml(scene):
    """The resolved scene as TOML text (every key written)."""
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return repr(v)
    lines = ["# resolved scene: defaults -> scene file -> command line"]
    for section, table in scene.items():
        lines.append(f"\n[{section}]")
        lines += [f"{k} = {fmt(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def builtin_scenes():
    """(name, description) of every built-in scene."""
    out = []
    for p in sorted(SCENE_DIR.glob("*.toml")):
        desc = read_file(p).get("scene", {}).get("description", "")
        out.append((p.stem, desc))
    return out


def _validate_obstacle(scene):
    d, o = scene["domain"], scene["obstacle"]
    if not o["enabled"]:
        return
    h = max(d["lx"] / d["nx"], d["ly"] / d["ny"])
    if o["shape"] == "circle":
        x0, x1 = o["cx"] - o["radius"], o["cx"] + o["radius"]
        y0, y1 = o["cy"] - o["radius"], o["cy"] + o["radius"]
    else:
        if len(o["vertices"]) < 3:
            raise SceneError("obstacle.vertices: a polygon needs at least 3 [x, y] vertices")
        x0, x1 = min(p[0] for p in o["vertices"]), max(p[0] for p in o["vertices"])
        y0, y1 = min(p[1] for p in o["vertices"]), max(p[1] for p in o["vertices"])
    m = 4 * h
    if x0 < m or x1 > d["lx"] - m or y0 < m or y1 > d["ly"] - m:
        raise SceneError(f"obstacle: spans x [{x0:g}, {x1:g}], y [{y0:g}, {y1:g}]; it must "
                         f"stay 4 cells ({m:g}) inside the channel")
