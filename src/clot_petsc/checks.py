"""Stability and cost estimates of a scene, for ``check`` and for the start of a run.

* Advective CFL at the peak of the inflow profile: the advection terms are explicit, so a
  step above CFL 1 is refused before anything runs (``time.check_stability = false``
  lets it through, for studies of the instability itself).
* The explicit (thesis) clot coupling's dashpot limit (docs/model.md, 'Coupling' and
  'Stability checks'): eta_c = 2 h^2 / (C dt).  ``C_DASHPOT`` is calibrated on the
  measured onset (docs/benchmarks/coupling_stability.md: stable at eta* = 2.85, unstable
  at 9.5 with h = 0.02, dt = 1e-3), taking the stable side, so the prediction errs
  towards caution.  The explicit coupling past this limit gets a warning with the
  numbers (it is kept to reproduce the thesis); the default implicit coupling has no such
  limit.
* Viscosity is implicit in both schemes: no diffusive limit.
* Memory per rank, calibrated on measured peaks (VmHWM; docs/benchmarks/large.md):
  the interpreter and libraries (``BASE_BYTES``), the rank's share of the grid
  (``CELL_BYTES`` a cell: ~20 grid vectors and 9 assembled matrices; more on several
  ranks, ``CELL_BYTES_PARALLEL``), and the clot, which
  is replicated on every rank: ``BEAD_BYTES`` a bead (network, SNES Jacobian and its
  factorisation, the stiffness and its interior factorisation), a fixed
  ``CLOT_FIXED_BYTES`` (work arrays), the blocked interior solves that form the dense
  condensed stiffness (at most 3 blocks of DENSE_BLOCK_DOUBLES) and the dense marker-space
  matrices of the implicit solve, (2 nb)^2 doubles each: 5 for the dense mode (N, C,
  C (I + N C)^{-1} and the solve's copies), 4 for the Krylov mode (K, C, I + G C, its LU)
  plus its GMRES basis.  Checked within 30 % of the measured peak from 250 x 50 to
  4000 x 800 and up to 1e5 beads (tests/test_large.py, bench/large.py).
"""
from __future__ import annotations

import math

from .errors import SceneError
from .scene import boundary_spacing, to_toml

#: C of eta_c = 2 h^2 / (C dt), from the measured onset (see module docstring)
C_DASHPOT = 0.28
#: memory model (module docstring): bytes per rank, per cell, per bead, per clot
BASE_BYTES = 95 * 2 ** 20
CELL_BYTES = 700
#: on several ranks a cell costs more: the parallel fast solver's partition solve keeps
#: its spikes and the rows of its reduced systems per mode (calibrated on the 2-rank
#: peaks of docs/benchmarks/large.md, like the rest of the model)
CELL_BYTES_PARALLEL = 950
BEAD_BYTES = 8 * 2 ** 10
CLOT_FIXED_BYTES = 16 * 2 ** 20
#: interior beads per min_spacing^2 of the builders' default fill (clot/network.py)
FILL_DENSITY = 0.5


#: ab2cn with an immersed body: the largest dt / (Re h^2) it runs without a warning
#: (a burst of marker motion measured at 4, none at 0.4: docs/benchmarks/creep.md)
VISCOUS_CN_MAX = 1.0


def _ranks():
    """MPI ranks of this run (1 without MPI)."""
    try:
        from mpi4py import MPI
        return MPI.COMM_WORLD.Get_size()
    except ImportError:  # pragma: no cover - mpi4py is a dependency
        return 1


