"""Compose the parts a scene asks for and run the time loop.

A flow-only scene builds the grid, the inflow and the stepper -- nothing else is imported
or constructed (``clot_petsc.clot`` and ``clot_petsc.ib`` stay unimported).  A scene with
an enabled [clot] section adds the clot model (network, SNES, delta transfer, coupling).
"""
from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from .errors import SimulationError
from .fluid.inflow import make_inflow
from .fluid.stepper import Stepper
from .grid import MACGrid
from .io.atomic import write_csv, write_text
from .io.console import log
from .io.fields import write_fields
from .scene import to_toml


def choose_solvers(scene, grid):
    """Resolve ``auto`` solver families (see docs/benchmarks.md for the measurements).

    The fast-transform solver is exact and was the fastest at every measured size on 1
    and 2 ranks; it needs the default x-only process layout, which every grid here has.
    """
    fam = {}
    for which in ("pressure", "velocity"):
        choice = scene["solver"][which]
        fam[which] = ("fft" if grid.proc_sizes[1] == 1 else "amg") if choice == "auto" else choice
    return fam


#: how often (steps) the ranks agree on whether a signal arrived
SIGNAL_EVERY = 10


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
                                  fl["pulse_amplitude"], fl["pulse_frequency"])
        self.solvers = choose_solvers(scene, self.grid)
        self.stepper = Stepper(self.grid, fl["Re"], tm["dt"], self.inflow, scheme=tm["scheme"],
                               upwind=fl["upwind"], pressure_solver=self.solvers["pressure"],
                               velocity_solver=self.solvers["velocity"],
                               rtol=scene["solver"]["rtol"])
        if fl["inflow"] in ("poiseuille", "uniform"):  # steady inflow: start developed
            self.grid.set_from_function(self.stepper.u, "u", lambda X, Y: self.inflow(0.0, Y))
        self.clot = self.obstacle = None
        if scene["clot"]["enabled"]:
            from .clot.build import build_clot  # only a clot scene imports the clot parts
            self.clot, self.scales = build_clot(scene, self.grid)
        if scene["obstacle"]["enabled"]:
            from .ib.obstacle import build_obstacle
            self.obstacle = build_obstacle(scene, self.grid)
        self.bodies = [b for b in (self.clot, self.obstacle) if b is not None]

    def step(self):
        """One time step of the flow and of the immersed bodies the scene has."""
        st = self.stepper
        if not self.bodies:
            st.step()
            return
        fills = [b.force(st) for b in self.bodies]
        if len(fills) == 1:
            force = fills[0]
        else:
            def force(t, ru, rv, scale):  # each body adds its spread force
                for f in fills:
                    f(t, ru, rv, scale)

        def after(stp):
            for b in self.bodies:
                b.after_projection(stp)
        st.step(force=force, after_projection=after)
        for b in self.bodies:
            b.finish(st)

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
        # a driven channel holds at most about the energy of its steady Poiseuille flow,
        # 0.6 lx ly U^2 (x (1 + A2/A1)^2 when pulsatile); far beyond it is garbage
        ke = 0.5 * (st.u.norm() ** 2 + st.v.norm() ** 2) * g.hx * g.hy
        fl = self.scene["flow"]
        ke_ref = 0.6 * g.lx * g.ly * (fl["mean_speed"] * (1 + fl["pulse_amplitude"])) ** 2
        self.kinetic_energy = ke
        if ke > 10.0 * ke_ref:
            raise SimulationError(f"step {st.step_count}: kinetic energy {ke:.3g} exceeds 10x "
                                  f"that of the steady driven flow ({ke_ref:.3g}); the run has "
                                  "blown up; reduce time.dt")
        cfl = st.dt * (umax / g.hx + vmax / g.hy)
        if cfl > 5.0:
            m, i, j = max(local.values())
            raise SimulationError(f"step {st.step_count}: advective CFL = {cfl:.3g} (limit ~1) "
                                  f"with |vel| = {m:.3g} at cell (i={i}, j={j}); the run "
                                  f"has blown up; reduce time.dt")
        return cfl

    # ------------------------------------------------------------------ checkpoints
    def _components(self):
        comps = {"fluid": (self.stepper.state(), self.stepper.GRID_STATE)}
        if self.clot is not None:
            comps["clot"] = (self.clot.state(), ())
        if self.obstacle is not None:
            comps["obstacle"] = (self.obstacle.state(), ())
        return comps

    def save_checkpoint(self, out):
        from .io.checkpoint import save
        save(Path(out) / "checkpoint.h5", self.grid, self._components(), to_toml(self.scene))

    def restore(self, path):
        """Continue from a checkpoint written by :meth:`save_checkpoint`."""
        from .io.checkpoint import load
        _, comps = load(path, self.grid)
        self.stepper.set_state(comps["fluid"])
        if self.clot is not None:
            self.clot.set_state(comps["clot"], self.stepper)
        if self.obstacle is not None:
            self.obstacle.set_state(comps["obstacle"], self.stepper)

    # ------------------------------------------------------------------ loop
    def run(self, outdir, steps=None, stop_after=None):
        """Advance to step ``steps`` (default: the scene's) and write results into ``outdir``.

        A run that already holds a restored state continues from its step.  SIGTERM or
        SIGINT (on any rank) ends the run within ``SIGNAL_EVERY`` steps, on every rank
        alike, after writing a checkpoint; ``stop_after`` does the same after that many
        steps (for tests).  Returns the summary dict, with ``interrupted`` set if stopped.
        """
        g = self.grid
        steps = self.scene["time"]["steps"] if steps is None else steps
        out = Path(outdir)
        rank = g.rank
        comm = g.comm.tompi4py()
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)
            write_text(out / "scene.toml", to_toml(self.scene))
        comm.Barrier()
        caught = []
        old = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
               for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            return self._loop(out, steps, stop_after, caught)
        except SimulationError as exc:
            # keep what led up to the blow-up: the records so far and why it stopped
            if rank == 0:
                if self.clot is not None:
                    self.write_clot_records(out)
                write_text(out / "summary.json", json.dumps(
                    {"steps": self.stepper.step_count, "t": self.stepper.t,
                     "stopped": str(exc)}, indent=2) + "\n")
            raise
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)

    def _loop(self, out, steps, stop_after, caught):
        st, g = self.stepper, self.grid
        rank = g.rank
        comm = g.comm.tompi4py()
        ckpt = self.scene["output"]["checkpoint"]
        first = st.step_count
        every = self.scene["output"]["interval"]
        snapshots = set(self.scene["output"]["snapshots"])
        progress = self.scene["output"]["progress"]
        t0 = time.perf_counter()
        cfl = 0.0
        interrupted = None
        warned_spacing = False
        # test hook: CLOT_PETSC_FAULT="RANK:STEP" raises on that rank alone, to check that
        # an error on one rank stops the whole job (tests/test_cli.py)
        fault = os.environ.get("CLOT_PETSC_FAULT")
        fault = tuple(int(x) for x in fault.split(":")) if fault else None
        # detachment studies need only the first emboli: end the run once that many formed
        # (the clot is replicated, so every rank decides alike)
        stop_emboli = self.scene["clot"]["stop_at_emboli"] if self.clot is not None else 0
        ended_early = None
        for n in range(first + 1, steps + 1):
            if fault is not None and fault == (rank, n):
                raise RuntimeError(f"injected fault on rank {rank} at step {n}")
            self.step()
            if self.clot is not None and not warned_spacing and self.clot.history and \
                    self.clot.history[-1]["spacing_ratio"] > 1.0:
                warned_spacing = True
                log.warning(f"clot_petsc: step {n}: boundary beads are "
                            f"{self.clot.history[-1]['spacing_ratio']:.2f} grid cells apart "
                            "somewhere; fluid leaks through a boundary sparser than 1 cell")
            # a signal may reach the ranks at different steps: agree before acting on it,
            # every SIGNAL_EVERY steps (an allreduce every step would add a
            # synchronisation of the ranks to a step of about 1 ms), so a signal ends the
            # run within SIGNAL_EVERY steps
            sig = 0
            if n % SIGNAL_EVERY == 0 or n == steps:
                sig = caught[-1] if caught else 0
                if comm.Get_size() > 1:
                    sig = comm.allreduce(sig, op=MPI.MAX)
            if stop_after is not None and n - first >= stop_after:
                sig = sig or signal.SIGTERM
            if sig:
                self.save_checkpoint(out)
                interrupted = int(sig)
                log.warning(f"clot_petsc: stopped by signal {sig} after step {st.step_count}; "
                            f"checkpoint written; continue with: run --restart {out}")
                break
            if ckpt and n % ckpt == 0 and n < steps:
                self.save_checkpoint(out)
            if n % 10 == 0 or n == steps:
                cfl = self.check_health()
            if (every and n % every == 0) or st.step_count in snapshots:
                self.write(out / f"fields_{st.step_count:06d}.h5")
            if stop_emboli and self._emboli_formed() >= stop_emboli:
                ended_early = f"{stop_emboli} emboli formed (clot.stop_at_emboli)"
                log.info(f"clot_petsc: step {st.step_count}: {ended_early}; run ends")
                break
            if progress and (n % progress == 0 or n == steps):
                el = time.perf_counter() - t0
                rate = (n - first) / el if el > 0 else float("inf")
                extra = ""
                if self.clot is not None:
                    h = self.clot.history[-1]
                    extra = (f"  t_phys {h['t_phys']:.4f} s  bonds {h['bonds_alive']}  "
                             f"emboli {h['emboli'] + h['emboli_exited']}")
                log.info(f"step {st.step_count:7d}  t = {st.t:.4f}{extra}  {rate:7.1f} "
                         f"steps/s  ETA {(steps - n) / rate:6.1f} s  CFL {cfl:.3f}")
        wall = time.perf_counter() - t0
        if interrupted is None:
            self.write(out / "fields_final.h5")
        summary = {"steps": st.step_count, "t": st.t, "wall_seconds": wall,
                   "interrupted": interrupted, "restarted_from": first or None,
                   "ranks": g.size, "solvers": self.solvers, "ended_early": ended_early,
                   "max_divergence": float(g.comm.tompi4py().allreduce(
                       np.abs(st.divergence()).max(), op=MPI.MAX))}
        summary["phase_seconds"] = self.phase_seconds()
        if self.clot is not None:
            summary["clot"] = self.clot_summary()
        if self.obstacle is not None and self.obstacle.history:
            h = self.obstacle.history[-1]
            summary["obstacle"] = {"drag": h["drag"], "lift": h["lift"],
                                   "max_offset": h["max_offset"]}
        if rank == 0:
            if self.clot is not None:
                self.write_clot_records(out)
            if self.obstacle is not None and self.obstacle.history:
                write_csv(out / "obstacle.csv", self.obstacle.history)
            write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
            from .io.xdmf import write_xdmf
            write_xdmf(out)
            if self.scene["output"]["plots"] and interrupted is None:
                from .io.plots import make_all
                make_all(out)
        return summary

    # ------------------------------------------------------------------ clot results
    def phase_seconds(self):
        """Wall seconds per named phase of this process's steps, averaged over ranks
        (collective): the stepper's phases, and the clot's with its implicit
        coupling's.  Nested phases are included in their parents ('clot spread' in
        'advection', 'ib projection' in 'clot implicit'); PETSc's -log_view stages of
        the same names count them apart.  The same figures as -log_view's without its
        logging overhead (bench/fullrun.py reports both)."""
        mine = dict(self.stepper.timers)
        if self.clot is not None:
            mine.update(self.clot.timers)
            if self.clot.implicit is not None:
                mine.update(self.clot.implicit.timers)
        every = self.grid.comm.tompi4py().allgather(mine)
        names = sorted({k for d in every for k in d})
        return {k: float(np.mean([d[k] for d in every if k in d])) for k in names}

    def _emboli_formed(self):
        return sum(1 for e in self.clot.events if e["event"] == "fragment" and e["embolus"])

    def clot_summary(self):
        """What happened to the clot: first snap, first embolus, emboli, in both times."""
        c = self.clot
        ev = c.events
        first = {}
        for kind, key in (("snap", "first_snap"), ("embolus", "first_embolus")):
            hit = [e for e in ev if e["event"] == kind or
                   (kind == "embolus" and e["event"] == "fragment" and e["embolus"])]
            first[key] = ({"step": hit[0]["step"], "t": hit[0]["t"], "t_phys_s": hit[0]["t_phys"]}
                          if hit else None)
        h = c.history[-1] if c.history else {}
        emb = [e for e in ev if e["event"] == "fragment" and e["embolus"]]
        return dict(first, bonds_initial=int(c.net.n_bonds),
                    bonds_alive=h.get("bonds_alive", int(c.net.n_bonds)),
                    emboli_formed=len(emb), emboli_exited=c.emboli_exited,
                    emboli_beads=[e["beads"] for e in emb],
                    emboli_area=[e["area"] for e in emb],
                    max_stretch=max((r["max_stretch"] for r in c.history), default=1.0),
                    coupling=c.coupling, kappa_star=c.law.kappa, eta_star=c.law.eta,
                    time_scale_s=self.scales.T)

    def write_clot_records(self, out):
        """diagnostics.csv (one row a step) and events.json, written then renamed."""
        if self.clot.history:
            write_csv(out / "diagnostics.csv", self.clot.history)
        write_text(out / "events.json", json.dumps(self.clot.events, indent=1) + "\n")

    def write(self, path):
        st = self.stepper
        extra = None
        if self.clot is not None:
            n, c = self.clot.net, self.clot
            extra = {"beads": n.X, "bead_kind": n.kind, "bead_active": c.active,
                     "bonds": n.bonds, "bond_alive": n.alive, "bond_rest_length": n.L0}
            if c.history:  # the diagnostics time series so far, one column per quantity
                cols = list(c.history[0])
                extra["diagnostics"] = np.array([[r[k] for k in cols] for r in c.history],
                                                dtype=float)
                extra["diagnostics_columns"] = np.array(cols, dtype="S")
            extra["events_json"] = np.frombuffer(json.dumps(c.events).encode(), dtype=np.uint8)
        write_fields(path, self.grid, {"u": st.u, "v": st.v, "p": st.p},
                     attrs={"t": st.t, "step": st.step_count, "scene": to_toml(self.scene)},
                     inflow=self.inflow, t=st.t, extra=extra)
