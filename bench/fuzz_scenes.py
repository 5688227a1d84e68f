"""Fuzz the scene input: mutated scene files and overrides against the one-line contract.

The contract (README, 'Errors'): bad input gets a clear one-line error and exit status 2
before anything is written; good input checks (and runs) with finite results.  This
module holds the case generator shared with tests/test_fuzz_scenes.py and, run as a
script, a long campaign that writes docs/benchmarks/fuzz_scenes.md::

    .venv/bin/python bench/fuzz_scenes.py [--cases 5000] [--seed 0] [--runs 12]
                                          [--mpi-cases 600]

A *case* starts from a built-in scene's TOML and applies one mutation of a class in
:data:`CLASSES` (random keys and values, type swaps, deep nesting, bytes that are not
UTF-8, huge integers, NaN/inf, subnormal numbers, booleans in lists, path tricks for
names and files, point files good and bad, raw byte damage), either in the file or as a
command-line override.  :func:`check_case` runs ``check`` in this process (a few
milliseconds) and returns the failures of the contract, :func:`run_case` a 2-step ``run``
in a subprocess for the few cases that validate, and :func:`mpi_batch` (under
``mpiexec -n 2``, ``--mpi-batch N``) the same contract on every rank in-process.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import random
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE_DIR = ROOT / "src" / "clot_petsc" / "scenes"

#: the mutation classes, each a function of (rng, case) below
CLASSES = ("value", "type_swap", "unknown_key", "deep_nesting", "non_utf8", "huge_int",
           "non_finite", "denormal", "bool_in_list", "path_trick", "points_file",
           "raw_bytes", "override_syntax")


@dataclass
class Case:
    """One mutated input: a scene file (bytes), overrides, and files it refers to."""

    cls: str
    base: str
    text: bytes
    overrides: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)      # file name -> bytes (point files)
    what: str = ""

    def argv(self, scene_path, verb="check"):
        return [verb, str(scene_path)] + list(self.overrides)


# ----------------------------------------------------------------- TOML rendering
def toml_value(v):
    """``v`` as TOML source text; unlike clot_petsc.scene.to_toml it writes anything the
    fuzzer makes: huge integers as digits, nan/inf, nested lists, inline tables."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return _digits(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        out = []
        for ch in v:
            o = ord(ch)
            if ch in '"\\':
                out.append("\\" + ch)
            elif o < 0x20 or o == 0x7F:
                out.append(f"\\u{o:04x}")
            elif 0xD800 <= o <= 0xDFFF:
                out.append("?")
            else:
                out.append(ch)
        return '"' + "".join(out) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _digits(n):
    """str(n) without Python's 4300-digit limit (the fuzzer writes longer integers)."""
    if abs(n) < 10 ** 4000:
        return str(n)
    sign, n = ("-" if n < 0 else ""), abs(n)
    parts = []
    while n:
        n, r = divmod(n, 10 ** 1000)
        parts.append(r)
    return sign + str(parts[-1]) + "".join(f"{p:01000d}" for p in reversed(parts[:-1]))


def _key(k):
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_value(k)


def toml_file(data):
    """A dict of sections as a TOML file."""
    lines = []
    for section, table in data.items():
        lines.append(f"[{_key(section)}]")
        if isinstance(table, dict):
            lines += [f"{_key(k)} = {toml_value(v)}" for k, v in table.items()]
        lines.append("")
    return "\n".join(lines).encode("utf-8", "surrogatepass")


# ----------------------------------------------------------------- values
def _schema():
    from clot_petsc.scene import SCHEMA
    return SCHEMA


WEIRD_FLOATS = [float("nan"), float("inf"), -float("inf"), 5e-324, 1e-310, 2.2e-308,
                1e308, 1.7976931348623157e308, -0.0, 1e-30, 1e30, 1e31, 1e-31]
WEIRD_INTS = [0, -1, 1, 2 ** 31 - 1, 2 ** 31, 2 ** 63, 10 ** 19, 10 ** 400, -(10 ** 400),
              10 ** 5000]
