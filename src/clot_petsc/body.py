"""What an immersed body offers the coupled integrator, and the record of one step.

A body (the clot, a tethered obstacle, a body yet to be written) is a set of Lagrangian
IB markers with a force law.  The coupled integrator (:mod:`clot_petsc.coupling`) owns
the fluid-structure step; it asks each body, in this order, once a step:

1. :meth:`Body.markers` -- where its IB markers are at the start of the step;
2. :meth:`Body.stiffness_changed` / :meth:`Body.stiffness` -- the markers' linearised
   stiffness, for the implicit coupling (a new object whenever it was rebuilt);
3. :meth:`Body.begin_step` -- the force it applies this step, as a :class:`StepRecord`;
4. :meth:`Body.move` -- the markers move with the velocity the coupling gives them;
5. :meth:`Body.relax` -- whatever is not a marker settles (the clot's interior beads);
6. :meth:`Body.update_topology` -- bonds snap, pieces break off;
7. :meth:`Body.record` -- the step's diagnostics.

A body knows nothing of the grid transfer or of the marker-space solve, and the
coupling nothing of bonds or beads: both sides meet only in this interface and in
:mod:`clot_petsc.markerspace` (the stiffness operator).  This module imports nothing of
the package, so that bodies and couplings can both depend on it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StepRecord:
    """What one body's markers did in one step.

    Attributes
    ----------
    X : (n, 2) ndarray
        Marker positions at the start of the step.
    F : (n, 2) ndarray
        The force spread explicitly (for the implicit coupling the known part F0 of the
        linearised end-of-step force).
    lengths : ndarray or None
        The body's own per-step data that its later phases need (the clot: its bond
        lengths at the start of the step, the next step's dashpot reference).
    U : (n, 2) ndarray
        The markers' velocity over the step, set by the coupling.
    F_applied : (n, 2) ndarray
        The force the markers applied to the fluid over the step, set by the coupling
        before :meth:`Body.record` (a diagnostic).
    X1 : (n, 2) ndarray
        Marker positions at the end of the step, set by :meth:`Body.move`.
    solve : dict
        The coupling's own per-step numbers (for the implicit one: the marker solve's
        projections, rebuilds and residual), set with ``F_applied``; diagnostics.
    """

    X: np.ndarray
    F: np.ndarray
    lengths: np.ndarray | None = None
    U: np.ndarray | None = None
    F_applied: np.ndarray | None = None
    X1: np.ndarray | None = None
    solve: dict | None = None


class Body:
    """Base class of the immersed bodies: the coupled integrator's view of one.

    Subclasses set ``name`` (the prefix of their phase timers and log stages, e.g.
    ``'clot'``) and ``coupling`` (``'implicit'`` or ``'explicit'``), and implement the
    step's methods.  The defaults of the optional ones do nothing.
    """

    name = "body"
    coupling = "implicit"

    # ------------------------------------------------------------ the step
    def markers(self):
        """(n, 2) marker positions at the start of the step."""
        raise NotImplementedError

    def marker_ids(self):
        """(n,) int: an identity of each of :meth:`markers` that stays with it when the
        set changes (a clot's bead numbers), so that the coupling can keep what it knew
        of the markers that stay.  The default, the rows themselves, suits a body whose
        markers never change."""
        return np.arange(len(self.markers()))

    def marker_layout(self, X=None, edges=None):
        """How the fluid sees the markers: None where the body's markers (its moving
        points, :meth:`markers`) are the immersed-boundary markers themselves, else a
        :class:`clot_petsc.clot.surface.MarkerLayout` of denser points tied to them
        linearly (at positions X of the markers, default where they are now; along
        ``edges``, default the body's edges now)."""
        return None

    def stiffness_changed(self):
        """Whether the stiffness must be rebuilt although the markers did not move far
        (a changed topology, weakened bonds)."""
        return False

    def stiffness(self):
        """Rebuild and return the markers' stiffness (2n, 2n) at the current state: a
        dense array or a :class:`clot_petsc.markerspace.CondensedStiffness`, a new
        object for every rebuild."""
        raise NotImplementedError

    def begin_step(self, X):
        """The step's explicit force at markers ``X``, as a :class:`StepRecord`."""
        raise NotImplementedError

    def move(self, rec, step):
        """Move the markers by ``dt * rec.U``; set ``rec.X1``."""
        raise NotImplementedError

    def relax(self, rec, step, t):
        """Bring what is not a marker to its state at the end of the step."""

    def force_defect(self, rec):
        """Implicit coupling: the force the markers exert at the end of the step (after
        :meth:`move` and :meth:`relax`) minus ``rec.F_applied``, the linearised force the
        fluid received, as an (n, 2) array -- or None where the two agree within the
        body's tolerance (the default: a body whose force is linear in its markers'
        motion, exact as applied).  The integrator then corrects the step's force by it
        and moves the body again (a chord iteration)."""
        return None

    def update_topology(self, step, t):
        """Apply the step's irreversible changes (bonds snapping)."""

    def record(self, rec, step, t):
        """Append the step's diagnostics."""

    # ------------------------------------------------------------ the run
    def state(self):
        """The evolving state, for a checkpoint (a dict of arrays, numbers, lists)."""
        return {}

    def set_state(self, st):
        """Continue from :meth:`state`'s dict."""

    def progress_text(self):
        """A short addition to the run's progress line ('' for none)."""
        return ""

    def stop_reason(self):
        """Why the run should end now (a str), or None."""
        return None

    def pending_warnings(self):
        """Warnings for the run's log that arose since the last call."""
        return []

    def summary(self):
        """What the run's summary.json reports of this body (a JSON-able dict)."""
        return {}

    def fields(self, history=False):
        """Arrays to store beside the flow in each fields file ({} for none); with
        ``history`` (the run's last fields file) also the run's record so far."""
        return {}

    def flush_records(self, out):
        """Bring the body's per-step record files in the folder ``out`` up to the steps
        so far (rank 0 only), before a checkpoint that counts their rows there instead
        of carrying them (:mod:`clot_petsc.io.rowfile`)."""

    def restore_records(self, folder):
        """After :meth:`set_state`: read back the per-step records that the state counts
        in the body's record files in ``folder`` (every rank), or raise
        :class:`clot_petsc.io.rowfile.RowFileError`."""

    def write_records(self, out):
        """Write the body's own result files into the folder ``out`` (rank 0 only)."""
