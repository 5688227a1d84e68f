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


#: Every number of a scene, where not zero, lies in [NUMBER_TINY, NUMBER_HUGE] in size:
#: the models multiply and divide a handful of keys together (scales, CFL, memory), and
#: inside this window no product or quotient of a few of them leaves the doubles' range,
#: while subnormal values (5e-324), which turn divisions into inf, are refused.
NUMBER_TINY = 1e-30
NUMBER_HUGE = 1e30
#: Largest integer key: PETSc's 32-bit indices, and seeds numpy takes without complaint.
INT_MAX = 2 ** 31 - 1
#: Scene files are a few kilobytes; a polygon of MAX_LIST_ITEMS vertices fits easily.
MAX_FILE_BYTES = 4 * 2 ** 20
#: A scene is sections -> keys -> lists -> [x, y] pairs: four levels of nesting.
MAX_DEPTH = 4
#: Longest list a key takes (polygon vertices, clot centres, snapshot steps).
MAX_LIST_ITEMS = 10000
#: Longest scene name (bytes of UTF-8): one folder name, well under the 255 of most
#: file systems, with room for the sweep's case suffixes.
MAX_NAME_BYTES = 200
#: Longest path (bytes of UTF-8) and path component (NAME_MAX of Linux file systems).
MAX_PATH_BYTES, MAX_COMPONENT_BYTES = 4096, 255
MAX_DESCRIPTION = 500


def _positive(v):
    return v > 0 and math.isfinite(v)


def _choice(*names, doc=""):
    """A string key that takes one of ``names``; the first is the default."""
    return Key(str, names[0], "one of " + ", ".join(repr(n) for n in names),
               lambda v: v in names, doc)


