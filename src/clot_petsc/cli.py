"""Command line: ``python -m clot_petsc <verb> ...`` (run, check, scenes, info).

PETSc options (single dash, e.g. ``-pressure_ksp_type cg -log_view``) may appear anywhere
after the verb; they are handed to PETSc before petsc4py.PETSc is imported.  Scene
overrides are ``section.key=value``.

Exit statuses (each rank's; under mpiexec see docs/guide.md, "Exit statuses"):

* 0 -- done (also a restart of a run that had finished already: one line says so);
* 2 -- bad input, one line ``clot_petsc: error: ...`` and nothing written: a bad scene or
  command line, an unusable results folder (a file, under a file, not writable, holding
  an earlier run without ``--overwrite``, in use by another job), a restart from an
  unreadable, foreign, corrupted or impossible checkpoint, of an edited ``scene.toml``, or
  to fewer steps than done; PETSc options with invalid values, found when the solvers
  are set up or at their first solve (then the run's files are taken away again);
* 1 -- the run stopped: it blew up (``clot_petsc: run stopped: ...``) or a file could not
  be written, e.g. a full disk (``clot_petsc: cannot write: ...``; the last checkpoint is
  intact), or PETSc failed later (``clot_petsc: run stopped: PETSc error at step K``); or an unexpected error (a traceback; on several ranks the job is aborted,
  so that no rank is left waiting);
* 128 + N -- stopped by signal N (143 for SIGTERM, 130 for SIGINT) after writing a
  checkpoint.

Errors are found alike on every rank (or told to every rank), so under mpiexec every
rank prints nothing or rank 0 prints the line, and every rank exits with the status.
"""
from __future__ import annotations

import argparse
import sys

from .errors import SceneError, SimulationError
from .io.atomic import OutputError

VERBS = ("run", "check", "sweep", "jobscript", "plot", "bench", "scenes", "info")


def split_petsc_args(tokens):
    """Separate PETSc options (``-opt [value]``) from our own arguments."""
    ours, petsc = [], []
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        if tok.startswith("-") and not tok.startswith("--") and len(tok) > 1 \
                and not _is_number(tok):
            petsc.append(tok)
            nxt = tokens[i + 1] if i + 1 < len(tokens) else None
            if nxt is not None and (not nxt.startswith("-") or _is_number(nxt)) \
                    and "=" not in nxt:
                petsc.append(nxt)
                i += 1
        else:
            ours.append(tok)
        i += 1
    return ours, petsc


def _is_number(tok):
    try:
        float(tok)
        return True
    except ValueError:
        return False