def clot_size(clot):
    """(clots, beads, boundary beads, interior beads) a [clot] section builds, estimated.

    The builders' default fill: FILL_DENSITY beads per (interior spacing)^2 of area,
    anchors every boundary spacing along the base; a point file is counted as it is.
    """
    count = max(1, len(clot["centers"]))
    if clot["shape"] == "points":
        from .clot.network import count_points     # (a .npy is binary: its header counts)
        n = count_points(clot["points_file"])
        return 1, n, n // 4, n // 2
    ds = boundary_spacing(clot)
    d = clot["interior_spacing"] * ds
    if clot["shape"] == "semi_ellipse":
        area, base = 0.5 * math.pi * clot["a"] * clot["b"], 2 * clot["a"]
    else:
        V = clot["vertices"]
        area = 0.5 * abs(sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(V, V[1:] + V[:1])))
        base = sum(abs(q[0] - p[0]) for p, q in zip(V, V[1:] + V[:1])
                   if p[1] == 0 and q[1] == 0)
    nb = clot["n_boundary"]
    interior = int(FILL_DENSITY * area / d ** 2)
    beads = nb + (round(base / ds) + 1 if base else 0) + interior
    return count, count * beads, count * nb, count * interior


def marker_groups(clot, ly):
    """The clots of each group of the dense marker solve, in order along the channel:
    clots whose x extents lie more than ``GROUP_GAP`` channel heights apart are
    separate groups (clot_petsc.ib.implicit), each with its own dense matrices."""
    from .ib.implicit import GROUP_GAP
    centers = sorted(clot["centers"]) or [None]
    if clot["shape"] == "semi_ellipse":
        lo, hi = -clot["a"], clot["a"]
    elif clot["shape"] == "polygon":
        xs = [p[0] for p in clot["vertices"]]
        lo, hi = min(xs) - sum(xs) / len(xs), max(xs) - sum(xs) / len(xs)
    else:
        return [len(centers)]
    if centers[0] is None:
        return [1]
    groups, reach = [1], centers[0] + hi
    for x in centers[1:]:
        if x + lo - reach > GROUP_GAP * ly:
            groups.append(1)
        else:
            groups[-1] += 1
        reach = x + hi
    return groups


def _dense_mode(clot, largest):
    """Whether the implicit solve is the dense one, its largest group having ``largest``
    boundary beads."""
    from .ib.implicit import AUTO_DENSE_MAX
    solver = clot["implicit_solver"]
    return solver == "dense" or (solver == "auto" and largest <= AUTO_DENSE_MAX)


def _marker_bytes(clot, nb, interior, groups):
    """Dense marker-space matrices of the implicit solve (of each group of clots, as
    :func:`marker_groups` gives them) and the blocked interior solves that form the
    dense K_eff (module docstring)."""
    if clot["coupling"] != "implicit":
        return 0
    from .markerspace import DENSE_BLOCK_DOUBLES
    from .ib.implicit import RESTART
    per_clot = nb / sum(groups)
    m = 2 * nb
    blocks = 3 * 8 * min(m * 2 * interior, DENSE_BLOCK_DOUBLES)  # right sides, solutions
    if _dense_mode(clot, max(groups) * per_clot):
        return blocks + sum(5 * (2 * g * per_clot) ** 2 * 8 for g in groups)
    return blocks + 4 * m * m * 8 + 3 * min(RESTART, m) * m * 8


