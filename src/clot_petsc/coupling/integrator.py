"""One time step of the flow and its immersed bodies, in the order of the algorithm.

:meth:`CoupledIntegrator.advance` is the whole coupled step (docs/model.md, the
coupling).  For every body, with its coupling scheme (:mod:`.schemes`):

1. **explicit forces** -- the markers' positions X^n and the points the fluid sees of
   them (the body's marker layout, or the markers themselves); where the body's
   stiffness changed (or the implicit coupling has no lagged inverse for this marker
   set) the body rebuilds its stiffness K and the scheme its marker-space inverse; the
   scheme builds J at the step's points; the body's explicit force F (the known part F0
   of the end-of-step force, or the thesis's full force);
2. **spread** F into the velocity right-hand side (inside the fluid's predictor);
3. **fluid predictor** (advection, body force, implicit viscosity) and **projection**;
4. **implicit correction** -- the stiffness part of the force on the projected
   velocity (implicit coupling), so that the markers' velocity U is the velocity the
   force assumed;
5. **boundary move** X^{n+1} = X^n + dt U; **interior equilibrium**;
6. **force convergence** (implicit coupling) -- where the body's force at X^{n+1}
   differs from the linearised force the fluid received, the difference is added to
   the step's force with its implicit response, and 5 is repeated (a chord iteration);
7. **topology** (bonds snap, pieces break off); **diagnostics**.

The integrator owns the step's record of each body (:class:`clot_petsc.body.StepRecord`)
and nothing else: the fluid, the schemes and the bodies keep their own state, and talk
only through their public operations.  Every phase is a PETSc log stage named
'<body> <phase>' (e.g. 'clot forces'), so ``-log_view`` shows where the time goes.
"""
from __future__ import annotations

import numpy as np

from ..timing import phases

#: chord corrections of a body's end-of-step force in one step (converge_forces); a
#: defect left after them stays in the step's diagnostics (the force balance)
MAX_FORCE_CORRECTIONS = 8
#: the phases of each body, in the order of the step
PHASES = ("forces", "spread", "implicit", "equilibrium", "topology", "diagnostics")