PATHS = ["../..", "..", ".", "/", "a/../../b", "../../etc/x", "results/../..",
         "a\x00b", "\x00", "line\nbreak", "tab\tname", "x" * 256, "x" * 5000,
         "/tmp/" + "y" * 300, "ok_name", "with space", " lead", "trail ", "ünïcødé",
         "\u202eevil", "\udcff", "a/b", "a\\b", "-dash", "C:\\x", "~", "$HOME", "*", ""]


def random_text(rng, n=None):
    n = rng.randint(0, 40) if n is None else n
    pool = "abc_XYZ019 .-/\\\"'\n\t\x00\x01\x7f\u00e9\u4e2d\U0001f600\u202e\ufeff"
    return "".join(rng.choice(pool) for _ in range(n))


def random_value(rng, depth=0):
    """A value of any TOML type, biased towards the edges."""
    kind = rng.choice(["int", "float", "bool", "str", "list", "table", "edge_f",
                       "edge_i", "num"])
    if kind == "int":
        return rng.randint(-10 ** 6, 10 ** 6)
    if kind == "edge_i":
        return rng.choice(WEIRD_INTS)
    if kind == "float":
        return rng.uniform(-1e3, 1e3)
    if kind == "edge_f":
        return rng.choice(WEIRD_FLOATS)
    if kind == "num":
        return 10.0 ** rng.uniform(-40, 40) * rng.choice([1, -1])
    if kind == "bool":
        return rng.random() < 0.5
    if kind == "str":
        return rng.choice(PATHS + [random_text(rng)])
    if kind == "list" and depth < 3:
        return [random_value(rng, depth + 1) for _ in range(rng.randint(0, 4))]
    if kind == "table" and depth < 2:
        return {random_text(rng, 3) or "k": random_value(rng, depth + 1)}
    return rng.choice([0, 1.5, "x", True])


def plausible_value(rng, spec):
    """A value of the key's own type, often valid, sometimes just past the edge."""
    t = spec.type
    if t is bool:
        return rng.random() < 0.5
    if t is int:
        d = spec.default if isinstance(spec.default, int) else 0
        return rng.choice([d, d + 1, max(0, d - 1), 0, 1, 6, 8, 30, 2 ** 31 - 1, -1])
    if t is float:
        d = spec.default
        return rng.choice([d, d * 2, d / 2, 0.0, 1.0, 0.5, 1e-30, 1e30, -d])
    if t is str:
        if spec.allowed.startswith("one of"):
            names = re.findall(r"'([^']*)'", spec.allowed)
            return rng.choice(names + [names[0].upper(), ""])
        return rng.choice(PATHS[-10:])
    if t is list:
        return rng.choice([[], [1.0], [[0.5, 0.0], [1.0, 0.3], [1.5, 0.0]], [100, 200],
                           [1.0, 2.5]])
    return None


# ----------------------------------------------------------------- mutations
def _base(rng):
    paths = sorted(SCENE_DIR.glob("*.toml"))
    p = rng.choice(paths)
    return p.stem, p.read_bytes()


def _pick_key(rng):
    schema = _schema()
    section = rng.choice(sorted(schema))
    return section, rng.choice(sorted(schema[section]))


def _set(rng, case, section, key, value, as_override=None):
    """Put ``section.key = value`` in the file or on the command line."""
    if as_override is None:
        as_override = rng.random() < 0.5
    try:
        data = tomllib.loads(case.text.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError, RecursionError):
        as_override = True         # (an earlier mutation broke the file: edit the line)
    if as_override:
        case.overrides.append(f"{section}.{key}={toml_value(value)}")
    else:
        data.setdefault(section, {})
        if isinstance(data[section], dict):
            data[section][key] = value
        case.text = toml_file(data)
    case.what = f"{section}.{key} = {toml_value(value)[:60]}"


def m_value(rng, case):
    section, key = _pick_key(rng)
    spec = _schema()[section][key]
    v = plausible_value(rng, spec) if rng.random() < 0.7 else random_value(rng)
    _set(rng, case, section, key, v)


def m_type_swap(rng, case):
    section, key = _pick_key(rng)
    _set(rng, case, section, key, random_value(rng))


