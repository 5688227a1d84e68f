"""Compose the parts a scene asks for and run the time loop.

A flow-only scene builds the grid, the inflow and the stepper -- nothing else is imported
or constructed (``clot_petsc.clot`` and ``clot_petsc.ib`` stay unimported).  A scene with
an enabled [clot] or [obstacle] section adds that body and its coupling scheme; the
coupled step is :class:`clot_petsc.coupling.integrator.CoupledIntegrator`'s, the loop
between steps a :class:`clot_petsc.schedule.Schedule`.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from .errors import SimulationError
from .fluid.inflow import make_inflow
from .fluid.stepper import Stepper
from .grid import MACGrid
from .io.atomic import write_text
from .io.fields import write_fields
from .scene import to_toml
from .schedule import SIGNAL_EVERY
from .timing import phases


def choose_solvers(scene, grid):
    """Resolve ``auto`` solver families (measured in docs/benchmarks/solvers.md).

    The fast-transform solver is exact and was the fastest at every measured size on 1
    and 2 ranks; it needs the default x-only process layout, which every grid here has.
    """
    fam = {}
    for which in ("pressure", "velocity"):
        choice = scene["solver"][which]
        fam[which] = ("fft" if grid.proc_sizes[1] == 1 else "amg") if choice == "auto" else choice
    return fam


#: the advective CFL (explicit advection) above which a run warns, once: the time step
#: was chosen for the inflow's speed, and a flow that speeds up near a body outruns it
CFL_WARN = 1.0


class Simulation:
    """A run of one resolved scene.

    Parameters
    ----------
    scene : dict
        Resolved scene (see :mod:`clot_petsc.scene`).
    comm : PETSc.Comm, optional
    """

    def __init__(self, scene, comm=None):
        self.scene = scene
        d, fl, tm = scene["domain"], scene["flow"], scene["time"]
        self.grid = MACGrid(d["lx"], d["ly"], d["nx"], d["ny"], comm=comm)
        self.inflow = make_inflow(fl["inflow"], fl["Re"], d["ly"], fl["mean_speed"],
                                  fl["pulse_amplitude"], fl["pulse_frequency"],
                                  waveform=fl["waveform"], harmonics=fl["harmonics"])
        # a driven channel holds at most about the energy of its steady Poiseuille flow at
        # the inflow's peak speed, 0.6 lx ly U^2 for mean speed U (peak 1.5 U); far beyond
        # it is garbage (check_health)
        peak = (self.inflow.peak_speed() if hasattr(self.inflow, "peak_speed")
                else 1.5 * fl["mean_speed"] * (1 + fl["pulse_amplitude"]))
        self.energy_limit = 10.0 * 0.6 * d["lx"] * d["ly"] * (peak / 1.5) ** 2
        #: warnings of the run's own (not its bodies'), handed out by pending_warnings
        self.run_warnings, self._cfl_warned = [], False
        self._noted = False   # (pending_notes handed out)
        self.kinetic_energy = 0.0   # (at the last health check)
        self.solvers = choose_solvers(scene, self.grid)
        self.stepper = Stepper(self.grid, fl["Re"], tm["dt"], self.inflow, scheme=tm["scheme"],
                               upwind=fl["upwind"], pressure_solver=self.solvers["pressure"],
                               velocity_solver=self.solvers["velocity"],
                               rtol=scene["solver"]["rtol"])
        if fl["inflow"] in ("poiseuille", "uniform"):  # steady inflow: start developed
            self.grid.set_from_function(self.stepper.u, "u", lambda X, Y: self.inflow(0.0, Y))
        self.clot = self.obstacle = None
        bodies, schemes = [], []
        if scene["clot"]["enabled"] or scene["obstacle"]["enabled"]:
            from .coupling.schemes import make_coupling  # (only a scene with a body
            #                                                 imports the IB parts)
        if scene["clot"]["enabled"]:
            from .clot.build import build_clot
            from .ib.kernels import get_kernel
            c = scene["clot"]
            # emboli leave the model where their markers' supports reach the outflow
            margin = (get_kernel(c["kernel"]).support + 1.0) * self.grid.hx
            self.clot, self.scales = build_clot(scene, self.grid,
                                                exit_x=self.grid.lx - margin)
            bodies.append(self.clot)
            schemes.append(make_coupling(c["coupling"], self.grid, "clot", tm["dt"],
                                         kernel=c["kernel"],
                                         interpolation=c["interpolation"],
                                         solver=c["implicit_solver"],
                                         rtol=c["implicit_rtol"],
                                         rebuild=c["implicit_rebuild"],
                                         mobility=c["implicit_mobility"]))
        if scene["obstacle"]["enabled"]:
            from .obstacle import build_obstacle
            self.obstacle = build_obstacle(scene, self.grid)
            bodies.append(self.obstacle)
            schemes.append(make_coupling("implicit", self.grid, "obstacle", tm["dt"],
                                         kernel=scene["obstacle"]["kernel"]))
        self.bodies = bodies
        from .coupling.integrator import CoupledIntegrator
        self.integrator = CoupledIntegrator(self.stepper, bodies, schemes)
        #: the clot's load on the wall, split by where it goes, and the flow's check of
        #: it (wall_load.py; docs/model.md, 'Adhesion and the enclosed fluid')
        self.wall_load = None
        #: wall seconds of the run's own per-step work beside the integrator's phases
        self.timers = {}
        self._ph = phases(self.timers, "clot wall load")
        if self.clot is not None:
            from .ib.kernels import get_kernel
            from .wall_load import ClotWallLoad
            sc = self.clot.scales   # (a force per depth in N/m: times rho U^2 L)
            self.wall_load = ClotWallLoad.around(
                self.clot.net, self.stepper, get_kernel(scene["clot"]["kernel"]).support,
                sc.rho * sc.U ** 2 * sc.L)

    def step(self):
        """One time step of the flow and of the immersed bodies the scene has."""
        self.integrator.advance()
        if self.wall_load is not None and self.clot.history:
            with self._ph["clot wall load"]:
                self.clot.records.annotate(**self.wall_load.columns(
                    self.integrator.record("clot"), self.integrator.coupling("clot"),
                    self.clot.history[-1], self.clot.net.X[self.clot.moving()],
                    self.clot.pieces_on_wall()))

    # ------------------------------------------------------------------ checks
    def check_health(self):
        """Stop with a diagnostic if the flow is no longer finite or violates CFL badly."""
        g, st = self.grid, self.stepper
        comm = g.comm.tompi4py()
        local = {}
        for name, vec in (("u", st.u), ("v", st.v)):
            a = g.owned_array(vec)
            bad = ~np.isfinite(a)
            if bad.any():
                j, i = np.argwhere(bad)[0]
                local[name] = (math.inf, i + g.owned.xs, j + g.owned.ys)
            else:
                k = np.unravel_index(np.argmax(np.abs(a)), a.shape)
                local[name] = (float(abs(a[k])), k[1] + g.owned.xs, k[0] + g.owned.ys)
        for name in ("u", "v"):
            m, i, j = max(comm.allgather(local[name]))
            if not math.isfinite(m):
                raise SimulationError(f"step {st.step_count}: {name} is not finite at cell "
                                      f"(i={i}, j={j}) x={(i + 0.5) * g.hx:.4g}, "
                                      f"y={(j + 0.5) * g.hy:.4g}")
            local[name] = (m, i, j)
        umax, vmax = local["u"][0], local["v"][0]
        ke = 0.5 * (st.u.norm() ** 2 + st.v.norm() ** 2) * g.hx * g.hy
        self.kinetic_energy = ke
        if ke > self.energy_limit:
            raise SimulationError(f"step {st.step_count}: kinetic energy {ke:.3g} exceeds 10x "
                                  "that of the steady driven flow at the inflow's peak "
                                  f"({self.energy_limit / 10:.3g}); the run has blown up; "
                                  "reduce time.dt")
        cfl = st.dt * (umax / g.hx + vmax / g.hy)
        if CFL_WARN < cfl <= 5.0 and not self._cfl_warned:
            m, i, j = max(local.values())
            self._cfl_warned = True
            self.run_warnings.append(
                f"advective CFL = {cfl:.3g} > {CFL_WARN:g} with |vel| = {m:.3g} at cell "
                f"(i={i}, j={j}): the flow outruns the time step and the explicit "
                "advection may blow up; reduce time.dt (or time.cfl)")
        if cfl > 5.0:
            m, i, j = max(local.values())
            raise SimulationError(f"step {st.step_count}: advective CFL = {cfl:.3g} (limit ~1) "
                                  f"with |vel| = {m:.3g} at cell (i={i}, j={j}); the run "
                                  f"has blown up; reduce time.dt")
        return cfl

    # ------------------------------------------------------------------ checkpoints
    def _components(self):
        comps = {"fluid": (self.stepper.state(), self.stepper.GRID_STATE)}
        for body in self.bodies:
            comps[body.name] = (body.state(), ())
        comps["coupling"] = ({f"{name}:{k}": v for name, st in self.integrator.state().items()
                              for k, v in st.items()}, ())
        return comps

    def save_checkpoint(self, out):
        """Write ``OUT/checkpoint.h5`` (collective; see :mod:`clot_petsc.io.checkpoint`),
        after appending the bodies' per-step rows since the last one to their record
        files in ``OUT`` (diagnostics.csv, obstacle.csv), where the checkpoint counts them.

        Raises
        ------
        OutputError
            On every rank, if it could not be written; the previous checkpoint is kept.
        """
        from .io.atomic import on_rank0
        from .io.checkpoint import save
        # the bodies' per-step rows go to their record files first: the checkpoint counts
        # them there instead of carrying them
        on_rank0(self.grid.comm.tompi4py(), self.flush_body_records, out)
        save(Path(out) / "checkpoint.h5", self.grid, self._components(), to_toml(self.scene))

    def restore(self, path):
        """Continue from a checkpoint written by :meth:`save_checkpoint` (collective).

        The bodies' per-step rows are read back from their record files beside the
        checkpoint (which counts them there); the first write of those files into that
        folder cuts them back to the checkpoint's rows.

        Returns
        -------
        str
            The TOML text of the scene the checkpoint was written by.

        Raises
        ------
        CheckpointError
            On every rank alike, for a checkpoint that is unreadable, foreign, corrupted,
            impossible or incomplete for this scene, or whose record files beside it do
            not hold the rows it counts; the state is then unusable.
        """
        from .io.atomic import agree
        from .io.checkpoint import CheckpointError, load
        from .io.rowfile import RowFileError
        scene_text, comps = load(path, self.grid)
        error = None
        try:
            self.stepper.set_state(comps["fluid"])
            for body in self.bodies:
                if body.name not in comps:
                    raise KeyError(f"{body.name} (the scene has one, the checkpoint not)")
                body.set_state(comps[body.name])
                body.restore_records(Path(path).parent)
            coupling = {}
            for key, v in comps.get("coupling", {}).items():
                name, k = key.split(":", 1)
                coupling.setdefault(name, {})[k] = v
            for body in self.bodies:   # (checkpoints that kept N_at with the body)
                if body.name not in coupling and "N_at" in comps[body.name]:
                    coupling[body.name] = {"N_at": comps[body.name]["N_at"]}
            self.integrator.set_state(coupling)
        except RowFileError as exc:
            error = str(exc)
        except (KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
            text = str(exc).strip("'\"") or type(exc).__name__
            error = f"{path} does not fit this scene or is incomplete: {text}"
        try:
            agree(self.grid.comm.tompi4py(), error)
        except Exception as exc:
            raise CheckpointError(str(exc)) from None
        return scene_text

    # ------------------------------------------------------------------ loop
    def run(self, outdir, steps=None, stop_after=None):
        """Advance to step ``steps`` (default: the scene's) and write results into ``outdir``.

        A run that already holds a restored state continues from its step.  The folder is
        locked for the run (:func:`clot_petsc.io.folder.claim`; another job's folder is
        refused with :class:`~clot_petsc.io.folder.FolderInUse`).  SIGTERM or SIGINT (on
        any rank) ends the run within 0.2 s of steps or one step, whichever is longer,
        on every rank alike, after writing a checkpoint; ``stop_after`` does the same
        after that many steps (for tests).  A file that cannot be written (a full disk)
        stops every rank alike with :class:`~clot_petsc.io.atomic.OutputError`, the last
        checkpoint intact.  Returns the summary dict, with ``interrupted`` set if
        stopped.  What happens between steps is a :class:`clot_petsc.schedule.Schedule`;
        code outside the package adds callbacks through
        :func:`clot_petsc.schedule.register`.
        """
        from .io.atomic import on_rank0
        from .io.folder import claim
        from .schedule import catch_signals
        g = self.grid
        steps = self.scene["time"]["steps"] if steps is None else steps
        out = Path(outdir)
        comm = g.comm.tompi4py()
        with claim(out, comm), catch_signals() as caught:
            on_rank0(comm, write_text, out / "scene.toml", to_toml(self.scene))
            try:
                return self._loop(out, steps, stop_after, caught)
            except SimulationError as exc:
                # keep what led up to the blow-up: the records so far and why it stopped
                def keep():
                    self.write_body_records(out)
                    write_text(out / "summary.json", json.dumps(
                        {"steps": self.stepper.step_count, "t": self.stepper.t,
                         "stopped": str(exc)}, indent=2) + "\n")
                on_rank0(comm, keep)
                raise

    def _loop(self, out, steps, stop_after, caught):
        """The steps, each followed by the run's schedule, then the end-of-run files.

        The end-of-run files are written by rank 0 in this order: the body records,
        ``figures.pending`` (where figures are due), ``summary.json``, ``results.xdmf``,
        the figures, and ``figures.pending`` removed: a run killed while drawing is
        finished and says that its figures are still to be made (a sweep makes them).
        """
        from . import schedule as sch
        from .io.atomic import on_rank0, remove_quietly
        from .io.folder import FIGURES_PENDING
        st, g = self.stepper, self.grid
        first = st.step_count
        t0 = time.perf_counter()
        schedule = sch.build(self, out, first, steps, caught, stop_after=stop_after,
                             signal_every=SIGNAL_EVERY)
        for n in range(first + 1, steps + 1):
            self.step()
            if schedule.after_step(n):
                break
        stop = schedule.stopped
        interrupted = stop.signal if stop is not None and stop.signal else None
        ended_early = stop.reason if stop is not None and not stop.signal else None
        wall = time.perf_counter() - t0
        if interrupted is None:
            self.write(out / "fields_final.h5", history=True)
        summary = {"steps": st.step_count, "t": st.t, "wall_seconds": wall,
                   "interrupted": interrupted, "restarted_from": first or None,
                   "ranks": g.size, "solvers": self.solvers, "ended_early": ended_early,
                   "max_divergence": float(g.comm.tompi4py().allreduce(
                       np.abs(st.divergence()).max(), op=MPI.MAX))}
        summary["phase_seconds"] = self.phase_seconds()
        summary.update(self.body_summaries())
        figures = bool(self.scene["output"]["plots"]) and interrupted is None

        def finish():
            self.write_body_records(out)
            if figures:
                write_text(out / FIGURES_PENDING, "figures still to be made: run "
                           f"`python -m clot_petsc plot {out}`\n")
            write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
            from .io.xdmf import write_xdmf
            write_xdmf(out)
            if figures:
                from .io.plots import make_all
                make_all(out)
                remove_quietly(out / FIGURES_PENDING)
        on_rank0(g.comm.tompi4py(), finish)
        return summary

    def progress_text(self):
        """The model's part of a progress line, after the flow time.

        Returns
        -------
        str
            ``'  t_phys ... s  bonds ...  emboli ...'`` for a clot scene, '' otherwise.
        """
        return "" if self.clot is None else self.clot.progress_text()

    def stop_reason(self):
        """Why the run should end now, before its last step, if it should.

        A detachment study needs only the first emboli: ``clot.stop_at_emboli`` > 0 ends
        the run once that many formed.  The clot is replicated, so every rank answers
        alike.

        Returns
        -------
        str or None
            The reason (``ended_early`` in summary.json), None to go on.
        """
        if self.clot is None:
            return None
        return self.clot.stop_reason(self.scene["clot"]["stop_at_emboli"])

    def pending_warnings(self):
        """Warnings about the run that arose since the last call, each handed out once
        (a boundary sparser than a grid cell tends to stay so, and one line says it).

        Returns
        -------
        list of str
            One line each, without the step (the caller adds it).
        """
        out, self.run_warnings = self.run_warnings, []
        return out + ([] if self.clot is None else self.clot.pending_warnings())

    def resolution_notes(self):
        """What the grid does not resolve of the scene's bodies (list of str, one line
        each): not warnings, the run is sound, but an answer it gives may not be
        converged in the grid."""
        return [] if self.clot is None else self.clot.resolution_notes()

    def pending_notes(self):
        """The resolution notes, handed out once a run (after its first step, so that a
        run refused at its first solve says only why)."""
        if self._noted:
            return []
        self._noted = True
        return self.resolution_notes()

    # ------------------------------------------------------------------ results
    def phase_seconds(self):
        """Wall seconds per named phase of this process's steps, averaged over ranks
        (collective): the stepper's phases, each body's and its coupling's.  Nested
        phases are included in their parents ('clot spread' in 'advection', 'ib
        projection' in 'clot implicit'); PETSc's -log_view stages of the same names
        count them apart.  The same figures as -log_view's without its logging overhead
        (bench/fullrun.py reports both)."""
        mine = dict(self.stepper.timers)
        mine.update(self.integrator.phase_timers())
        mine.update(self.timers)
        every = self.grid.comm.tompi4py().allgather(mine)
        names = sorted({k for d in every for k in d})
        return {k: float(np.mean([d[k] for d in every if k in d])) for k in names}

    def clot_summary(self):
        """What happened to the clot (see :meth:`ClotModel.summary`)."""
        return self.clot.summary()

    def body_summaries(self):
        """{body name: its summary} for summary.json (bodies with nothing to say left
        out)."""
        out = {b.name: s for b in self.bodies if (s := b.summary())}
        if self.wall_load is not None and "clot" in out:
            from .wall_load import summary
            out["clot"].update(summary(self.clot.history))
        return out

    def write_body_records(self, out):
        """Each body's own result files (rank 0)."""
        for b in self.bodies:
            b.write_records(out)

    def flush_body_records(self, out):
        """Each body's per-step record files brought up to the steps so far (rank 0)."""
        for b in self.bodies:
            b.flush_records(out)

    def write(self, path, history=False):
        """A fields file: the flow and the bodies' state; with ``history`` (the run's
        final file) also their records so far."""
        st = self.stepper
        extra = {}
        for b in self.bodies:
            extra.update(b.fields(history))
        write_fields(path, self.grid, {"u": st.u, "v": st.v, "p": st.p},
                     attrs={"t": st.t, "step": st.step_count, "scene": to_toml(self.scene)},
                     inflow=self.inflow, t=st.t, extra=extra or None)