class CoupledIntegrator:
    """Advances a fluid and its immersed bodies by one coupled time step.

    Parameters
    ----------
    fluid : clot_petsc.fluid.stepper.Stepper
        Offers ``predict(force)``, ``project()``, ``end_step()`` and the projections
        the schemes use.
    bodies : list of clot_petsc.body.Body
    schemes : list
        One coupling scheme per body (:func:`.schemes.make_coupling`).
    """

    def __init__(self, fluid, bodies=(), schemes=()):
        if len(bodies) != len(schemes):
            raise ValueError("one coupling scheme per body")
        self.fluid = fluid
        self.pairs = list(zip(bodies, schemes))
        self.records = [None] * len(self.pairs)
        #: wall seconds per phase (the same names as the PETSc log stages)
        self.timers = {}
        self._ph = [{p: ph for p, ph in zip(PHASES, phases(
            self.timers, *(f"{b.name} {p}" for p in PHASES)).values())}
            for b, _ in self.pairs]

    def coupling(self, name):
        """The coupling scheme of the body called ``name``."""
        return self.pairs[self._index(name)][1]

    def record(self, name):
        """The last step's :class:`~clot_petsc.body.StepRecord` of the body ``name``."""
        return self.records[self._index(name)]

    def _index(self, name):
        for k, (body, _) in enumerate(self.pairs):
            if body.name == name:
                return k
        raise KeyError(name)

    def advance(self):
        """One coupled step (module docstring)."""
        if not self.pairs:
            self.fluid.step()
            return
        self.explicit_forces()
        self.fluid.predict(force=self.spread)   # advection, the spread forces, viscosity
        self.fluid.project()
        self.implicit_correction()
        self.fluid.end_step()
        self.move_and_relax()
        self.converge_forces()
        self.update_topology()
        self.record_diagnostics()

    # ------------------------------------------------------------ the phases
    def _each(self, phase):
        """(body, scheme, record, phase timer) of every body, in order."""
        for k, (body, scheme) in enumerate(self.pairs):
            yield body, scheme, self.records[k], self._ph[k][phase]

    def explicit_forces(self):
        """Every body's markers, its stiffness and maps rebuilt where stale, its force."""
        fluid = self.fluid
        for k, (body, scheme) in enumerate(self.pairs):
            with self._ph[k]["forces"]:
                X = body.markers()
                lay = body.marker_layout(X)
                if scheme.kind == "implicit":
                    ids = body.marker_ids()
                    if body.stiffness_changed() or scheme.stale(X, lay, ids):
                        scheme.prepare(X, body.stiffness(), fluid, lay, ids)
                scheme.begin(X, fluid, lay)
                self.records[k] = body.begin_step(X)

    def spread(self, t, ru, rv, scale):
        """The fluid's body-force slot: every body's explicit force into the velocity
        right-hand sides ru, rv (times ``scale`` = dt)."""
        step = self.fluid.step_count
        for _, scheme, rec, ph in self._each("spread"):
            with ph:
                scheme.spread(rec.X, rec.F, ru, rv, scale, step)

    def implicit_correction(self):
        """The implicit part of every body's force, on the projected velocity."""
        for _, scheme, _, ph in self._each("implicit"):
            with ph:
                scheme.correct(self.fluid)

    def move_and_relax(self):
        """Markers to the end of the step with the scheme's velocity; the rest of each
        body to its equilibrium there."""
        fluid = self.fluid
        for body, scheme, rec, ph in self._each("equilibrium"):
            with ph:
                rec.U = scheme.velocity(rec.X, fluid)
                body.move(rec, fluid.step_count)
                body.relax(rec, fluid.step_count, fluid.t)

    def converge_forces(self):
        """The implicit coupling's end-of-step force made the body's own, not only its
        linearisation: while a body reports a force defect (:meth:`Body.force_defect`:
        its force at X^{n+1} against the force the fluid received), that defect is added
        to the step's force, with its implicit response (the same marker solve and
        lagged stiffness), and the body moved and relaxed again -- a chord iteration on
        the backward-Euler force, at most ``MAX_FORCE_CORRECTIONS`` a step, and only while
        each defect is at most half the one before (what no longer halves is the solves'
        round-off, or a linearisation the body rebuilds for the next step)."""
        fluid = self.fluid
        for k, (body, scheme) in enumerate(self.pairs):
            if scheme.kind != "implicit":
                continue
            rec, ph = self.records[k], self._ph[k]
            last = np.inf
            for _ in range(MAX_FORCE_CORRECTIONS):
                rec.F_applied = scheme.applied_force(rec.F)
                dF = body.force_defect(rec)
                # (a defect that no longer halves is the round-off of the solves)
                size = np.inf if dF is None else float(np.linalg.norm(dF))
                if not scheme.agree(dF is not None and size <= 0.5 * last):
                    break
                last = size
                with ph["implicit"]:
                    scheme.correct_defect(fluid, dF)
                    rec.U = scheme.velocity(rec.X, fluid)
                with ph["equilibrium"]:
                    body.move(rec, fluid.step_count)
                    body.relax(rec, fluid.step_count, fluid.t)

    def update_topology(self):
        for body, _, _, ph in self._each("topology"):
            with ph:
                body.update_topology(self.fluid.step_count, self.fluid.t)

    def record_diagnostics(self):
        """Each body's diagnostics, with the force its markers applied to the fluid."""
        for body, scheme, rec, ph in self._each("diagnostics"):
            with ph:
                rec.F_applied = scheme.applied_force(rec.F)
                rec.solve = scheme.solve_stats()
                body.record(rec, self.fluid.step_count, self.fluid.t)

    # ------------------------------------------------------------ checkpoints
    def state(self):
        """{body name: its scheme's state} (where the lagged maps were built)."""
        return {body.name: scheme.state() for body, scheme in self.pairs}

    def set_state(self, states):
        """Rebuild each scheme's maps from :meth:`state`'s dict, with the stiffness each
        body restored (call after the bodies' and the fluid's ``set_state``)."""
        for body, scheme in self.pairs:
            st = states.get(body.name, {})
            if st and scheme.kind == "implicit":
                scheme.set_state(st, body.stiffness(rebuild=False), self.fluid,
                                 body.marker_layout)

    def phase_timers(self):
        """Wall seconds per phase of the bodies and of their schemes' grid work."""
        out = dict(self.timers)
        for _, scheme in self.pairs:
            out.update(scheme.timers)
        return out