def m_unknown_key(rng, case):
    schema = _schema()
    if rng.random() < 0.5:
        section = rng.choice(sorted(schema))
        key = rng.choice([random_text(rng, 5) or "zz", sorted(schema[section])[0] + "x",
                          "a.b", "x" * 300])
    else:
        section, key = rng.choice([random_text(rng, 4) or "s", "domian", "x" * 200]), "k"
    if rng.random() < 0.5:
        case.overrides.append(f"{section}.{key}={toml_value(random_value(rng))}")
    else:
        case.text += f"\n[{_key(section)}]\n{_key(key)} = 1\n".encode("utf-8", "replace")
    case.what = f"unknown {section[:20]!r}.{key[:20]!r}"


def m_deep_nesting(rng, case):
    n = rng.choice([3, 4, 5, 10, 100, 500, 990, 1000, 5000, 100000])
    section, key = rng.choice([("clot", "vertices"), ("clot", "centers"),
                               ("output", "snapshots"), ("domain", "nx")])
    text = "[" * n + "1" + "]" * n
    if rng.random() < 0.3:
        case.overrides.append(f"{section}.{key}={text}")
    else:                          # (a placeholder string, swapped for the raw nest)
        _set(rng, case, section, key, "@@NEST@@", as_override=False)
        case.text = case.text.replace(b'"@@NEST@@"', text.encode())
    case.what = f"{section}.{key} nested {n} deep"


def m_non_utf8(rng, case):
    bad = rng.choice([b"\xff", b"\xfe\xff", b"\xc3", b"\xc3\x28", b"\xed\xa0\x80",
                      b"\xf8\x88\x80\x80\x80", b"\x80", b"\xe9", b"\xc0\xaf"])
    lines = case.text.split(b"\n")
    k = rng.randrange(len(lines) + 1)
    where = rng.choice(["comment", "string", "anywhere"])
    if where == "comment":
        lines.insert(k, b"# caf" + bad + b" note")
    elif where == "string":
        case.text = case.text.replace(b'name = "', b'name = "' + bad, 1)
        case.what = f"non-UTF-8 {bad!r} in a string"
        return
    else:
        pos = rng.randrange(len(case.text) + 1)
        case.text = case.text[:pos] + bad + case.text[pos:]
        case.what = f"non-UTF-8 {bad!r} at byte {pos}"
        return
    case.text = b"\n".join(lines)
    case.what = f"non-UTF-8 {bad!r} in a comment"


def m_huge_int(rng, case):
    section, key = _pick_key(rng)
    v = rng.choice([10 ** rng.choice([10, 19, 30, 31, 308, 309, 400, 4299, 4301, 6000]),
                    2 ** 31, 2 ** 63, -(10 ** 400)])
    _set(rng, case, section, key, v)


def m_non_finite(rng, case):
    v = rng.choice([float("nan"), float("inf"), -float("inf")])
    choice = rng.random()
    if choice < 0.3:
        _set(rng, case, "clot", "vertices", [[0.8, 0.0], [1.0, v], [1.2, 0.0]])
        _set(rng, case, "clot", "shape", "polygon", as_override=True)
    elif choice < 0.4:
        _set(rng, case, "clot", "centers", [1.0, v])
    else:
        section, key = rng.choice([("lysis", "rate_per_s"), ("lysis", "stretch_factor"),
                                   ("clot", "interior_spacing"), ("flow", "pulse_amplitude"),
                                   ("clot", "snap_ratio")]) if rng.random() < 0.6 \
            else _pick_key(rng)
        _set(rng, case, section, key, v)


def m_denormal(rng, case):
    v = rng.choice([5e-324, 1e-320, 1e-310, 2.2e-308, 1e-300, 1e-31])
    section, key = rng.choice([("flow", "Re"), ("domain", "lx"), ("domain", "ly"),
                               ("time", "dt"), ("flow", "mean_speed"), ("units", "mu"),
                               ("clot", "a")]) if rng.random() < 0.6 else _pick_key(rng)
    _set(rng, case, section, key, v)