def estimates(scene, ranks=None):
    """Predicted limits and costs of a scene, as a dict of numbers.

    ``ranks``: the number of MPI ranks the memory is estimated for (default: this run's).
    ``memory_per_rank_bytes`` is the largest rank's; ``memory_bytes`` the sum over ranks.
    """
    d, fl, tm = scene["domain"], scene["flow"], scene["time"]
    hx, hy = d["lx"] / d["nx"], d["ly"] / d["ny"]
    h = min(hx, hy)
    peak = {"uniform": 1.0}.get(fl["inflow"], 1.5)  # Poiseuille peak / mean
    umax = peak * fl["mean_speed"] * (1.0 + fl["pulse_amplitude"])
    n = d["nx"] * d["ny"]
    P = _ranks() if ranks is None else int(ranks)
    # ~20 grid vectors, 9 assembled matrices of <= 5 nonzeros a row (12 bytes each)
    cell = CELL_BYTES if P == 1 else CELL_BYTES_PARALLEL
    fluid = n * cell
    per_rank = BASE_BYTES + math.ceil(n / P) * cell
    e = {"hx": hx, "hy": hy, "cell_reynolds": fl["Re"] * umax * max(hx, hy),
         "viscous_number": tm["dt"] / (fl["Re"] * h * h),
         "advective_cfl": tm["dt"] * umax / h, "dt_advective_limit": h / umax,
         "ranks": P, "memory_fluid_bytes": fluid, "memory_per_rank_bytes": per_rank,
         "memory_bytes": P * BASE_BYTES + fluid}
    c = scene["clot"]
    if c["enabled"]:
        from .units import Scales
        u = scene["units"]
        sc = Scales.from_reynolds(fl["Re"], rho=u["rho"], mu=u["mu"], D=u["D"], Q=u["Q"],
                                  kappa=u["kappa"], eta=u["eta"])
        f = c["stiffness_factor"]
        eta_c = 2.0 * h * h / (C_DASHPOT * tm["dt"])
        ds = boundary_spacing(c)
        clots, beads, nb, interior = clot_size(c)
        groups = marker_groups(c, d["ly"]) if c["shape"] != "points" else [1]
        clot = (CLOT_FIXED_BYTES + beads * BEAD_BYTES
                + _marker_bytes(c, nb, interior, groups))
        e.update(kappa_star=sc.kappa_star(f), eta_star=sc.eta_star(f), eta_explicit_limit=eta_c,
                 factor_explicit_limit=eta_c / sc.eta_star(1.0), time_scale_s=sc.T,
                 marker_spacing_over_h=(ds / h) if ds else None,
                 # (a built outline's boundary beads start half a spacing from the wall:
                 # the foot bond, ClotModel.foot_cells, is that long)
                 foot_cells=(0.5 * ds / h) if ds else None,
                 clots=clots, beads=beads, boundary_beads=nb, memory_clot_bytes=clot,
                 memory_per_rank_bytes=per_rank + clot,
                 memory_bytes=e["memory_bytes"] + P * clot)
        if c["coupling"] == "implicit":
            e["implicit_mode"] = ("dense" if _dense_mode(c, max(groups) * nb / sum(groups))
                                  else "krylov")
            e["implicit_mobility"] = c["implicit_mobility"]
            e["marker_groups"] = len(groups)
    return e


def _finite_estimates(e):
    """Raise unless every number of the estimates is finite (the last guard of the
    one-line contract: the scene's ranges are meant to make this never fire)."""
    for k, v in e.items():
        if isinstance(v, float) and not math.isfinite(v):
            raise SceneError(f"scene: its estimate {k} = {v} is not finite; the lengths, "
                             "speeds and steps of the scene are too far apart in size")
    return e


