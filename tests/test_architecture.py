"""Architecture rules of the clot_petsc package, checked statically over the source tree.

The rules
---------
1. Encapsulation: no module reads another object's or module's underscore attributes
   (``other._x``), and no module imports an underscore name, except the compiled kernel
   modules ``clot_petsc._NAME`` built from ``csrc/NAME.pyx`` (the kernel layer).
2. Import graph: no import cycle among the package's modules, and the ``clot`` and
   ``ib`` sub-packages do not import each other.
3. References: every repository path quoted in the sources and docs exists, nothing
   points at the retired ``MODEL.md`` / ``docs/notes/``, and the sources and kernels do
   not cite development history (session or issue numbers).

Every checker is a pure function of source text (or of a ``{module: source}`` mapping),
so that each rule is also exercised on a small synthetic violation below: a check that
cannot fail proves nothing.  Nothing here imports the package itself, so the test runs
without PETSc or compiled kernels and takes well under a second.
"""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PKG_NAME = "clot_petsc"
PKG = SRC / PKG_NAME
CSRC = ROOT / "csrc"


# --------------------------------------------------------------------------- helpers
def _is_private(name):
    """Whether ``name`` is an underscore (non-public) name.

    Parameters
    ----------
    name : str
        An attribute, module or imported name.

    Returns
    -------
    bool
        True for ``_x`` and the name-mangled ``__x``; False for public names and for
        dunders such as ``__init__`` or ``__future__``, which are part of Python's
        protocol rather than someone's internals.
    """
    if not name.startswith("_"):
        return False
    return not (name.startswith("__") and name.endswith("__") and len(name) > 4)


def kernel_modules(csrc_dir=CSRC, package=PKG_NAME):
    """Names of the compiled kernel modules, derived from the ``.pyx`` files.

    setup.py builds every ``csrc/NAME.pyx`` into ``clot_petsc._NAME``; deriving the set
    from the folder (not a hard-coded list) keeps the exemption in step with the kernels.

    Parameters
    ----------
    csrc_dir : pathlib.Path
        The folder holding the Cython sources.
    package : str
        The package the extension modules are built into.

    Returns
    -------
    set of str
        Fully-qualified kernel module names, e.g. ``{"clot_petsc._bonds", ...}``.
    """
    return {f"{package}._{p.stem}" for p in Path(csrc_dir).glob("*.pyx")}