def m_bool_in_list(rng, case):
    section, key, v = rng.choice([
        ("output", "snapshots", [100, True]), ("output", "snapshots", [False]),
        ("clot", "centers", [1.0, True]), ("clot", "vertices", [[0.8, 0], [1.0, True],
                                                                [1.2, 0]]),
        ("clot", "vertices", [[True, False], [1, 1], [2, 0]])])
    _set(rng, case, section, key, v)


def m_path_trick(rng, case):
    section, key = rng.choice([("scene", "name"), ("output", "dir"), ("clot", "points_file"),
                               ("scene", "description")])
    _set(rng, case, section, key, rng.choice(PATHS))
    if key == "points_file":
        _set(rng, case, "clot", "shape", "points", as_override=True)


def _beads(rng, inside=True):
    """A small semi-elliptic bead cloud at x ~ 1 (inside a 5 x 1 channel) or moved out."""
    rows = [(x, 0.0, 2) for x in [0.8 + 0.05 * k for k in range(9)]]
    rows += [(1 + 0.2 * math.cos(t), 0.2 * math.sin(t), 1)
             for t in [0.1 + k * (math.pi - 0.2) / 19 for k in range(20)]]
    rows += [(0.9 + 0.2 * k / 3, 0.08, 0) for k in range(4)]
    if not inside:
        dx, dy = rng.choice([(4.0, 0.0), (-0.9, 0.0), (0.0, -0.1), (0.0, 0.85), (1e6, 0)])
        rows = [(x + dx, y + dy, k) for x, y, k in rows]
    return rows


def m_points_file(rng, case):
    import numpy as np
    form = rng.choice(["npy", "csv", "txt", "npy_bad", "text_bad", "missing"])
    rows = _beads(rng, inside=rng.random() < 0.5)
    name = f"beads.{'npy' if form.startswith('npy') else 'csv' if form == 'csv' else 'txt'}"
    if form == "npy":
        buf = io.BytesIO()
        np.save(buf, np.array(rows))
        case.extra[name] = buf.getvalue()
    elif form == "npy_bad":
        buf = io.BytesIO()
        bad = rng.choice([np.array(rows)[:, :2], np.array([[1.0, np.nan, 0]] * 5),
                          np.array(["a", "b"]), np.array([[1, 2, 7]] * 4),
                          np.array([object()], dtype=object), np.zeros((0, 3))])
        np.save(buf, bad, allow_pickle=True)
        case.extra[name] = buf.getvalue() if rng.random() < 0.8 else buf.getvalue()[:40]
    elif form in ("csv", "txt"):
        sep = "," if form == "csv" else " "
        head = "x,y,kind\n" if rng.random() < 0.5 else ""
        case.extra[name] = (head + "\n".join(sep.join(map(repr, r)) for r in rows)
                            + "\n").encode()
    elif form == "text_bad":
        case.extra[name] = rng.choice([b"\xff\xfe garbage", b"1,2\n3,4\n", b"nan,0,1\n" * 5,
                                       b"", b"x,y,kind\n", b"1,2,3,4\n" * 4,
                                       b"0.5,0.1,1.5\n" * 4, b"1e999,0,1\n" * 4])
    path = "missing.csv" if form == "missing" else name
    _set(rng, case, "clot", "points_file", path, as_override=True)
    _set(rng, case, "clot", "shape", "points", as_override=True)
    case.what = f"points file ({form})"


def m_raw_bytes(rng, case):
    t = bytearray(case.text)
    for _ in range(rng.randint(1, 4)):
        op = rng.choice(["flip", "insert", "delete"])
        pos = rng.randrange(len(t) + 1)
        if op == "flip" and pos < len(t):
            t[pos] = rng.randrange(256)
        elif op == "insert":
            t[pos:pos] = bytes([rng.randrange(256)])
        elif op == "delete" and pos < len(t):
            del t[pos]
    case.text = bytes(t)
    case.what = "raw byte damage"