def _real(x):
    """Whether ``x`` is a number a scene accepts: not a boolean, finite, and zero or
    within [NUMBER_TINY, NUMBER_HUGE] in size (an integer too large for a float is not)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    if isinstance(x, int):
        return abs(x) <= NUMBER_HUGE
    return math.isfinite(x) and (x == 0 or NUMBER_TINY <= abs(x) <= NUMBER_HUGE)


def _vertices(doc):
    """A polygon outline: a list of [x, y] number pairs."""
    return Key(list, [], "a list of [x, y] pairs of finite numbers (polygon shape)",
               lambda v: all(isinstance(p, list) and len(p) == 2 and
                             all(_real(c) for c in p) for p in v), doc)


def _utf8_len(s):
    return len(s.encode("utf-8", "surrogatepass"))


def _name_ok(v):
    """A scene name: one printable folder name that stays inside the results folder."""
    return (v.isprintable() and 0 < _utf8_len(v) <= MAX_NAME_BYTES and v.strip() == v
            and not any(c in v for c in "/\\") and v not in (".", ".."))


def _path_ok(v, up=True):
    """A printable path of sane length; ``up=False`` also refuses '..' components."""
    if not v:
        return True
    parts = v.replace("\\", "/").split("/")
    return (v.isprintable() and _utf8_len(v) <= MAX_PATH_BYTES
            and all(_utf8_len(p) <= MAX_COMPONENT_BYTES for p in parts)
            and (up or ".." not in parts))


SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key(str, "unnamed", f"a folder name: printable, 1 to {MAX_NAME_BYTES} bytes, "
                    "no '/' or '\\', not '.' or '..', no leading or trailing space",
                    _name_ok, doc="short name, used for the results folder"),
        "description": Key(str, "", f"one printable line of at most {MAX_DESCRIPTION} "
                           "characters", lambda v: v.isprintable() and len(v) <= MAX_DESCRIPTION,
                           doc="one line shown by `scenes`"),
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
                          "waveform",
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
        "points_file": Key(str, "", "a path to .npy/.csv/.txt rows x, y, kind (printable, "
                           f"at most {MAX_PATH_BYTES} bytes, {MAX_COMPONENT_BYTES} a component)",
                           _path_ok, doc="user bead cloud (points shape)"),
        "n_boundary": Key(int, 100, "an integer >= 8", lambda v: v >= 8,
                          "boundary beads along the outline"),
        "interior_spacing": Key(float, 2.0, "a number >= 0.5", lambda v: v >= 0.5,
                                "minimum interior bead spacing / boundary bead spacing"),
        "seed": Key(int, 0, "an integer >= 0", lambda v: v >= 0, "seed of the interior beads"),
        "stiffness_factor": Key(float, 1e5, "a number > 0", _positive,
                                "multiplies kappa* and eta* (thesis: 1e4 or 1e5)"),
        "snap_ratio": Key(float, 3.0, "a number > 1", lambda v: v > 1 and math.isfinite(v),
                          "a bond snaps for good at this stretch l / L0"),
        "snap_length": Key(float, 0.0, "a number >= 0 (a length in units of L)",
                           lambda v: v >= 0 and math.isfinite(v),
                           "0: a bond snaps at its own stretch; > 0: at the stretch "
                           "averaged over the bonds within this distance (rupture that "
                           "converges as the network is refined)"),
        "snap_reference_length": Key(float, 0.0, "a number >= 0 (a length in units of L)",
                                     lambda v: v >= 0 and math.isfinite(v),
                                     "0: every bond snaps at snap_ratio; > 0: a bond of "
                                     "rest length L0 at 1 + (snap_ratio - 1) sqrt(this / "
                                     "L0), the same fracture energy for any bead spacing"),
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
        "centers": Key(list, [], "a list of x positions (finite numbers) on the lower wall",
                       lambda v: all(_real(x) for x in v),
                       "several clots of this one shape, their bases centred at these x "
                       "(clot k seeded with seed + k); empty: one clot (semi-ellipse at "
                       "cx, polygon where its vertices are)"),
        "implicit_solver": _choice("auto", "dense", "krylov",
                                   doc="marker system of the implicit coupling: dense "
                                       "(N built at a rebuild, see implicit_mobility; "
                                       "n^2 memory, n^3 arithmetic), krylov (GMRES, one "
                                       "projection per iteration, nothing of size n^2 "
                                       "beyond K), auto "
                                       "(dense up to 2500 boundary beads)"),
        "implicit_mobility": _choice("kernel", "probe",
                                     doc="how the dense marker solve makes the markers' "
                                         "mobility N = J P J^T: kernel (read off the "
                                         "projection's lattice Green's function, no "
                                         "pressure solve), probe (one projection per "
                                         "boundary bead component)"),
        "implicit_rtol": Key(float, 1e-6, "a number in (0, 0.1]", lambda v: 0 < v <= 0.1,
                             "relative residual at which the marker solve of the "
                             "implicit coupling stops: the marker velocity the force "
                             "assumed and the one the markers get differ by at most "
                             "this fraction of the flow's velocity at the markers"),
        "stop_at_emboli": Key(int, 0, "an integer >= 0", lambda v: v >= 0,
                              "end the run once this many emboli have formed (0: never; "
                              "debris does not count); for detachment studies, which need "
                              "only the first ones"),
        "embolus_min_area": Key(float, 0.0053, "a number >= 0 (area in units of L^2)",
                                lambda v: v >= 0, "a free piece of at least this size (its beads' "
                                "shares of the rest area) is an embolus, a smaller one "
                                "eroded debris (0: every free piece is an embolus; default: "
                                "a disc 0.2 mm across at the thesis's L = 2.43 mm)"),
        "implicit_rebuild": Key(float, 0.1, "a number in (0, 1)", lambda v: 0 < v < 1,
                                "rebuild the implicit coupling's marker mobility once "
                                "its lagged inverse leaves this relative residual in "
                                "one step and the directions it wasted have paid for "
                                "the rebuild (dense marker solve); sets the cost, not "
                                "the answer (the solve iterates to clot.implicit_rtol)"),
        "marker_spacing": Key(float, 0.5, "a number in [0, 2]", lambda v: 0 <= v <= 2,
                              "immersed-boundary markers along the clot's boundary "
                              "edges at most this many grid cells apart, tied to the "
                              "beads, so that the network keeps its resolution on any "
                              "grid (0 with markers_per_edge 1: the boundary beads are "
                              "the markers; the default and markers_per_edge's are the "
                              "settings at which the detachment times converged)"),
        "markers_per_edge": Key(int, 4, "an integer in [1, 64]", lambda v: 1 <= v <= 64,
                                "at least this many marker intervals along a boundary "
                                "edge of the rest network: the markers are at most "
                                "min(marker_spacing h, boundary bead spacing / "
                                "markers_per_edge) apart (1 with marker_spacing 0: the "
                                "boundary beads are the markers)"),
        "surface": _choice("sealed", "porous",
                           doc="the clot's surface: sealed (the boundary beads move with "
                               "the fluid) or porous (they slip through it by gamma* = "
                               "Re Da times their force per length, so that the enclosed "
                               "fluid and every force pattern relax; docs/model.md, 'The "
                               "porous surface')"),
        "permeability_um2": Key(float, 1e-2, "a number > 0 (um^2)", _positive,
                                "Darcy permeability k of the clot (clot.surface = "
                                "'porous'; clots 1e-3 to 1e-1 um^2, Wufsus, Macera & "
                                "Neeves 2013); Da = k / L^2"),
        "darcy_number": Key(float, 0.0, "a number >= 0", lambda v: v >= 0 and math.isfinite(v),
                            "Da = k / L^2 of the clot (clot.surface = 'porous'); 0: from "
                            "clot.permeability_um2 and the length unit L"),
        "balance_tol": Key(float, 0.005, "a number in [0, 1)", lambda v: 0 <= v < 1,
                           "correct the step's force until the force the fluid receives "
                           "and the clot's own force at the end of the step (minus the "
                           "anchors' adhesion) agree to this fraction (implicit coupling, "
                           "sealed surface; 0: no corrections, the linearised force alone; "
                           "docs/model.md, the coupling)"),
    },
    "obstacle": {
        "enabled": Key(bool, False, "true or false",
                       doc="a scene that has an [obstacle] section gets one unless false"),
        "shape": _choice("circle", "polygon", doc="circle (cx, cy, radius) or polygon"),
        "cx": Key(float, 1.5, "a number > 0", _positive, "circle centre x"),
        "cy": Key(float, 0.5, "a number > 0", _positive, "circle centre y"),
        "radius": Key(float, 0.1, "a number > 0", _positive, "circle radius"),
        "vertices": _vertices("outline of a polygon obstacle"),
        "spacing": Key(float, 1.0, "a number in (0, 2]", lambda v: 0 < v <= 2,
                       "marker spacing / grid spacing (1: the rigid limit is steady and "
                       "well conditioned; docs/benchmarks/cylinder_drag.md)"),
        "retract": Key(float, -1.0, "-1 or a number in [0, 2]",
                       lambda v: v == -1 or 0 <= v <= 2,
                       "markers placed this many grid spacings inside the outline, so "
                       "that the surface the fluid sees is the outline (-1: the kernel's "
                       "measured offset, obstacle.SURFACE_OFFSET; 0: on the outline)"),
        "stiffness": Key(float, 1e6, "a number > 0", _positive,
                         "tether constant per marker (1e6: the rigid limit to 1e-5)"),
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
        "dir": Key(str, "", "a path (empty: results/<scene name>): printable, at most "
                   f"{MAX_PATH_BYTES} bytes, {MAX_COMPONENT_BYTES} a component, no '..'",
                   lambda v: _path_ok(v, up=False)),
        "interval": Key(int, 0, "an integer >= 0", lambda v: v >= 0,
                        "steps between field outputs (0: final fields only)"),
        "snapshots": Key(list, [2000, 4000, 6000, 7900, 8200, 8800, 9400],
                         f"a list of step numbers (integers in [1, {INT_MAX}])",
                         lambda v: all(isinstance(k, int) and not isinstance(k, bool)
                                       and 0 < k <= INT_MAX for k in v),
                         "extra steps with field output (the thesis's snapshot steps)"),
        "plots": Key(bool, True, "true or false", doc="make the figures at the end of a run"),
        "checkpoint": Key(int, 1000, "an integer >= 0", lambda v: v >= 0,
                          "steps between checkpoints (0: only on SIGTERM/SIGINT)"),
        "progress": Key(int, 100, "an integer >= 0", lambda v: v >= 0,
                        "steps between progress lines (0: none)"),
    },
}


def _nonneg(v):
    return v >= 0 and math.isfinite(v)


#: Default smallest embolus of a physical scene, mm^2: a disc 0.2 mm across
#: (docs/scenes.md, 'Emboli and debris').
EMBOLUS_MIN_AREA_MM2 = round(math.pi * 0.1 ** 2, 6)

# Scenes in physical units (clot_petsc.physical, docs/scenes.md): a scene whose
# vessel.height_mm is > 0 gives these keys, and the dimensionless keys follow from them.
# A value of 0 means "not given".
SCHEMA["vessel"] = {
    "height_mm": Key(float, 0.0, "a number >= 0 (mm)", _nonneg,
                     "channel height H, mm; > 0 makes the scene a physical one"),
    "length_mm": Key(float, 0.0, "a number >= 0 (mm)", _nonneg, "channel length, mm"),
    "depth_um": Key(float, 0.0, "a number >= 0 (um)", _nonneg,
                    "out-of-plane depth the 2-D clot stands for, um (0: the boundary "
                    "bead spacing)"),
}
SCHEMA["blood"] = {
    "density_kg_m3": Key(float, 1060.0, "a number > 0 (kg/m^3)", _positive,
                         "blood density (whole blood: 1050-1060)"),
    "viscosity_Pa_s": Key(float, 3.5e-3, "a number > 0 (Pa s)", _positive,
                          "dynamic viscosity (whole blood at high shear: 3-4e-3)"),
}
SCHEMA["flow"].update({
    "waveform": Key(str, "", "a shipped waveform name or a .csv path", _path_ok,
                    "flow.inflow = 'waveform': the table of one cardiac cycle"),
    "harmonics": Key(int, 16, "an integer in [1, 200]", lambda v: 1 <= v <= 200,
                     "Fourier harmonics of the waveform kept"),
    "heart_rate_bpm": Key(float, 0.0, "a number >= 0 (1/min)", _nonneg,
                          "physical scene: heart rate (0: the waveform table's)"),
    "mean_velocity_m_s": Key(float, 0.0, "a number >= 0 (m/s)", _nonneg,
                             "physical scene: mean velocity U"),
    "flow_rate_mm2_s": Key(float, 0.0, "a number >= 0 (mm^2/s)", _nonneg,
                           "physical scene: flow rate per unit depth, U H"),
    "wall_shear_rate_1_s": Key(float, 0.0, "a number >= 0 (1/s)", _nonneg,
                               "physical scene: mean wall shear rate, 6 U / H"),
})
SCHEMA["clot"].update({
    "center_mm": Key(float, 0.0, "a number >= 0 (mm)", _nonneg,
                     "physical scene: distance of the base centre from the inflow"),
    "base_mm": Key(float, 0.0, "a number >= 0 (mm)", _nonneg, "physical scene: base length"),
    "height_mm": Key(float, 0.0, "a number >= 0 (mm)", _nonneg, "physical scene: height"),
    "modulus_Pa": Key(float, 0.0, "a number >= 0 (Pa)", _nonneg,
                      "physical scene: Young's modulus E of the clot"),
    "viscosity_Pa_s": Key(float, 0.0, "a number >= 0 (Pa s)", _nonneg,
                          "physical scene: uniaxial (Young's) viscosity of the clot"),
    "bond_stiffness_N_m": Key(float, 0.0, "a number >= 0 (N/m)", _nonneg,
                              "physical scene: per-bond spring constant (instead of E)"),
    "bond_viscosity_N_s_m": Key(float, 0.0, "a number >= 0 (N s/m)", _nonneg,
                                "physical scene: per-bond dashpot (instead of eta_E)"),
    "embolus_min_area_mm2": Key(float, EMBOLUS_MIN_AREA_MM2, "a number >= 0 (mm^2)",
                                _nonneg, "physical scene: clot.embolus_min_area in mm^2 "
                                "(default: a disc 0.2 mm across)"),
})
SCHEMA["time"].update({
    "duration_s": Key(float, 0.0, "a number >= 0 (s)", _nonneg,
                      "physical scene: simulated time"),
    "cycles": Key(float, 0.0, "a number >= 0", _nonneg,
                  "physical scene: simulated cardiac cycles (instead of duration_s)"),
    "dt_s": Key(float, 0.0, "a number >= 0 (s)", _nonneg,
                "physical scene: time step (0: from time.cfl)"),
    "cfl": Key(float, 0.1, "a number in (0, 1]", lambda v: 0 < v <= 1,
               "physical scene: advective Courant number at the peak inflow speed"),
})

#: keys that existed once, with what replaced them (an error names it)
RETIRED = {
    ("clot", "implicit_refresh"): "the marker mobility is now rebuilt by accuracy "
                                  "(clot.implicit_rebuild, clot.implicit_rtol)",
}

#: sections that switch a part of the model on by being present in a scene
OPTIONAL_SECTIONS = ("clot", "obstacle", "lysis", "brownian")


def _nearest(word, choices):
    near = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {near[0]!r}?" if near else f"; valid: {', '.join(choices)}"


def _show(value, limit=60):
    """A short one-line rendering of ``value`` for an error message.

    ``repr`` alone would not do: an integer of more than 4300 digits has none (Python's
    conversion limit), and a long string or a deep list would make a line of any length.
    """
    if isinstance(value, bool):
        return "true" if value else "false"       # TOML's spelling, as the user wrote it
    if isinstance(value, int):
        if value.bit_length() > 100:
            return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
        return repr(value)
    if isinstance(value, (list, dict)):
        text, depth = [], 0

        def walk(v):
            nonlocal depth
            if sum(map(len, text)) > limit:
                return
            if isinstance(v, list):
                depth += 1
                text.append("[")
                for k, x in enumerate(v):
                    if k:
                        text.append(", ")
                    walk(x)
                    if sum(map(len, text)) > limit:
                        return
                text.append("]")
            elif isinstance(v, dict):
                text.append("{...}")
            else:
                text.append(_show(v, limit))
        try:
            walk(value)
        except RecursionError:
            pass
        out = "".join(text)
        return out if len(out) <= limit else out[:limit] + "..."
    r = repr(value)
    return r if len(r) <= limit else r[:limit] + "..."


def _label(name):
    """A section or key name as it can appear in a one-line message."""
    return name if name.isprintable() and len(name) <= 40 else _show(name, 40)


def _coerce(section, key, value):
    spec = SCHEMA[section][key]
    name = f"{section}.{key}"
    if spec.type is not bool and isinstance(value, bool):
        raise SceneError(f"{name} = {_show(value)}: expected {spec.allowed}")
    if spec.type is float and isinstance(value, (int, float)):
        if not _real(value):
            raise SceneError(f"{name} = {_show(value)}: must be {spec.allowed}; every number "
                             f"of a scene is finite and 0 or between {NUMBER_TINY:g} and "
                             f"{NUMBER_HUGE:g} in size")
        value = float(value)
    if spec.type is int and isinstance(value, float) and value.is_integer() \
            and abs(value) <= INT_MAX:
        value = int(value)
    if spec.type is int and isinstance(value, int) and abs(value) > INT_MAX:
        raise SceneError(f"{name} = {_show(value)}: must be {spec.allowed}, at most "
                         f"{INT_MAX} in size")
    if not isinstance(value, spec.type):
        raise SceneError(f"{name} = {_show(value)}: expected {spec.allowed}")
    if spec.type is list and len(value) > MAX_LIST_ITEMS:
        raise SceneError(f"{name}: {len(value)} items; at most {MAX_LIST_ITEMS}")
    try:
        ok = spec.check(value)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise SceneError(f"{name} = {_show(value)}: must be {spec.allowed}")
    if key == "vertices":
        value = [[float(x), float(y)] for x, y in value]
    elif key == "centers":
        value = [float(x) for x in value]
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
            raise SceneError(f"{where}: unknown section [{_label(section)}]"
                             f"{_nearest(section, SCHEMA)}")
        if not isinstance(table, dict):
            raise SceneError(f"{where}: [{section}] must be a table of keys")
        for key, value in table.items():
            if (section, key) in RETIRED:
                raise SceneError(f"{where}: {section}.{key} is no longer a key: "
                                 f"{RETIRED[section, key]}")
            if key not in SCHEMA[section]:
                raise SceneError(f"{where}: unknown key {section}.{_label(key)}"
                                 f"{_nearest(key, SCHEMA[section])}")
            scene[section][key] = _coerce(section, key, value)
        if section in OPTIONAL_SECTIONS and "enabled" not in table:
            scene[section]["enabled"] = True
    return scene


def find_scene_file(name):
    """Path of a scene given as a file path or the name of a built-in scene."""
    name = str(name)
    if "\0" in name or not name:
        raise SceneError(f"scene {_show(name)}: not a file name (empty or a NUL character)")
    p = Path(name)
    try:
        if p.suffix == ".toml" and p.exists():
            return p
        builtin = SCENE_DIR / f"{name}.toml"
        if builtin.exists():
            return builtin
    except OSError as exc:          # a name longer than the file system allows
        raise SceneError(f"scene {_show(name)}: cannot use this name: {exc.strerror}") \
            from None
    names = sorted(q.stem for q in SCENE_DIR.glob("*.toml"))
    raise SceneError(f"scene {_show(name)}: no such file or built-in scene"
                     f"{_nearest(name, names)}")


def _depth(value):
    """Nesting depth of lists and tables (a number or a string: 0)."""
    depth, level = 0, [(value, 1)]
    while level:
        v, d = level.pop()
        if isinstance(v, dict):
            v = list(v.values())
        if isinstance(v, list):
            depth = max(depth, d)
            level.extend((x, d + 1) for x in v)
    return depth


def _parse(text, where):
    """tomllib.loads, with every way it can fail as a one-line SceneError."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: malformed TOML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise SceneError(f"{where}: lists or tables nested too deep; a scene needs at most "
                         f"{MAX_DEPTH} levels") from None
    except ValueError as exc:      # an integer beyond Python's digit limit
        raise SceneError(f"{where}: a number that cannot be read: "
                         f"{str(exc).split(';')[0]}") from None
    depth = _depth(data)
    if depth > MAX_DEPTH:
        raise SceneError(f"{where}: lists or tables nested {depth} levels deep; a scene "
                         f"needs at most {MAX_DEPTH} (sections, keys, lists, [x, y] pairs)")
    return data