def available_memory_bytes():
    """Memory this machine has for a run: MemAvailable of /proc/meminfo, else the
    physical memory (sysconf), else None (unknown: nothing is refused)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import os
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _ranks_here():
    """Ranks of this run on this machine (they share its memory); collective."""
    try:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
        if comm.Get_size() == 1:
            return 1
        local = comm.Split_type(MPI.COMM_TYPE_SHARED)
        n = local.Get_size()
        local.Free()
        return n
    except ImportError:  # pragma: no cover - mpi4py is a dependency
        return 1


def memory_problem(e, ranks_here=1, available=None):
    """The one-line reason a run of estimates ``e`` cannot fit here, or None.

    ``ranks_here`` ranks share this machine's ``available`` bytes (default:
    :func:`available_memory_bytes`).
    """
    available = available_memory_bytes() if available is None else available
    need = e["memory_per_rank_bytes"] * ranks_here
    if available is None or need <= available:
        return None
    gib = 2 ** 30
    on = f" x {ranks_here} ranks on this machine" if ranks_here > 1 else ""
    clot = (f", of which the clot {e['memory_clot_bytes'] / gib:.3g} GiB on every rank "
            f"({e['beads']} beads, {e['boundary_beads']} boundary)"
            if "memory_clot_bytes" in e else "")
    return (f"memory: estimated {e['memory_per_rank_bytes'] / gib:.3g} GiB per rank{on}"
            f"{clot}; this machine has {available / gib:.3g} GiB available; make the grid "
            "or the clot smaller (clot.n_boundary, clot.interior_spacing) or, for the "
            "grid, use more machines")


def validate_points(scene):
    """A points-shape clot: the file must read as beads, and every bead must lie inside
    the channel with the margins of the other shapes (scene.validate): 4 cells clear of
    the inflow, the outflow and the upper wall, and not below the lower wall y = 0."""
    c, d = scene["clot"], scene["domain"]
    if not (c["enabled"] and c["shape"] == "points"):
        return
    from .clot.network import load_points
    X, _ = load_points(c["points_file"])
    h = max(d["lx"] / d["nx"], d["ly"] / d["ny"])
    margin = 4 * h
    from .scene import check_extent
    check_extent(f"clot.points_file {c['points_file']!r}", d, margin,
                 float(X[:, 0].min()), float(X[:, 0].max()), float(X[:, 1].min()),
                 float(X[:, 1].max()))


#: options prefixes of the solvers a run builds, and the PETSc object behind each
PETSC_PREFIXES = (("pressure_", "KSP"), ("velocity_", "KSP"), ("clot_", "SNES"))


def check_petsc_options(scene):
    """Refuse PETSc options with invalid values before anything is built or written.

    Each solver's prefix is tried on a bare object of its kind (on this process only):
    its ``setFromOptions`` reads the options a run's would, and an invalid value (an
    unknown type, a word where a number belongs) fails there with PETSc's own reason,
    which becomes the one line.
    """
    from petsc4py import PETSc
    for prefix, kind in PETSC_PREFIXES:
        if prefix == "clot_" and not scene["clot"]["enabled"]:
            continue
        obj = getattr(PETSc, kind)().create(comm=PETSc.COMM_SELF)
        try:
            obj.setOptionsPrefix(prefix)
            obj.setFromOptions()
        except PETSc.Error as exc:
            raise SceneError(f"PETSc options -{prefix}...: {petsc_reason(exc)}") from None
        finally:
            obj.destroy()
    if scene["clot"]["enabled"]:
        _check_clot_factorisation()


def petsc_reason(exc):
    """The line of a PETSc error (or its text) that says why: the innermost call's
    message, without the rank prefix, the error code or a frame of the call stack."""
    import re
    lines = [re.sub(r"^\[\d+\]", "", ln).strip() for ln in str(exc).splitlines()]
    why = [ln for ln in lines if ln and not ln.startswith("error code")
           and not re.fullmatch(r"\S+\(\) at \S+:\d+", ln)]
    return why[-1] if why else (lines[0] if lines and lines[0] else "error")


#: factorisations whose solver package an option may name
FACTOR_PCS = ("lu", "cholesky", "ilu", "icc")


def _check_clot_factorisation():
    """``-clot_pc_factor_mat_solver_type``: the interior beads' SNES factorises only at
    its first Newton iteration that needs a Jacobian (often steps into the run), so an
    unknown or unbuilt package is tried here, on a 2 x 2 matrix of the SNES's own kind
    (sequential AIJ, its preonly + LU unless ``-clot_pc_type`` says otherwise)."""
    from petsc4py import PETSc
    opts = PETSc.Options("clot_")
    if not opts.hasName("pc_factor_mat_solver_type"):
        return
    package = opts.getString("pc_factor_mat_solver_type", "")
    pc_type = opts.getString("pc_type", "lu") if opts.hasName("pc_type") else "lu"
    if not package or pc_type not in FACTOR_PCS:
        return
    A = PETSc.Mat().createAIJ((2, 2), nnz=1, comm=PETSc.COMM_SELF)
    A.setValue(0, 0, 2.0)
    A.setValue(1, 1, 2.0)
    A.assemble()
    A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    try:
        ksp.setType(PETSc.KSP.Type.PREONLY)
        ksp.getPC().setType(pc_type)
        ksp.getPC().setFactorSolverType(package)
        ksp.setOperators(A)
        ksp.setUp()
    except PETSc.Error as exc:
        raise SceneError(f"PETSc options -clot_pc_factor_mat_solver_type {package}: "
                         f"{petsc_reason(exc)}") from None
    finally:
        ksp.destroy()
        A.destroy()


def enforce(scene, warn):
    """Refuse a scene that cannot run here: a step beyond the advective limit, more
    memory than this machine has, a point file whose beads leave the channel, invalid
    PETSc options; warn on an unstable explicit coupling.  ``warn(msg)`` reports a
    warning (rank 0 logs it).  Collective: every rank calls it."""
    e = _finite_estimates(estimates(scene))
    why = memory_problem(e, _ranks_here())
    if why:
        raise SceneError(why)
    validate_points(scene)
    check_petsc_options(scene)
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
    body = c["enabled"] or scene["obstacle"]["enabled"]
    if body and scene["time"]["scheme"] == "ab2cn" and e["viscous_number"] > VISCOUS_CN_MAX:
        warn(f"clot_petsc: time.scheme = 'ab2cn' with dt / (Re h^2) = "
             f"{e['viscous_number']:.3g} > {VISCOUS_CN_MAX:g}: Crank-Nicolson viscosity does "
             "not damp the sharp velocity the immersed body leaves at its markers (a burst "
             "of marker motion was measured at 4: docs/benchmarks/creep.md); "
             "time.scheme = 'chorin' damps it")
    return e


def report(scene, ranks=None):
    """The text of ``check``: the resolved scene and its estimates.

    A point file is read and its beads checked (:func:`validate_points`) unless the
    estimated memory exceeds this machine's; then the report says so, as ``run`` would
    refuse it here.
    """
    e = _finite_estimates(estimates(scene, ranks))
    too_big = memory_problem(e)
    if not too_big:
        validate_points(scene)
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
        if e["foot_cells"]:
            from .clot.model import FOOT_CELLS_MIN
            lines.append(f"# the clot's foot bond (to the wall) spans about "
                         f"{e['foot_cells']:.2f} cells; its first snap converges in the "
                         f"grid from about {FOOT_CELLS_MIN:g}"
                         + (" -> NOT RESOLVED" if e["foot_cells"] < FOOT_CELLS_MIN else ""))
        what = f"{e['clots']} clots, " if e["clots"] > 1 else ""
        line = (f"# clot size: {what}about {e['beads']} beads, {e['boundary_beads']} of "
                "them boundary beads")
        if "implicit_mode" in e:
            nb2 = 2 * e["boundary_beads"]
            if e["implicit_mode"] != "dense":
                how = "GMRES, one projection per iteration"
            elif e["implicit_mobility"] == "probe":
                how = f"{nb2} projections per rebuild of N"
            else:
                how = "N read off the projection's tables: no projection per rebuild"
            line += f"; implicit marker solve '{e['implicit_mode']}' ({how})"
        lines.append(line)
    mib = 2 ** 20
    parts = [f"fluid {e['memory_fluid_bytes'] / e['ranks'] / mib:.0f}"]
    if "memory_clot_bytes" in e:
        groups = e.get("marker_groups", 1)
        parts.append(f"clot {e['memory_clot_bytes'] / mib:.0f} (replicated"
                     + (f"; its marker solve in {groups} groups, each held by one rank"
                        if groups > 1 else "") + ")")
    parts.append(f"interpreter and libraries {BASE_BYTES / mib:.0f}")
    lines.append(f"# memory: about {e['memory_per_rank_bytes'] / mib:.0f} MiB per rank on "
                 f"{e['ranks']} rank{'s' if e['ranks'] > 1 else ''} ({', '.join(parts)}); "
                 f"{e['memory_bytes'] / mib:.0f} MiB in total")
    if e["advective_cfl"] > 1.0:
        lines.append("# WARNING: dt exceeds the advective limit; `run` refuses it")
    if too_big:
        lines.append(f"# WARNING: {too_big}; `run` refuses it on this machine")
    return "\n".join(lines)