def m_override_syntax(rng, case):
    case.overrides.append(rng.choice([
        "=5", "flow.Re", "flow.Re=", "flow.Re==3", "Re=1\nRe=2", "seed=1", "enabled=true",
        "flow.=3", ".Re=3", "flow.Re=[1,", "flow.Re=1 # c", "flow.Re=\"3\"", "nx=0x10",
        "nx=1_000", "flow.Re=1e", "time.steps=+5", "dt=1979-05-27", "flow.Re={a=1}",
        "scene.name=" + "n" * 300, "flow.Re=" + "9" * 5000, "x" * 10000 + "=1"]))
    case.what = f"override {case.overrides[-1][:50]!r}"


MUTATE = {name: globals()[f"m_{name}"] for name in CLASSES}


def make_case(rng, cls=None):
    """A random case (``cls``: one of CLASSES, default drawn too)."""
    cls = cls or rng.choice(CLASSES)
    base, text = _base(rng)
    case = Case(cls, base, text)
    MUTATE[cls](rng, case)
    if rng.random() < 0.2:          # a second mutation on top, of any class
        MUTATE[rng.choice(CLASSES)](rng, case)
    return case


# ----------------------------------------------------------------- evaluation
def write_case(case, folder):
    """Write the scene file and its extra files into ``folder``; the scene's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in case.extra.items():
        (folder / name).write_bytes(data)
    scene = folder / "scene_under_test.toml"
    scene.write_bytes(case.text)
    return scene


def _files(folder):
    return {p.relative_to(folder) for p in Path(folder).rglob("*")}


def _estimates_finite(stdout):
    """Failures in the '# ...' estimate lines of `check` (a nan or an inf in them)."""
    bad = [ln for ln in stdout.splitlines()
           if ln.startswith("#") and re.search(r"\b(nan|inf)\b", ln, re.I)]
    return [f"non-finite estimate: {bad[0][:100]}"] if bad else []


def check_case(case, folder):
    """Run ``check`` on ``case`` in this process; (outcome, failures, stderr line).

    Outcome is 'ok' (exit 0) or 'refused' (exit 2); failures lists what broke the
    contract: another exit status, not exactly one line on stderr, a traceback, a file
    written, a non-finite estimate, or a resolved scene that does not read back.
    """
    from clot_petsc import cli
    folder = Path(folder)
    scene = write_case(case, folder)
    before = _files(folder)
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(folder)                       # a default results/ folder would land here
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(case.argv(scene))
            except SystemExit as exc:      # argparse
                rc = exc.code
    except Exception as exc:               # anything escaping main is a failure
        rc, err = "exception", io.StringIO(f"{type(exc).__name__}: {exc}")
    finally:
        os.chdir(cwd)
    return judge(rc, out.getvalue(), err.getvalue(), before, _files(folder))


def judge(rc, stdout, stderr, before, after):
    """Apply the contract to one finished command."""
    fails, lines = [], stderr.strip().splitlines()
    if "Traceback" in stderr:
        fails.append("traceback on stderr")
    if after - before:
        fails.append(f"files written: {sorted(map(str, after - before))[:3]}")
    if rc == 0:
        fails += _estimates_finite(stdout)
        toml_part = stdout.split("\n# estimates")[0]
        if toml_part.strip():
            try:
                tomllib.loads(toml_part)
            except (tomllib.TOMLDecodeError, ValueError) as exc:
                fails.append(f"resolved scene is not TOML: {exc}")
        return "ok", fails, ""
    if rc == 2:
        if len(lines) != 1 or not lines[0].startswith("clot_petsc: error:"):
            fails.append(f"exit 2 with {len(lines)} stderr lines: {stderr[:200]!r}")
        return "refused", fails, lines[0] if lines else ""
    fails.append(f"exit status {rc}: {stderr.strip()[-300:]!r}")
    return f"exit {rc}", fails, lines[-1] if lines else ""


def runnable(case, folder):
    """Whether a case that passes `check` is small enough for a 2-step test run."""
    from clot_petsc import scene as sc
    from clot_petsc.checks import estimates
    path = write_case(case, folder)
    try:
        s = sc.resolve(str(path), case.overrides)
        e = estimates(s, ranks=1)
    except Exception:
        return False
    d = s["domain"]
    return (d["nx"] * d["ny"] <= 40000 and e.get("beads", 0) <= 3000
            and e["memory_per_rank_bytes"] < 400 * 2 ** 20 and s["time"]["check_stability"]
            and e["advective_cfl"] <= 1.0)


def run_case(case, folder, n=None, timeout=300):
    """A 2-step ``run`` of ``case`` in a subprocess (``n`` ranks through run/mpiexec).

    Returns (outcome, failures).  An exit 1 that says "run stopped" (the physics blew
    up: a valid scene may be unstable) is reported as 'stopped', not as a failure.
    """
    folder = Path(folder)
    scene = write_case(case, folder)
    out = folder / "out"
    argv = case.argv(scene, "run") + ["time.steps=2", "output.plots=false", "--quiet",
                                      "--out", str(out)]
    cmd = [sys.executable, "-m", "clot_petsc"] + argv
    if n is not None:
        cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(n)] + cmd
    before = _files(folder)
    # env: Python's copy of the environment, without what MPI's initialisation in this
    # process set at the C level (a child mpiexec would take itself for one of its ranks)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=folder,
                       env=dict(os.environ))
    after = _files(folder)
    fails, lines = [], p.stderr.strip().splitlines()
    if "Traceback" in p.stderr:
        fails.append("traceback on stderr")
    if p.returncode == 0:
        try:
            s = json.loads((out / "summary.json").read_text())
            if not (s["steps"] == 2 and math.isfinite(s["max_divergence"])):
                fails.append(f"summary not finite: {s}")
        except (OSError, ValueError, KeyError) as exc:
            fails.append(f"no summary: {exc}")
        return "ok", fails
    if p.returncode == 2:
        if after - before:
            fails.append(f"files written: {sorted(map(str, after - before))[:3]}")
        # one line on any number of ranks (run/mpiexec silences OpenMPI's own banner)
        if len(lines) != 1 or not lines[0].startswith("clot_petsc: error:"):
            fails.append(f"exit 2 with {len(lines)} stderr lines: {p.stderr[:300]!r}")
        return "refused", fails
    if p.returncode == 1 and any(ln.startswith("clot_petsc: run stopped:") for ln in lines):
        return "stopped", fails
    fails.append(f"exit {p.returncode}: {p.stderr.strip()[-300:]!r}")
    return f"exit {p.returncode}", fails


# ----------------------------------------------------------------- on several ranks
def _in_process(argv, folder):
    """``python -m clot_petsc ARGV`` in this process, in ``folder``: (rc, out, err)."""
    from clot_petsc import cli
    out, err, cwd = io.StringIO(), io.StringIO(), os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(argv)
            except SystemExit as exc:
                rc = exc.code
    except Exception as exc:              # anything escaping main is a failure
        rc, err = "exception", io.StringIO(f"{type(exc).__name__}: {exc}")
    finally:
        os.chdir(cwd)
    return rc, out.getvalue(), err.getvalue()


def mpi_batch(count, seed, tmp):
    """The contract on every rank of COMM_WORLD (run under mpiexec), ``count`` cases of
    a seeded stream, each in this process on every rank: ``check``, and for a case that
    ``check`` refuses also ``run`` (refused before anything is built).  Every rank must
    give the same exit status; rank 0 at most the one line, the other ranks nothing;
    and a refused ``run`` leaves no file (its results folder not even made).

    Returns (on rank 0) a list of (case number, class, what, failures) for the cases
    that broke it, and a Counter of outcomes; None elsewhere.
    """
    import collections
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    rng = random.Random(seed)
    failures, outcomes = [], collections.Counter()
    for k in range(count):
        case = make_case(rng, CLASSES[k % len(CLASSES)])
        folder = Path(tmp) / f"m{k}"
        if rank == 0:
            scene = write_case(case, folder)
        comm.Barrier()
        scene = folder / "scene_under_test.toml"
        fails = []
        for verb in ("check", "run"):
            before = _files(folder) if rank == 0 else None
            argv = case.argv(scene, verb)
            if verb == "run":
                argv += ["time.steps=2", "output.plots=false", "--quiet", "--out",
                         str(folder / "out")]
            rc, out, err = _in_process(argv, folder)
            comm.Barrier()
            got = comm.gather((rc, err), root=0)
            if rank == 0:
                if len({g[0] for g in got}) != 1:
                    fails.append(f"{verb}: exit statuses differ across ranks {[g[0] for g in got]}")
                if any(g[1].strip() for g in got[1:]):
                    fails.append(f"{verb}: rank 1 printed {got[1][1][:200]!r}")
                if verb == "check":
                    outcome, f, _ = judge(rc, out, err, before, _files(folder))
                else:
                    outcome, f, _ = judge(rc, "", err, before, _files(folder))
                    if (folder / "out").exists():
                        f.append("run: the results folder was made")
                fails += [f"{verb}: {x}" for x in f]
                outcomes[f"{verb} {outcome}"] += 1
            refused = comm.bcast(rc == 2 if rank == 0 else None, root=0)
            if not refused:
                break                     # (a valid scene is not run in this process)
        if rank == 0 and fails:
            failures.append((k, case.cls, case.what, fails))
    return (failures, outcomes) if rank == 0 else None


# ----------------------------------------------------------------- campaign
def main(argv=None):
    import argparse
    import collections
    import tempfile
    import time
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", type=int, default=12, help="2-step runs of validating cases")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "fuzz_scenes.md"))
    ap.add_argument("--mpi-batch", type=int, default=None, metavar="N",
                    help="(under mpiexec) N cases on every rank in this process; print "
                         "a JSON report, write no table")
    ap.add_argument("--mpi-cases", type=int, default=600,
                    help="cases of the campaign's 2-rank batch (0: none)")
    args = ap.parse_args(argv)
    sys.argv = [sys.argv[0]]               # (petsc4py.init reads nothing of ours)
    if args.mpi_batch is not None:
        import tempfile
        from mpi4py import MPI
        tmp = tempfile.mkdtemp() if MPI.COMM_WORLD.Get_rank() == 0 else None
        tmp = MPI.COMM_WORLD.bcast(tmp, root=0)
        res = mpi_batch(args.mpi_batch, args.seed, tmp)
        if res is not None:
            import shutil
            shutil.rmtree(tmp, ignore_errors=True)
            failures, outcomes = res
            print(json.dumps({"cases": args.mpi_batch, "outcomes": dict(outcomes),
                              "failures": [list(f) for f in failures[:20]],
                              "n_failures": len(failures)}))
        return 0
    rng = random.Random(args.seed)
    table = collections.defaultdict(collections.Counter)
    failures, messages, runs = [], collections.Counter(), []
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.cases):
            case = make_case(rng, CLASSES[k % len(CLASSES)])
            folder = Path(tmp) / f"c{k}"
            outcome, fails, line = check_case(case, folder)
            table[case.cls][outcome] += 1
            if line:
                msg = line.split(": ", 2)[-1].replace(str(folder), "<dir>")
                messages[re.sub(r"[-+]?\d[\d.e+-]*", "N", msg)[:70]] += 1
            if fails:
                failures.append((k, case, fails))
            if outcome == "ok" and len(runs) < args.runs and runnable(case, folder):
                n = 2 if len(runs) % 3 == 2 else None
                runs.append((k, case, n) + run_case(case, Path(tmp) / f"r{k}", n=n))
    mpi = mpi_campaign(args.mpi_cases, args.seed + 1) if args.mpi_cases else None
    wall = time.time() - t0
    write_report(args, table, failures, messages, runs, wall, mpi)
    print(f"{args.cases} cases, {len(failures)} failures, {len(runs)} runs "
          f"({sum(bool(r[4]) for r in runs)} failed)"
          + (f", {mpi['cases']} cases on 2 ranks ({mpi['n_failures']} failures)" if mpi
             else "") + f" in {wall:.0f} s; {args.out}")
    return 1 if failures or any(r[4] for r in runs) or (mpi and mpi["n_failures"]) else 0


def mpi_campaign(count, seed, n=2, timeout=1200):
    """:func:`mpi_batch` of ``count`` cases under ``run/mpiexec -n n``; its JSON report
    (``n_failures`` counts a failed batch as one failure, with its output)."""
    cmd = [str(ROOT / "run" / "mpiexec"), "-n", str(n), sys.executable, __file__,
           "--mpi-batch", str(count), "--seed", str(seed)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                       env=dict(os.environ))
    try:
        return json.loads(p.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        return {"cases": count, "outcomes": {}, "n_failures": 1,
                "failures": [[None, "batch", "", [f"exit {p.returncode}: "
                                                   f"{p.stderr[-500:]!r}"]]]}


def write_report(args, table, failures, messages, runs, wall, mpi=None):
    outcomes = sorted({o for c in table.values() for o in c})
    lines = ["# Scene input fuzzing", "",
             f"`.venv/bin/python bench/fuzz_scenes.py --cases {args.cases} --seed "
             f"{args.seed} --runs {args.runs} --mpi-cases {args.mpi_cases}` ({wall:.0f} s, "
             "1 rank for `check`, then a batch on 2 ranks; the "
             "generator is the one tests/test_fuzz_scenes.py draws a few hundred cases "
             "from).", "",
             "Each case is a built-in scene's TOML with one mutation (a fifth of them a "
             "second one on top), as a file edit or a command-line override; `check` runs "
             "in-process, and a few cases that validate and are small also `run` 2 steps "
             "in a subprocess (every third on 2 ranks).  The contract: exit 0 with finite "
             "estimates and a resolved scene that reads back as TOML, or exit 2 with "
             "exactly one line on stderr, no traceback, nothing written.", "",
             "## Outcomes of `check` by mutation class", "",
             "| class | cases | " + " | ".join(outcomes) + " |",
             "|---|---:|" + "---:|" * len(outcomes)]
    for cls in CLASSES:
        c = table.get(cls, {})
        lines.append(f"| {cls} | {sum(c.values())} | "
                     + " | ".join(str(c.get(o, 0)) for o in outcomes) + " |")
    total = collections_sum(table)
    lines += ["", f"Failures of the contract: **{len(failures)}** of {total} cases.", ""]
    for k, case, fails in failures[:30]:
        lines.append(f"- case {k} ({case.cls}, {case.base}, {case.what[:60]!r}): "
                     f"{'; '.join(fails)[:200]}")
    lines += ["", "## 2-step runs of validating cases", "",
              "| case | class | mutation | ranks | outcome | failures |",
              "|---:|---|---|---:|---|---|"]
    for k, case, n, outcome, fails in runs:
        what = case.what[:50].replace("|", "\\|").replace("\n", " ")
        lines.append(f"| {k} | {case.cls} | `{what}` | {n or 1} | {outcome} | "
                     f"{'; '.join(fails)[:120] or 'none'} |")
    if mpi:
        lines += ["", f"## The same contract on 2 ranks ({mpi['cases']} cases, seed "
                  f"{args.seed + 1})", "",
                  "Under `run/mpiexec -n 2`, each case in-process on both ranks: `check`, and "
                  "for a case that `check` refuses also `run` (refused before anything is "
                  "built).  Both ranks must exit alike; rank 0 prints the one line, rank 1 "
                  "nothing; a refused `run` leaves no file and makes no folder.", "",
                  "| verb | outcome | cases |", "|---|---|---:|"]
        for key in sorted(mpi["outcomes"]):
            verb, outcome = key.split(" ", 1)
            lines.append(f"| {verb} | {outcome} | {mpi['outcomes'][key]} |")
        lines += ["", f"Failures on 2 ranks: **{mpi['n_failures']}**.", ""]
        for k, cls, what, fails in mpi["failures"][:20]:
            lines.append(f"- case {k} ({cls}, {str(what)[:60]!r}): {'; '.join(fails)[:200]}")
    lines += ["", "## Most frequent refusals (numbers shown as N)", ""]
    for msg, count in messages.most_common(25):
        lines.append(f"- {count} x `{msg.strip()}`")
    Path(args.out).write_text("\n".join(lines) + "\n")


def collections_sum(table):
    return sum(sum(c.values()) for c in table.values())


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    sys.exit(main())