def read_file(path):
    """Parse a TOML scene file; anything wrong with it becomes a one-line SceneError.

    The file is read as bytes and decoded here, so that bytes that are not UTF-8 (even in
    a comment) are reported with their place rather than as a decoding traceback.
    """
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise SceneError(f"{path}: cannot read: {exc.strerror}") from None
    except ValueError:              # a NUL in the path
        raise SceneError(f"{_show(str(path))}: cannot read: not a file name") from None
    if len(raw) > MAX_FILE_BYTES:
        raise SceneError(f"{path}: larger than {MAX_FILE_BYTES // 2 ** 20} MiB; a scene "
                         "file is a few kilobytes of TOML")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise SceneError(f"{path}: not UTF-8 text: byte 0x{raw[exc.start]:02x} at line "
                         f"{line}, column {col}; scene files must be UTF-8") from None
    return _parse(text, str(path))


def parse_override(text):
    """``section.key=value`` -> (section, key, value); bare unique keys allowed."""
    if "=" not in text:
        raise SceneError(f"override {_show(text)}: expected key=value")
    lhs, rhs = text.split("=", 1)
    lhs = lhs.strip()
    if "." in lhs:
        section, key = lhs.split(".", 1)
    else:
        owners = [s for s, keys in SCHEMA.items() if lhs in keys]
        if len(owners) != 1:
            allk = sorted(f"{s}.{k}" for s, ks in SCHEMA.items() for k in ks)
            if not owners:
                raise SceneError(f"override {_show(text)}: unknown key {_show(lhs)}"
                                 f"{_nearest(lhs, allk)}")
            raise SceneError(f"override {_show(text)}: {lhs!r} is ambiguous; write "
                             + " or ".join(f"{s}.{lhs}" for s in owners))
        section, key = owners[0], lhs
    if "\n" in rhs or "\r" in rhs:
        raise SceneError(f"override {_show(text)}: a value is one line")
    try:
        parsed = tomllib.loads(f"v = {rhs}")
        value = parsed["v"] if list(parsed) == ["v"] else rhs
    except tomllib.TOMLDecodeError:
        value = rhs  # a bare word is a string: flow.inflow=poiseuille
    except RecursionError:
        raise SceneError(f"override {_show(text)}: lists nested too deep; at most "
                         f"{MAX_DEPTH - 2} levels") from None
    except ValueError as exc:      # an integer beyond Python's digit limit
        raise SceneError(f"override {_show(text)}: a number that cannot be read: "
                         f"{str(exc).split(';')[0]}") from None
    if _depth(value) > MAX_DEPTH - 2:
        raise SceneError(f"override {_show(text)}: lists nested {_depth(value)} levels "
                         f"deep; at most {MAX_DEPTH - 2} ([x, y] pairs in a list)")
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
    from .physical import apply_physical  # physical units -> the keys below
    apply_physical(scene, defaults())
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