def build_parser():
    p = argparse.ArgumentParser(prog="python -m clot_petsc",
                                description="Blood clot detachment simulator (PETSc/MPI).")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    r = sub.add_parser("run", help="run a scene (default: the built-in default scene)")
    r.usage = "python -m clot_petsc run [SCENE] [key=value ...] [--out DIR] [--quiet] [-petsc_option ...]"
    r.add_argument("--out", default=None, help="results directory (default: output.dir)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.add_argument("--restart", metavar="RUN_DIR", default=None,
                   help="continue the run in RUN_DIR from its checkpoint")
    r.add_argument("--overwrite", action="store_true",
                   help="replace an earlier run in the results directory (its files only)")
    r.add_argument("--stop-after", type=int, default=None, help=argparse.SUPPRESS)
    c = sub.add_parser("check", help="validate a scene and print it resolved; runs nothing")
    c.usage = "python -m clot_petsc check [SCENE] [key=value ...]"
    sw = sub.add_parser("sweep", help="run many scenes or a grid of values as one job")
    sw.usage = ("python -m clot_petsc sweep SCENE [SCENE|PATTERN ...] [--vary key=a,b ...] "
                "[key=value ...] [--out DIR] [--groups G] [--case K | --collect] | "
                "sweep SCENE --bisect KEY=LO,HI [--bisect-tol T] [--bisect-max N] ...")
    sw.add_argument("--vary", action="append", default=[], metavar="KEY=A,B,...")
    sw.add_argument("--out", default="results/sweep")
    sw.add_argument("--quiet", action="store_true")
    sw.add_argument("--case", type=int, default=None, help="run only case K (job arrays)")
    sw.add_argument("--collect", action="store_true",
                    help="run nothing; tabulate and plot the finished cases")
    # values checked by clot_petsc.sweep (one-line errors), hence taken as text here
    sw.add_argument("--groups", default="1", metavar="G",
                    help="split the ranks into G groups that run cases side by side")
    sw.add_argument("--bisect", default=None, metavar="KEY=LO,HI",
                    help="bracket the critical flow.Re or clot.stiffness_factor of one "
                         "scene, where the clot goes from holding to detaching")
    sw.add_argument("--bisect-tol", default=None, metavar="T",
                    help="stop when (HI - LO) / LO <= T (default 0.05)")
    sw.add_argument("--bisect-max", default=None, metavar="N",
                    help="at most N probes besides the two ends (default 10)")
    js = sub.add_parser("jobscript", help="print a Slurm or PBS job script for a run or sweep")
    js.usage = ("python -m clot_petsc jobscript --scheduler slurm|pbs --ranks N --time HH:MM:SS "
                "--out DIR SCENE [key=value ...] | --sweep SCENE [SCENE ...] [--vary k=a,b]")
    js.add_argument("--scheduler", required=True)
    js.add_argument("--ranks", type=int, required=True)
    js.add_argument("--time", required=True)
    js.add_argument("--out", required=True)
    js.add_argument("--job-name", default="clot_petsc")
    js.add_argument("--workdir", default=".")
    js.add_argument("--sweep", action="store_true", help="a job array over sweep cases")
    js.add_argument("--vary", action="append", default=[])
    js.add_argument("--directive", action="append", default=[],
                    help="an extra #SBATCH/#PBS line, e.g. '#SBATCH --account=abc'")
    pl = sub.add_parser("plot", help="remake every figure of a results directory")
    pl.add_argument("run_dir")
    pl.add_argument("--gif", action="store_true", help="also an animation clot.gif")
    b = sub.add_parser("bench", help="run a benchmark that writes docs/benchmarks/ (trade)")
    b.add_argument("name", choices=["trade"])
    b.add_argument("--quick", action="store_true")
    sub.add_parser("scenes", help="list the built-in scenes")
    sub.add_parser("info", help="versions of PETSc, petsc4py, MPI, hypre, h5py; ranks")
    return p


DEFAULT_SCENE = "carotid_soft_clot"