def source_modules(pkg_dir=PKG, src_dir=SRC):
    """Map every ``.py`` file of the package to its dotted module name.

    Parameters
    ----------
    pkg_dir : pathlib.Path
        The package folder (``src/clot_petsc``).
    src_dir : pathlib.Path
        The folder the package lives in, the root of the dotted names.

    Returns
    -------
    dict
        ``{module name: (path, source text, is_package)}``; a package's ``__init__.py``
        takes the package's own name, as Python's import system does.
    """
    mods = {}
    for path in sorted(Path(pkg_dir).rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(src_dir).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts.pop()
        mods[".".join(parts)] = (path, path.read_text(encoding="utf-8"), is_pkg)
    return mods


def resolve_from(module, is_package, level, target):
    """Absolute name of the module in ``from <level dots><target> import ...``.

    Parameters
    ----------
    module : str
        Dotted name of the importing module.
    is_package : bool
        Whether the importing module is a package ``__init__`` (then ``.`` is itself).
    level : int
        Number of leading dots (0 for an absolute import).
    target : str or None
        The dotted name after the dots (None for ``from . import x``).

    Returns
    -------
    str
        The absolute dotted name of the module imported from.
    """
    if level == 0:
        return target
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


# --------------------------------------------------------------- rule 1: encapsulation
# The receivers whose underscore attributes a class may touch: its own instance/class.
_OWN = {"self", "cls"}


def find_private_access(source, filename="<src>", module=None, is_package=False,
                        kernels=frozenset()):
    """Underscore attributes read off foreign objects, and underscore imports.

    Parameters
    ----------
    source : str
        Python source text.
    filename : str
        Name used in the reported locations.
    module : str, optional
        Dotted name of the module, needed to resolve relative imports; without it a
        relative import cannot be recognised as a kernel import and is flagged if it
        names anything private.
    is_package : bool
        Whether the source is a package ``__init__``.
    kernels : set of str
        Fully-qualified names of the compiled kernel modules, whose import is allowed.

    Returns
    -------
    list of str
        ``"file:line: expression"`` for every violation.

    Notes
    -----
    ``x._y`` is allowed only when ``x`` is the bare name ``self`` or ``cls``:
    ``self.stepper._phi2`` reaches into another object even though it starts at
    ``self``.  An attribute chain that spells a kernel module (``clot_petsc._bonds``)
    is the kernel layer, not a private attribute, and is allowed.
    """
    tree = ast.parse(source, filename=filename)
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _is_private(node.attr):
            if isinstance(node.value, ast.Name) and node.value.id in _OWN:
                continue
            expr = ast.unparse(node)
            if expr in kernels:
                continue
            bad.append(f"{filename}:{node.lineno}: {expr}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if (any(_is_private(p) for p in alias.name.split("."))
                        and alias.name not in kernels):
                    bad.append(f"{filename}:{node.lineno}: import {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            if module is not None or node.level == 0:
                base = resolve_from(module or "", is_package, node.level, node.module)
            else:
                base = None
            # ``from ._bonds import snap_bonds`` is the kernel layer; ``from ._util
            # import x`` imports from a private module and is not
            src_private = node.module and any(_is_private(p) for p in node.module.split("."))
            if src_private and base not in kernels:
                bad.append(f"{filename}:{node.lineno}: from {'.' * node.level}"
                           f"{node.module} import ...")
            for alias in node.names:
                if not _is_private(alias.name):
                    continue
                full = f"{base}.{alias.name}" if base else None
                if full in kernels:           # ``from . import _bonds``
                    continue
                bad.append(f"{filename}:{node.lineno}: from {'.' * node.level}"
                           f"{node.module or ''} import {alias.name}")
    return bad


def test_private_access_flags_synthetic_violations():
    """The encapsulation checker flags foreign underscore reads and imports."""
    kernels = {"pkg._bonds"}
    src = (
        "from . import _bonds\n"                  # kernel: allowed
        "from ._bonds import snap_bonds\n"        # kernel: allowed
        "import pkg._bonds as kb\n"               # kernel: allowed
        "from .util import _helper\n"             # private name: flagged (line 4)
        "from ._util import thing\n"              # private module: flagged (line 5)
        "from __future__ import annotations\n"    # dunder: allowed
        "class A:\n"
        "    def f(self, other):\n"
        "        self._x = 1\n"                   # own attribute: allowed
        "        y = other._x\n"                  # flagged (line 10)
        "        z = self.stepper._phi2\n"        # flagged (line 11)
        "        w = _bonds.snap_bonds(self._x)\n"  # public attr of a kernel: allowed
        "        v = pkg._bonds.snap_bonds\n"     # kernel spelled out: allowed
        "        return self.__dict__, cls._y\n"  # dunder / cls: allowed
    )
    bad = find_private_access(src, "m.py", module="pkg.m", kernels=kernels)
    assert [b.split(":")[1] for b in bad] == ["4", "5", "10", "11"], bad
    assert "m.py:10: other._x" in bad
    assert "m.py:11: self.stepper._phi2" in bad
    assert find_private_access("import a._b\n", "n.py") == ["n.py:1: import a._b"]


def test_kernel_modules_derived_from_csrc():
    """The kernel exemption is exactly the csrc/*.pyx files, with a leading underscore."""
    kernels = kernel_modules()
    assert kernels, "no csrc/*.pyx found"
    assert all(k.startswith(PKG_NAME + "._") for k in kernels)
    assert f"{PKG_NAME}._bonds" in kernels  # csrc/bonds.pyx


def test_no_private_access():
    """No module reads another object's underscore attributes or imports private names."""
    kernels = kernel_modules()
    bad = []
    for mod, (path, text, is_pkg) in source_modules().items():
        bad += find_private_access(text, str(path.relative_to(ROOT)), module=mod,
                                   is_package=is_pkg, kernels=kernels)
    assert not bad, (f"{len(bad)} underscore accesses across module/object boundaries:\n"
                     + "\n".join(bad))


# --------------------------------------------------------------- rule 2: import graph
def import_graph(modules, kernels=frozenset()):
    """Directed graph of the intra-package imports.

    Parameters
    ----------
    modules : dict
        ``{module name: source}`` or ``{module name: (path, source, is_package)}``; with
        plain sources a module is a package when another module's name extends it.
    kernels : set of str
        Compiled kernel modules; they import nothing of ours, so they are left out.

    Returns
    -------
    dict
        ``{module: {module it imports: first line number}}`` over the given modules.

    Notes
    -----
    Every import statement counts, at module level or inside a function: a deferred
    import only hides a cycle from the import system, it does not remove the coupling.
    ``from P import n`` is an edge to ``P.n`` when that is a module, and to ``P`` (its
    ``__init__``) when ``n`` is an attribute.  ``import P.Q`` is an edge to ``P.Q``.
    """
    info = {}
    for name, val in modules.items():
        if isinstance(val, tuple):
            info[name] = (val[1], val[2])
        else:
            info[name] = (val, any(o.startswith(name + ".") for o in modules))

    def owner(dotted):
        # the longest prefix of ``dotted`` that is one of our modules (``import P.Q.f``
        # cannot name a function, but ``from`` bases can overshoot a missing module)
        parts = dotted.split(".")
        for i in range(len(parts), 0, -1):
            cand = ".".join(parts[:i])
            if cand in info:
                return cand
        return None

    graph = {name: {} for name in info}
    for name, (text, is_pkg) in info.items():
        edges = graph[name]
        for node in ast.walk(ast.parse(text)):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = resolve_from(name, is_pkg, node.level, node.module)
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    targets.append(sub if (sub in info or sub in kernels) else base)
            for t in targets:
                if t in kernels:
                    continue
                dst = owner(t)
                if dst is not None and dst != name:
                    edges.setdefault(dst, node.lineno)
    return graph


def find_cycles(graph):
    """Strongly connected components of more than one module (Tarjan's algorithm).

    Parameters
    ----------
    graph : dict
        ``{node: iterable of successor nodes}``.

    Returns
    -------
    list of list of str
        Each cycle's modules, sorted, the cycles sorted by their first module.
    """
    index, low, on_stack, stack, sccs = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        # recursion is fine: the package has tens of modules, far below the limit
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(sccs)


def layer_violations(graph, lower, upper):
    """Imports between two sub-packages that must not know about each other.

    Parameters
    ----------
    graph : dict
        ``{module: {imported module: line}}`` from :func:`import_graph`.
    lower, upper : str
        Dotted names of the two sub-packages; imports in either direction are flagged.

    Returns
    -------
    list of str
        ``"importer:line -> imported"`` for every crossing import.
    """
    def inside(mod, pkg):
        return mod == pkg or mod.startswith(pkg + ".")

    bad = []
    for a, b in ((lower, upper), (upper, lower)):
        for src, edges in sorted(graph.items()):
            if inside(src, a):
                bad += [f"{src}:{line} -> {dst}" for dst, line in sorted(edges.items())
                        if inside(dst, b)]
    return bad


def _cycle_path(graph, comp):
    """One closed import path through a strongly connected component, for the message."""
    comp = set(comp)
    start = min(comp)
    # breadth-first search from start back to start inside the component
    prev, frontier, seen = {}, [start], {start}
    while frontier:
        nxt = []
        for v in frontier:
            for w in graph[v]:
                if w == start:
                    path = [start]
                    while v != start:
                        path.append(v)
                        v = prev[v]
                    return [start] + path[:0:-1] + [start]
                if w in comp and w not in seen:
                    seen.add(w)
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return sorted(comp)  # pragma: no cover - an SCC always closes


def test_import_checkers_flag_synthetic_violations():
    """The graph, cycle and layer checkers flag a two-module cycle and a crossing."""
    mods = {
        "pkg": "from . import a\n",
        "pkg.a": "from .b import thing\n",                   # a -> b (attribute)
        "pkg.b": "def f():\n    from . import a\n",          # b -> a, deferred
        "pkg.c": "import pkg.a\n",                            # absolute, dotted
        "pkg.clot": "",
        "pkg.clot.m": "from ..ib import k\nfrom .. import _kern, c\n",
        "pkg.ib": "",
        "pkg.ib.k": "from pkg import clot\n",
    }
    graph = import_graph(mods, kernels={"pkg._kern"})
    assert graph["pkg"] == {"pkg.a": 1}                      # __init__ -> submodule
    assert graph["pkg.a"] == {"pkg.b": 1}
    assert graph["pkg.b"] == {"pkg.a": 2}
    assert graph["pkg.c"] == {"pkg.a": 1}
    assert graph["pkg.clot.m"] == {"pkg.ib.k": 1, "pkg.c": 2}  # submodules; kernel skipped
    assert graph["pkg.ib.k"] == {"pkg.clot": 1}              # package -> its __init__
    assert find_cycles(graph) == [["pkg.a", "pkg.b"]]
    assert _cycle_path(graph, ["pkg.a", "pkg.b"]) == ["pkg.a", "pkg.b", "pkg.a"]
    assert layer_violations(graph, "pkg.clot", "pkg.ib") == [
        "pkg.clot.m:1 -> pkg.ib.k", "pkg.ib.k:1 -> pkg.clot"]
    assert find_cycles({"x": {}, "y": {"x": 1}}) == []


def test_resolve_relative_imports():
    """Relative imports resolve from a module's package, or from a package itself."""
    assert resolve_from("p.q.m", False, 1, "x") == "p.q.x"
    assert resolve_from("p.q.m", False, 2, None) == "p"
    assert resolve_from("p.q", True, 1, "x") == "p.q.x"
    assert resolve_from("p.q", True, 2, "y") == "p.y"
    assert resolve_from("p.q.m", False, 0, "os.path") == "os.path"


@pytest.fixture(scope="module")
def package_graph():
    """The real package's intra-package import graph."""
    return import_graph(source_modules(), kernels=kernel_modules())


def test_no_import_cycles(package_graph):
    """The package's modules import each other without any cycle."""
    cycles = find_cycles(package_graph)
    msg = "\n".join(f"cycle of {len(c)} modules: {', '.join(c)}\n  e.g. "
                    + " -> ".join(_cycle_path(package_graph, c)) for c in cycles)
    assert not cycles, f"{len(cycles)} import cycle(s):\n{msg}"


def test_clot_and_ib_layers_independent(package_graph):
    """clot_petsc.clot and clot_petsc.ib do not import from each other."""
    bad = layer_violations(package_graph, f"{PKG_NAME}.clot", f"{PKG_NAME}.ib")
    assert not bad, "imports between clot/ and ib/:\n" + "\n".join(bad)


# --------------------------------------------------------------- rule 3: references
# A repository path: one of the top-level folders, then path characters.  The
# look-behind keeps ``csrc/`` from matching as ``src/``, and skips paths that are only
# the tail of a longer one (``../docs/x``, URLs), which are not repository-root paths.
_REF = re.compile(r"(?<![\w./\-])(?:docs|bench|tests|run|csrc|src)/[\w./*?\-]*")
# A token followed by one of these is a template (``docs/{name}.md``), not a file.
_TEMPLATE = "{<$%"
_RETIRED = [re.compile(r"\bMODEL\.md\b"), re.compile(r"(?<![\w\-])docs/notes\b")]
_HISTORY = [re.compile(r"\b[Ss]ession \d+\b"), re.compile(r"\b[Ii]ssue #?\d+\b")]


def find_bad_references(text, filename="<text>", root=ROOT):
    """Repository paths in ``text`` that do not exist, and mentions of retired docs.

    Parameters
    ----------
    text : str
        The text to scan.
    filename : str
        Name used in the reported locations.
    root : pathlib.Path
        The repository root the paths are relative to.

    Returns
    -------
    list of str
        ``"file:line: path (why)"`` for every bad reference.

    Notes
    -----
    A path with a wildcard (``csrc/*.pyx``) must match at least one file.  Trailing
    dots are sentence punctuation, not part of the path.
    """
    root = Path(root)
    bad = []
    for lineno, line in enumerate(text.splitlines(), 1):
        for m in _REF.finditer(line):
            if m.end() < len(line) and line[m.end()] in _TEMPLATE:
                continue
            ref = m.group().rstrip(".")
            if any(ch in ref for ch in "*?"):
                exists = any(root.glob(ref.rstrip("/")))
            else:
                exists = (root / ref).exists()
            if not exists:
                bad.append(f"{filename}:{lineno}: {ref} (does not exist)")
        for pat in _RETIRED:
            for m in pat.finditer(line):
                bad.append(f"{filename}:{lineno}: {m.group()} (retired, must not be cited)")
    return bad


def find_history_mentions(text, filename="<text>"):
    """Mentions of development sessions or issue numbers.

    Parameters
    ----------
    text : str
        The text to scan.
    filename : str
        Name used in the reported locations.

    Returns
    -------
    list of str
        ``"file:line: match"`` for every mention; the code should say what and why,
        and the history belongs in version control.
    """
    return [f"{filename}:{lineno}: {m.group()}"
            for lineno, line in enumerate(text.splitlines(), 1)
            for pat in _HISTORY for m in pat.finditer(line)]


def reference_files():
    """The files whose path references are checked.

    Returns
    -------
    list of pathlib.Path
        The package's ``.py`` files, the Cython ``.pyx``/``.pxd`` sources, README.md and
        every Markdown file under docs/.  The generated ``csrc/*.c`` are left out: they
        copy the ``.pyx`` text, which is where a fix belongs.
    """
    files = [p for p in sorted(SRC.rglob("*.py")) if "__pycache__" not in p.parts]
    files += sorted(CSRC.glob("*.pyx")) + sorted(CSRC.glob("*.pxd"))
    files += [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
    return [p for p in files if p.is_file()]


def history_files():
    """The source files that must not cite development history.

    Returns
    -------
    list of pathlib.Path
        Every text file under src/ (Python, scene TOML, job scripts) and the Cython
        sources in csrc/ (not the generated C, which copies them).
    """
    text = {".py", ".pyx", ".pxd", ".toml", ".sh", ".md", ".txt", ".cfg"}
    files = [p for p in sorted(SRC.rglob("*"))
             if p.is_file() and p.suffix in text and "__pycache__" not in p.parts]
    return files + sorted(CSRC.glob("*.pyx")) + sorted(CSRC.glob("*.pxd"))


def test_reference_checkers_flag_synthetic_violations(tmp_path):
    """The reference checkers flag missing paths, retired docs and history mentions."""
    (tmp_path / "docs" / "benchmarks").mkdir(parents=True)
    (tmp_path / "docs" / "model.md").write_text("")
    (tmp_path / "csrc").mkdir()
    (tmp_path / "csrc" / "bonds.pyx").write_text("")
    text = ("See docs/model.md, csrc/*.pyx and docs/benchmarks/.\n"    # all exist
            "Numbers in docs/benchmarks/missing.md and bench/gone.py.\n"  # 2 missing
            "Written to docs/benchmarks/{name}.md; https://x.org/docs/a.md; ../run/y\n"
            "As MODEL.md says, see docs/notes/session3.md.\n")
    bad = find_bad_references(text, "t.md", root=tmp_path)
    assert bad == [
        "t.md:2: docs/benchmarks/missing.md (does not exist)",
        "t.md:2: bench/gone.py (does not exist)",
        "t.md:4: docs/notes/session3.md (does not exist)",
        "t.md:4: MODEL.md (retired, must not be cited)",
        "t.md:4: docs/notes (retired, must not be cited)",
    ], bad
    assert find_bad_references("the csrc/bonds.pyx kernel", root=tmp_path) == []
    hist = find_history_mentions("# fixed in session 7 (Issue #12); issue 3\n# sessions",
                                 "k.py")
    assert hist == ["k.py:1: session 7", "k.py:1: Issue #12", "k.py:1: issue 3"]


def test_references_resolve():
    """Every repository path cited in src/, csrc/, README.md and docs/ exists."""
    bad = []
    for path in reference_files():
        bad += find_bad_references(path.read_text(encoding="utf-8"),
                                   str(path.relative_to(ROOT)))
    assert not bad, f"{len(bad)} bad references:\n" + "\n".join(bad)


def test_no_development_history_in_sources():
    """Sources and kernels do not refer to development sessions or issue numbers."""
    bad = []
    for path in history_files():
        bad += find_history_mentions(path.read_text(encoding="utf-8"),
                                     str(path.relative_to(ROOT)))
    assert not bad, f"{len(bad)} history mentions:\n" + "\n".join(bad)