def check_extent(what, domain, margin, x0=None, x1=None, y0=None, top=None):
    """Refuse a clot whose extent [x0, x1] x [y0, top] (each bound optional) comes within
    ``margin`` (the delta kernel's support plus a cell) of the inflow, the outflow or the
    upper wall, or lies below the lower wall; ``what`` names it in the one-line error."""
    lx, ly = domain["lx"], domain["ly"]
    if x0 is not None and x0 < margin:
        raise SceneError(f"{what}: starts at x = {x0:g}, overlapping the inflow region; "
                         f"must start at x >= {margin:g} (4 cells)")
    if x1 is not None and x1 > lx - margin:
        raise SceneError(f"{what}: ends at x = {x1:g}; must end at x <= {lx - margin:g} "
                         f"(4 cells before the outflow)")
    if y0 is not None and y0 < 0:
        raise SceneError(f"{what}: reaches y = {y0:g}, below the wall; must stay at "
                         "y >= 0")
    if top is not None and top > ly - margin:
        raise SceneError(f"{what}: reaches y = {top:g}; must stay below y = "
                         f"{ly - margin:g} (4 cells under the upper wall)")


def validate(scene):
    """Rules that involve several keys, and that the scene writes back as it is.

    Bodies must fit the channel and the grid (:func:`_validate_bodies`); the cell size
    must be a normal number; and :func:`to_toml` of the scene must read back to the same
    scene, or a run could never be restarted from the scene.toml it writes.
    """
    d = scene["domain"]
    for axis in ("x", "y"):
        h = d[f"l{axis}"] / d[f"n{axis}"]
        if not h >= NUMBER_TINY:
            raise SceneError(f"domain.l{axis} / domain.n{axis} = {h:g}: the cell size must be "
                             f"at least {NUMBER_TINY:g}; make l{axis} larger or n{axis} "
                             "smaller")
    _validate_bodies(scene)
    _validate_round_trip(scene)