def _positionals(args, extra):
    """SCENE (the one token without '=') and the key=value overrides, in any order.

    argparse cannot mix optional flags between two variable-length positionals, so run and
    check declare none and take them from what the parser left over.
    """
    args.scene, args.overrides = None, []
    for tok in extra:
        if tok.startswith("--"):
            raise SceneError(f"unknown option {tok!r}; see `python -m clot_petsc "
                             f"{args.verb} --help`")
        if "=" in tok:
            args.overrides.append(tok)
        elif args.scene is None:
            args.scene = tok
        else:
            raise SceneError(f"two scenes given ({args.scene!r} and {tok!r}); give one")
    return args


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    ours, petsc = split_petsc_args(argv)
    args, extra = build_parser().parse_known_args(ours)
    args.petsc = petsc
    if args.verb is None:
        build_parser().print_help()
        return 2
    import petsc4py
    petsc4py.init([sys.argv[0]] + petsc)
    from mpi4py import MPI
    rank = MPI.COMM_WORLD.Get_rank()
    try:
        if args.verb in ("sweep", "jobscript"):
            args.scenes = [t for t in extra if "=" not in t and not t.startswith("--")]
            args.overrides = [t for t in extra if "=" in t]
            bad = [t for t in extra if t.startswith("--")]
            if bad or not args.scenes:
                raise SceneError(f"sweep: {'unknown option ' + bad[0] if bad else 'no scene'}"
                                 "; see `python -m clot_petsc sweep --help`")
        elif args.verb in ("run", "check"):
            _positionals(args, extra)
        elif extra:
            raise SceneError(f"{args.verb}: unexpected arguments {' '.join(extra)}")
        return _dispatch(args, rank)
    except SceneError as exc:
        if rank == 0:
            print(f"clot_petsc: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        if rank == 0:
            print(f"clot_petsc: run stopped: {_one_line(str(exc))}", file=sys.stderr)
        return 1
    except OutputError as exc:  # raised alike on every rank (see clot_petsc.io.atomic)
        if rank == 0:
            print(f"clot_petsc: cannot write: {exc}", file=sys.stderr)
        return 1
    except Exception:  # an error on one rank must stop them all
        import traceback
        traceback.print_exc()
        sys.stderr.flush()
        if MPI.COMM_WORLD.Get_size() > 1:
            MPI.COMM_WORLD.Abort(1)
        return 1


def _one_line(text):
    """A message of several lines (a PETSc error's call stack) as one: its first line
    and, from PETSc's stack, the last line that says why."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if len(lines) <= 1:
        return lines[0] if lines else text
    return f"{lines[0]}: {_petsc_reason(chr(10).join(lines[1:]))}"


def _petsc_reason(text):
    from .checks import petsc_reason   # (one rule for every PETSc error's one line)
    return petsc_reason(text)


#: a duplicate of COMM_WORLD on which ranks that caught an error find each other
_ERROR_COMM = []


def _all_ranks_failed(timeout=10.0):
    """Whether every rank has caught the error too (each calls this from its handler):
    a non-blocking barrier on a communicator of its own, so that a rank still waiting in
    one of the solver's collective calls cannot be confused with one that failed."""
    import time

    comm = _ERROR_COMM[0]
    if comm.Get_size() == 1:
        return True
    req = comm.Ibarrier()
    deadline = time.monotonic() + timeout
    while not req.Test():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


def _stepped(sim, out, args, rank, snap, what=""):
    """``sim.run(out)``, with what PETSc raises while stepping made a clear line.

    An error before the first step is done, in a run given PETSc options, comes from
    those options (a solver PETSc accepted when it was set up but refuses at its first
    solve): the run's files are taken away again (:func:`clot_petsc.io.folder.undo_run`)
    and it is refused like any bad input (one line, exit 2).  Later, or without PETSc
    options, it stops the run (one line, exit 1).  Either needs every rank to have
    failed alike; an error on some ranks only prints its line there and aborts the job
    (the others may be waiting in a collective call)."""
    from petsc4py import PETSc

    from .io import folder
    _error_comm()
    first = sim.stepper.step_count
    try:
        return sim.run(out, stop_after=args.stop_after)
    except (PETSc.Error, SimulationError) as exc:
        cause = exc if isinstance(exc, PETSc.Error) else exc.__cause__
        if not isinstance(cause, PETSc.Error):
            raise
        at = sim.stepper.step_count
        error = _petsc_failure(cause, rank, at, at == first and args.petsc, what)
        if isinstance(error, SceneError) and rank == 0:
            folder.undo_run(snap)
        raise error from None


def _error_comm():
    from mpi4py import MPI
    if not _ERROR_COMM:
        _ERROR_COMM.append(MPI.COMM_WORLD.Dup())


def _petsc_failure(exc, rank, at, options, what=""):
    """The one-line error for a PETSc error raised while stepping after step ``at``:
    with ``options`` (PETSc options were given and no step is done yet) bad input
    (SceneError, exit 2), else the run stopped (SimulationError, exit 1).  Every rank
    must have failed alike (:func:`_all_ranks_failed`); where some did not, this rank
    prints its line and aborts the job."""
    from mpi4py import MPI
    reason = _petsc_reason(str(exc))
    if not _all_ranks_failed():
        print(f"clot_petsc: run stopped: PETSc error on rank {rank} at step {at + 1}: "
              f"{reason}; the other ranks are aborted", file=sys.stderr, flush=True)
        MPI.COMM_WORLD.Abort(1)
    if options:
        return SceneError(f"{what}PETSc options: {reason} (at the first solve; nothing "
                          "written)")
    return SimulationError(f"PETSc error at step {at + 1}: {reason}")


def _build(scene):
    """The Simulation of a resolved scene; what PETSc refuses only while building the
    solvers (an unknown factorisation package, say) is bad input: one line, exit 2."""
    from petsc4py import PETSc
    from .simulation import Simulation
    try:
        return Simulation(scene)
    except ValueError as exc:
        raise SceneError(str(exc)) from None
    except PETSc.Error as exc:
        raise SceneError(f"PETSc options: {_petsc_reason(str(exc))}") from None


def _dispatch(args, rank):
    from . import scene as sc
    from .io import console
    if args.verb == "scenes":
        if rank == 0:
            for name, desc in sc.builtin_scenes():
                print(f"{name:24s} {desc}")
        return 0
    if args.verb == "info":
        return _info(rank)
    if args.verb == "bench":
        from .bench.trade import main as trade
        console.setup(rank, quiet=True)
        trade(["--quick"] if args.quick else [])
        return 0
    if args.verb == "plot":
        from pathlib import Path
        if not (Path(args.run_dir) / "scene.toml").exists():
            raise SceneError(f"plot: {args.run_dir} is not a results directory "
                             "(no scene.toml)")
        if rank == 0:
            from .io.atomic import remove_quietly
            from .io.folder import FIGURES_PENDING
            from .io.plots import animation, make_all
            made = make_all(args.run_dir)
            remove_quietly(Path(args.run_dir) / FIGURES_PENDING)
            if args.gif:
                made.append(animation(args.run_dir))
            for path in made:
                if path is not None:
                    print(path)
        return 0
    if args.verb == "jobscript":
        from .jobs.render import render
        text = render(args.scheduler, args.ranks, args.time, args.out,
                      scene=None if args.sweep else args.scenes[0], overrides=args.overrides,
                      sweep=args.scenes if args.sweep else None, vary=args.vary,
                      job_name=args.job_name, workdir=args.workdir, directives=args.directive)
        if not args.sweep and len(args.scenes) > 1:
            raise SceneError("jobscript: one scene for a run; use --sweep for several")
        if rank == 0:
            print(text, end="")
        return 0
    if args.verb == "sweep":
        from .sweep import interrupted_signal, run_bisect, run_sweep
        console.setup(rank, quiet=args.quiet)
        if args.bisect is not None:
            other = [f for f, v in (("--vary", args.vary), ("--case", args.case is not None),
                                    ("--collect", args.collect)) if v]
            if other:
                raise SceneError(f"sweep --bisect does not combine with {other[0]}")
            res = run_bisect(args.scenes, args.bisect, args.overrides, args.out, rank,
                             tol=args.bisect_tol, max_probes=args.bisect_max,
                             groups=args.groups)
            if rank == 0 and not args.quiet:
                lo, hi = res["bracket"]
                print(f"clot_petsc: critical {res['key']} in [{lo:g}, {hi:g}] "
                      f"({res['status']}, {len(res['probes'])} probes); {args.out}/bisect.md")
            return 0
        for flag, v in (("--bisect-tol", args.bisect_tol), ("--bisect-max", args.bisect_max)):
            if v is not None:
                raise SceneError(f"sweep {flag} needs --bisect KEY=LO,HI")
        rows = run_sweep(args.scenes, args.vary, args.overrides, args.out, rank,
                         only=args.case, collect=args.collect, groups=args.groups)
        sig = interrupted_signal(rows)
        if sig:
            return 128 + sig
        if rank == 0 and not args.quiet:
            print(f"clot_petsc: sweep of {len(rows)} cases; table and figures in {args.out}/")
        return 0
    if args.verb == "run" and args.restart:
        if args.overwrite:
            raise SceneError("run --restart continues a run; --overwrite does not combine "
                             "with it")
        return _restart(args, rank)
    scene = sc.resolve(args.scene or DEFAULT_SCENE, args.overrides)
    if args.verb == "check":
        from .checks import report
        from .physical import describe
        text = report(scene)
        if rank == 0:
            print(text)
            print(describe(scene))   # the other view: physical or dimensionless
        return 0
    console.setup(rank, quiet=args.quiet)
    from .checks import enforce
    enforce(scene, console.log.warning)
    from .io import folder
    out = args.out or scene["output"]["dir"] or f"results/{scene['scene']['name']}"
    problem = folder.check(out, overwrite=args.overwrite)  # before the (slow) build
    if problem:
        raise folder.FolderError(problem)
    sim = _build(scene)
    from mpi4py import MPI
    snap = folder.snapshot(out) if rank == 0 else None
    with folder.claim(out, MPI.COMM_WORLD, fresh=True, overwrite=args.overwrite):
        summary = _stepped(sim, out, args, rank, snap)
    return _report(summary, out, rank, args.quiet)


#: what a restart may change: how far to go and what to write
RESTART_MAY_CHANGE = ("time.steps", "output.")


def _restart(args, rank):
    """``run --restart RUN_DIR``: the saved scene, its checkpoint, on to the end.

    Refused with one line (exit 2, nothing written): a folder that is not a run, a
    checkpoint that cannot be continued from (:class:`CheckpointError`), a
    ``scene.toml`` that differs from the checkpoint's scene in anything but what a restart
    may change, and fewer steps than the checkpoint has done.  A run that finished
    already is left as it is (one line, exit 0).
    """
    import json
    from pathlib import Path

    from mpi4py import MPI

    from . import scene as sc
    from .io import console, folder
    run_dir = Path(args.restart)
    problem = folder.check(run_dir, what="restart:", fresh=False)
    if problem:
        raise folder.FolderError(problem)
    saved, ckpt = run_dir / "scene.toml", run_dir / "checkpoint.h5"
    if not saved.exists():
        raise SceneError(f"restart: {run_dir} has no scene.toml; it is not a run that can "
                         "be continued")
    for o in args.overrides:
        key = o.split("=", 1)[0]
        if not key.startswith(RESTART_MAY_CHANGE):
            raise SceneError(f"restart: {key} cannot change on a restart; allowed: "
                             "time.steps and output.*")
    scene = sc.resolve(str(saved), args.overrides)
    if args.scene is not None:
        other = sc.resolve(args.scene, args.overrides)
        diff = [f"{s}.{k}" for s in scene for k in scene[s]
                if s not in ("output", "scene") and (s, k) != ("time", "steps")
                and scene[s][k] != other[s][k]]
        if diff:
            raise SceneError(f"restart: {run_dir} is a run of another scene "
                             f"(differs in {', '.join(diff[:4])})")
    steps = scene["time"]["steps"]
    done = _finished_steps(run_dir / "summary.json", json)
    if done is not None and done >= steps:
        if rank == 0:
            print(f"clot_petsc: {run_dir} finished at step {done} already; nothing to do "
                  f"(time.steps={steps}; give more to go on)", file=sys.stderr)
        return 0
    if not ckpt.exists():
        raise SceneError(f"restart: {run_dir} has no checkpoint.h5; it is not a run that "
                         "can be continued")
    from .io.checkpoint import CheckpointError, scene_text
    try:
        _same_as_checkpoint(scene, scene_text(ckpt, MPI.COMM_WORLD), saved)
    except CheckpointError as exc:
        raise SceneError(f"restart: {exc}") from None
    console.setup(rank, quiet=args.quiet)
    sim = _build(scene)
    from petsc4py import PETSc
    _error_comm()
    try:
        sim.restore(ckpt)
    except CheckpointError as exc:
        raise SceneError(f"restart: {exc}") from None
    except PETSc.Error as exc:   # (restoring an implicit coupling solves already)
        raise _petsc_failure(exc, rank, 0, bool(args.petsc), "restart: ") from None
    at = sim.stepper.step_count
    if steps < at:
        raise SceneError(f"restart: time.steps = {steps} is fewer than the {at} steps "
                         f"{ckpt} has done; give time.steps >= {at}")
    if steps == at:
        console.log.info(f"clot_petsc: restart: the checkpoint is at step {at} = "
                         "time.steps; nothing left to step, writing the final results")
    snap = folder.snapshot(run_dir) if rank == 0 else None
    with folder.claim(run_dir, MPI.COMM_WORLD, what="restart:"):
        summary = _stepped(sim, run_dir, args, rank, snap, what="restart: ")
    return _report(summary, run_dir, rank, args.quiet)


def _finished_steps(path, json):
    """The step count of a run that ended on its own (summary.json without
    ``interrupted`` or ``stopped``), None otherwise."""
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("interrupted") or d.get("stopped"):
        return None
    n = d.get("steps")
    return n if isinstance(n, int) else None


def _same_as_checkpoint(scene, text, saved):
    """Refuse a ``scene.toml`` edited since its checkpoint was written (but for
    time.steps and output.*, which a restart may change).  Keys only one side has
    (a scene format that gained a key since) are not compared."""
    import tomllib

    from .scene import to_toml
    now = tomllib.loads(to_toml(scene))
    try:
        then = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    diff = []
    for s, sect in then.items():
        if s in ("output", "scene") or not isinstance(sect, dict) or \
                not isinstance(now.get(s), dict):
            continue
        for k, v in sect.items():
            if (s, k) != ("time", "steps") and k in now[s] and now[s][k] != v:
                diff.append(f"{s}.{k} = {now[s][k]!r} (checkpoint: {v!r})")
    if diff:
        raise SceneError(f"restart: {saved} was changed after its checkpoint was written "
                         f"({'; '.join(diff[:3])}); a restart continues the checkpoint's "
                         "run, so only time.steps and output.* may change: undo the edit, "
                         "or start a new run")


def _report(summary, out, rank, quiet):
    if summary.get("interrupted"):
        return 128 + summary["interrupted"]
    if rank == 0 and not quiet:
        c = summary.get("clot")
        clot = (f"; {c['emboli_formed']} emboli, {c['debris_formed']} debris" if c else "")
        print(f"clot_petsc: {summary['steps']} steps to t = {summary['t']:.4f} in "
              f"{summary['wall_seconds']:.2f} s on {summary['ranks']} rank(s); "
              f"max |div u| = {summary['max_divergence']:.2e}{clot}; results in {out}/")
    return 0


def _info(rank):
    import h5py
    import numpy
    import petsc4py
    from mpi4py import MPI
    from petsc4py import PETSc
    if rank == 0:
        ver = PETSc.Sys.getVersion()
        print(f"PETSc      {'.'.join(map(str, ver))}")
        print(f"petsc4py   {petsc4py.__version__}")
        print(f"MPI        {MPI.Get_library_version().splitlines()[0].strip()}")
        print(f"mpi4py     {__import__('mpi4py').__version__}")
        print(f"hypre      {'yes' if PETSc.Sys.hasExternalPackage('hypre') else 'no'}")
        print(f"h5py       {h5py.__version__} (parallel: {h5py.get_config().mpi})")
        print(f"numpy      {numpy.__version__}")
        print(f"ranks      {MPI.COMM_WORLD.Get_size()}")
    return 0