def _validate_round_trip(scene):
    """Raise unless ``to_toml(scene)`` parses back to ``scene`` (key by key)."""
    try:
        back = tomllib.loads(to_toml(scene))
    except (tomllib.TOMLDecodeError, ValueError, RecursionError) as exc:
        raise SceneError(f"scene: the resolved scene does not write as valid TOML "
                         f"({str(exc).splitlines()[0]})") from None
    for section, table in scene.items():
        for key, value in table.items():
            if back.get(section, {}).get(key, _MISSING) != value:
                raise SceneError(f"{section}.{_label(key)} = {_show(value)}: cannot be "
                                 "written to scene.toml and read back unchanged")


_MISSING = object()


def _validate_bodies(scene):
    """Bodies must fit the channel and the grid."""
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
        check_extent("clot", d, margin, top=top)
    else:
        check_extent("clot", d, margin, x0, x1, top=top)
    ds = boundary_spacing(c)
    if ds > h and c["marker_spacing"] == 0 and c["markers_per_edge"] == 1:
        # (else markers fill the edges: surface.py)
        need = math.ceil(c["n_boundary"] * ds / h)
        raise SceneError(f"clot.n_boundary = {c['n_boundary']}: boundary beads {ds:.3g} apart "
                         f"on a grid of h = {h:.3g} let fluid leak through; need spacing "
                         f"<= h, i.e. n_boundary >= {need}, or markers along the edges "
                         "(clot.marker_spacing = 0.5)")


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
            return _toml_string(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        return repr(v)     # ints and floats: Python's spelling is TOML's
    lines = ["# resolved scene: defaults -> scene file -> command line"]
    for section, table in scene.items():
        lines.append(f"\n[{section}]")
        lines += [f"{k} = {fmt(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _toml_string(text):
    """``text`` as a TOML basic string: quotes, backslashes and every control character
    escaped (TOML forbids them raw), other characters as they are."""
    out = []
    for ch in text:
        o = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif o < 0x20 or o == 0x7F or 0xD800 <= o <= 0xDFFF:
            out.append(f"\\u{o:04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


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
