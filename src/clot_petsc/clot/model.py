"""The clot as an immersed body: a Kelvin--Voigt bead network attached to the wall.

The coupled integrator (:mod:`clot_petsc.coupling`) drives it through the
:class:`clot_petsc.body.Body` interface, once a step (docs/model.md, the clot and the
coupling):

* :meth:`ClotModel.markers`: the boundary beads are the IB markers;
* :meth:`ClotModel.stiffness`: for the default ``implicit`` coupling, the linearised
  end-of-step stiffness K_eff of the boundary beads with the interior condensed in
  (:mod:`.stiffness`), rebuilt when bonds snapped or the coupling's maps are rebuilt;
* :meth:`ClotModel.begin_step`: the explicit force -- for the ``implicit`` coupling
  the known part F0 of the linearised end-of-step force (spring forces, with the
  interior's response condensed in), for the thesis's ``explicit`` coupling the full
  Kelvin--Voigt force of the current state;
* :meth:`ClotModel.move`: the boundary beads move with the velocity the coupling gives
  (implicit: the end-of-step velocity its force assumed, backward Euler, so the bond
  rates the force used are the rates the bonds get; explicit: the thesis's modified
  Euler);
* :meth:`ClotModel.relax`: the interior beads to equilibrium (:mod:`.equilibrium`);
* :meth:`ClotModel.update_topology`: over-stretched bonds snap (the same pass over the
  bonds makes the next step's spring forces and lengths at these positions),
  re-detection of the boundary, fragment labels (free pieces of at least
  ``embolus_min_area`` are emboli, smaller ones debris), free pieces leaving through the
  outflow;
* :meth:`ClotModel.record`: events and diagnostics.

The network is replicated on every rank and every rank does the same bead arithmetic, so
the clot evolves identically everywhere; only the grid work is distributed.
"""
from __future__ import annotations

import logging
import math

import numpy as np

from .. import _bonds, _clot_step
from ..body import Body, StepRecord
from ..errors import SimulationError
from . import porous_surface, stress, surface, topology
from .bonds import BondLaw
from .equilibrium import Equilibrium
from .network import ANCHOR, BOUNDARY
from .records import ClotRecords
from .stiffness import BoundaryResponse

COUPLINGS = ("implicit", "explicit")
#: the implicit coupling's K_eff is rebuilt when a step needed a force correction and it
#: is at least this many steps old (ClotModel.stiffness_changed)
REBUILD_AGE = 2
#: cells the grid must put across the clot's shortest foot bond for its stretch (the first
#: snap) to converge in the grid; below it the run's log says so (ClotModel.foot_cells)
FOOT_CELLS_MIN = 3.0
log = logging.getLogger("clot_petsc")


class ClotModel(Body):
    """A Kelvin--Voigt bead network attached to the wall, moving with the fluid.

    Parameters
    ----------
    network : Network
    grid : MACGrid
        For the channel's extent and the cell size (bead spacing against h, the channel
        a bead may not leave).
    kappa, eta : float
        Dimensionless spring and dashpot coefficients (kappa*, eta*).
    dt : float
    scales : clot_petsc.units.Scales
        For physical time in events and diagnostics.
    coupling : {'implicit', 'explicit'}
    tension_only : bool
    snap_ratio, snap_length, snap_reference : float
        The rupture test (:class:`clot_petsc.clot.bonds.BondLaw`).
    jacobian_lag : int
        Newton iterations a Jacobian of the interior equilibrium is kept for.
    exit_x : float, optional
        Free pieces (emboli and debris) with a bead beyond this x leave the model
        (default: three cells before the outflow, where a 4-point kernel's support
        reaches it).
    balance_tol : float
        Implicit coupling: the end-of-step force is corrected (:meth:`force_defect`)
        until the force the fluid received and the boundary beads' force at the end of
        the step, summed, differ by at most this fraction.  For a massless clot the
        latter is minus the anchors' adhesion, so the force balance the diagnostics
        report holds to this.  K_eff is rebuilt when a step needed a correction and is
        at least ``REBUILD_AGE`` steps old.  0: no corrections (the linearised force
        alone: a lagged K_eff then leaves errors of a few % to tens of % in a
        fast-deforming clot).
    embolus_min_area : float
        A free piece whose size (its beads' shares of the rest area,
        :func:`topology.bead_areas`) is at least this is an embolus, a smaller one is
        debris (``clot.embolus_min_area``; 0: every free piece is an embolus).
    marker_spacing : float
        The immersed-boundary markers are points along the boundary edges at most this
        far apart (:mod:`clot_petsc.clot.surface`); 0: the boundary beads themselves.
    surface_slip : float
        gamma* of a porous surface (:mod:`clot_petsc.clot.porous_surface`): the boundary
        beads slip through the fluid by gamma* times their force per length (implicit
        coupling only); 0: a sealed surface (they move with the fluid).
    """

    name = "clot"

    def __init__(self, network, grid, kappa, eta, dt, scales, coupling="implicit",
                 tension_only=False, snap_ratio=3.0, snap_length=0.0, snap_reference=0.0,
                 jacobian_lag=1,
                 exit_x=None,
                 balance_tol=0.005, embolus_min_area=0.0, marker_spacing=0.0,
                 surface_slip=0.0):
        if coupling not in COUPLINGS:
            raise ValueError(f"clot.coupling must be one of {COUPLINGS}")
        self.net, self.grid, self.dt, self.scales = network, grid, float(dt), scales
        self.coupling, self.balance_tol = coupling, float(balance_tol)
        self.exit_x = grid.lx - 3.0 * grid.hx if exit_x is None else float(exit_x)
        self.law = BondLaw(network, kappa, eta, dt, tension_only=tension_only,
                           snap_ratio=snap_ratio, snap_length=snap_length,
                           snap_reference=snap_reference)
        self.equilibrium = Equilibrium(self.law, lag=jacobian_lag)
        self.response = BoundaryResponse(network, self.law.stiffness)
        self.lysis = None     # optional bond degradation (clot_petsc.clot.lysis)
        self.brownian = None  # optional random forces (clot_petsc.clot.brownian)
        #: each bead's share of the area at the build (the rest state): a piece's size
        self.bead_area = topology.bead_areas(network)
        #: the shortest foot bond's rest length at the build (kinds change as bonds
        #: snap; a restart builds the same network first): foot_cells
        feet = network.foot_bonds()
        self._foot_length = float(network.L0[feet].min()) if len(feet) else math.inf
        self.embolus_min_area = float(embolus_min_area)
        self.records = ClotRecords(scales, topology.fragments(network).labels)
        self.active = np.ones(network.n_beads, dtype=bool)   # False once an embolus left
        self.lprev = network.lengths()                         # bond lengths at step n-1
        #: the topology's version: counts relabellings and emboli leaving (keys the
        #: per-topology caches: the moving beads, the diagnostics' bond sets)
        self._topo_version = 0
        #: the fragments, the boundary edges and the surviving triangles of the current
        #: labelling (made by _relabel)
        self._frags = self._bedges = self._tri_alive = None
        self._stale_K = True   # the stiffness no longer matches the topology
        self._K_age = 0        # steps since K_eff was built
        #: where the last K_eff was built (positions, kinds, flags, moving beads, lysis
        #: factors): a restart rebuilds the same one there
        self._K_built = None
        #: work arrays: the markers at the start and end of the step, their force, the
        #: spring forces over all beads, the two length buffers (this step's and lprev)
        self._X0 = self._X1 = self._F0 = None
        self._Fbuf = np.empty((network.n_beads, 2))
        self._lbuf = [np.empty(network.n_bonds), self.lprev]
        #: (F, l) at the current positions, made by the last snap test, or None
        self._next_forces = None
        self._cache = {}   # per-topology: the diagnostics' bond sets
        self._moving = (None, None)   # (topology version, the moving beads)
        self._F_random = None   # the step's random forces (brownian), or None
        #: the bonds to an anchor that snapped at the end of the last step: they held
        #: their force over it (the step's adhesion)
        self._snapped_anchor = np.zeros(0, dtype=np.int64)
        self._warned_spacing = False
        self.marker_spacing = float(marker_spacing)
        if surface_slip and coupling != "implicit":
            raise ValueError("a porous surface needs the implicit coupling")
        self.surface_slip = float(surface_slip)
        #: a porous surface's maps for the last K_eff: (K_eff, beta, K', A), or None
        self._slip = None
        self._F0_sealed = None   # this step's F0 before the porous surface's map
        self._layout = None   # the last marker layout made (marker_layout)

    # ---------------------------------------------------------------- views
    @property
    def events(self):
        """The event log (snaps, fragments, emboli leaving, snap-throughs)."""
        return self.records.events

    @property
    def history(self):
        """The diagnostics, one dict per step."""
        return self.records.history

    @property
    def emboli_exited(self):
        return self.records.emboli_exited

    @property
    def debris_exited(self):
        return self.records.debris_exited

    def _cached(self, what, make):
        """A value that changes only with the topology, made when it changed."""
        key = (what, self._topo_version)
        if key not in self._cache:
            self._cache = {k: v for k, v in self._cache.items() if k[1] == key[1]}
            self._cache[key] = make()
        return self._cache[key]

    def moving(self):
        """Indices of the beads that move with the fluid and spread force."""
        if self._moving[0] != self._topo_version:   # (kinds change only with it)
            self._moving = (self._topo_version,
                            np.flatnonzero((self.net.kind == BOUNDARY) & self.active))
        return self._moving[1]

    def pieces_on_wall(self):
        """(m,) bool over :meth:`moving`: whether each moving bead belongs to a piece
        still anchored to the wall (the others are free: emboli and debris)."""
        if self._frags is None:
            self._relabel()
        frags = self._frags
        return self._cached("on_wall", lambda: frags.anchored[frags.labels[self.moving()]])

    def _hint(self):
        return (" (the explicit coupling is unstable for this eta*, dt and grid: use "
                "clot.coupling = 'implicit')" if self.coupling == "explicit" else "")

    # ---------------------------------------------------------------- the step
    def markers(self):
        mv = self.moving()
        if self._X0 is None or len(self._X0) != len(mv):
            self._X0, self._X1, self._F0 = (np.empty((len(mv), 2)) for _ in range(3))
        np.take(self.net.X, mv, axis=0, out=self._X0)
        return self._X0

    def marker_ids(self):
        """The bead numbers of :meth:`markers` (the moving beads)."""
        return self.moving()

    def _anchors(self):
        """Indices of the wall anchors (fixed for the run: kinds never make or unmake
        one), the fixed points of the marker layout's edges."""
        return self._cached("anchors", lambda: np.flatnonzero(self.net.kind == ANCHOR))

    def _edges(self):
        """The boundary edges that carry markers, as pairs of rows of the points
        [markers(); the anchors]: between two moving beads, and from a moving bead to a
        wall anchor (the clot's foot: its points close the surface down to the wall;
        the anchor is the second column).  Edges between two anchors lie on the wall
        and carry none."""
        if self._bedges is None:   # (before the first step's labelling)
            self._relabel()
        mv, an = self.moving(), self._anchors()
        loc = np.full(self.net.n_beads, -1, dtype=np.int64)
        loc[mv] = np.arange(len(mv))
        loc[an] = len(mv) + np.arange(len(an))
        e = loc[self.net.bonds[self._bedges]]
        e = e[(e >= 0).all(axis=1)]
        e = e[(e < len(mv)).any(axis=1)]
        flip = e[:, 0] >= len(mv)   # (the anchor second)
        e[flip] = e[flip, ::-1]
        return np.ascontiguousarray(e)

    def _anchor_points(self):
        """The anchors' positions (they never move), the fixed ends of marker edges."""
        return self._cached("anchor_points", lambda: self.net.X[self._anchors()])

    def _edge_points(self, X):
        """The points the marker edges index: the moving beads at X, then the anchors."""
        return np.vstack([X, self._anchor_points()])

    def _marker_gap(self, X1):
        """The largest distance between neighbouring markers along the boundary edges,
        with the step's layout (its points per edge) at the markers' end-of-step
        positions X1."""
        lay = self._layout
        if not len(lay.edges):
            return 0.0
        P = self._edge_points(X1)
        d = P[lay.edges[:, 1]] - P[lay.edges[:, 0]]
        return float((np.hypot(d[:, 0], d[:, 1]) / lay.counts).max())

    def marker_layout(self, X=None, edges=None):
        """The immersed-boundary markers of the moving beads at X (default: where they
        are) along ``edges`` (pairs of rows of [X; the anchors]; default: the boundary
        edges now), or None where the beads are the markers (``marker_spacing`` 0)."""
        if self.marker_spacing <= 0.0:
            return None
        X = self.markers() if X is None else X
        now = edges is None   # (the current edges: the layout the diagnostics report)
        edges = self._cached("edges", self._edges) if now else edges
        last = self._layout
        P = self._edge_points(X)
        if last is not None and last.edges is edges and np.array_equal(
                surface.points_per_edge(P, edges, self.marker_spacing), last.counts):
            return last   # (E and W depend on the edges and their points only)
        lay = surface.layout(X, edges, self.marker_spacing, fixed=self._anchor_points())
        if now:
            self._layout = lay
        return lay

    def stiffness_changed(self):
        if self._stale_K:
            return True
        # a K_eff with which the last step's force needed a correction
        # (CoupledIntegrator.converge_forces) has drifted from the clot's state: rebuilt
        # once it is at least REBUILD_AGE steps old (a clot that deforms so fast that even
        # a fresh one needs corrections is not rebuilt on every step for nothing)
        if self.coupling == "implicit" and self._K_age >= REBUILD_AGE and self.history \
                and self.history[-1].get("force_corrections", 0) > 0:
            return True
        # lysis weakens bonds continuously: rebuild once one lost 5 % since the last build
        built = None if self._K_built is None else self._K_built[4]
        return built is not None and float(np.abs(self.law.scale - built).max()) > 0.05

    def stiffness(self, rebuild=True):
        """K_eff of the moving beads at the current state (rebuilt unless ``rebuild`` is
        False: then the last one built)."""
        if rebuild:
            net, law = self.net, self.law
            self.response.kmat = (law.stiffness if law.scale is None
                                  else law.stiffness * law.scale)
            mv = self.moving()
            self.response.update(net.X, net.alive, mv)
            self._K_built = (net.X.copy(), net.kind.copy(), net.alive.copy(), mv.copy(),
                             None if law.scale is None else law.scale.copy())
            self._stale_K, self._K_age = False, 0
        if self.surface_slip > 0:
            return self._slip_maps()[2]
        return self.response.K

    def surface_mobility(self):
        """(K_eff, beta) of a porous surface: the stiffness its maps were made from and
        the beads' slip mobilities (None for a sealed surface)."""
        if self.surface_slip <= 0:
            return None
        K, beta, _, _ = self._slip_maps()
        return K, beta

    def _slip_maps(self):
        """(K_eff, beta, K', A) of the porous surface for the current K_eff, made when
        K_eff is new (porous_surface.slip_maps)."""
        K = self.response.K
        if self._slip is None or self._slip[0] is not K:
            if self._bedges is None:
                self._relabel()
            beta = porous_surface.bead_mobility(self.surface_slip, self.net.bonds,
                                                self.net.L0, np.flatnonzero(self._bedges),
                                                self.moving())
            Ks, A = porous_surface.slip_maps(K, beta, self.dt)
            self._slip = (K, beta, Ks, A)
        return self._slip

    def begin_step(self, X):
        net, mv = self.net, self.moving()
        if self.coupling == "implicit":
            # the dashpots at rest (l = lprev); the lengths into the buffer that is not
            # self.lprev (which it becomes at the end of the step)
            if self._next_forces is not None:   # (made by the last step's snap test)
                F, lengths = self._next_forces
                self._next_forces = None
            else:
                F, lengths = self.law.spring_forces(net.X, out=(self._Fbuf, self._spare()))
            F = self.response.force(F, out=self._F0)
        else:   # the thesis: the full force, its dashpot from the last step's lengths
            lengths = net.lengths()
            F = self.law.forces(net.X, self.lprev)[mv]
        self._F_random = None
        if self.brownian is not None:
            self._F_random = self.brownian.sample(len(mv))
            F = F + self._F_random
        if self.surface_slip > 0:
            # the porous surface: the sealed coupling with K' and A^T F0 (porous_surface)
            self._F0_sealed = np.array(F)
            F = porous_surface.explicit_force(self._slip_maps()[3], F)
        return StepRecord(X=X, F=F, lengths=lengths)

    def _spare(self):
        """The length buffer that does not hold lprev."""
        lb = self._lbuf
        return lb[0] if lb[0] is not self.lprev else lb[1]

    def move(self, rec, step):
        g, X1 = self.grid, self._X1
        if self.surface_slip > 0:
            # the fluid's velocity at the beads plus their slip (porous_surface)
            _, beta, _, A = self._slip_maps()
            rec.U = porous_surface.bead_velocity(A, beta, rec.U, self._F0_sealed)
        # X1 = X0 + dt U into X1 and net.X[moving], unless a bead left the channel (with
        # one cell to spare) or is not finite.  A bead that reaches a wall stays on it
        # (the wall stops its wall-normal motion): a bead moves with the velocity its
        # edges' markers average, which need not vanish at the wall itself, so a bead
        # pressed against the wall would otherwise go through it (model.md, 'Wall
        # contact').
        k = _clot_step.move_boundary(self.net.X, self.moving(), rec.X,
                                     np.ascontiguousarray(rec.U), self.dt, X1,
                                     -g.hx, g.lx + g.hx, -g.hy, g.ly + g.hy, 0.0, g.ly)
        if k >= 0:
            raise SimulationError(
                f"step {step}: boundary bead {self.moving()[k]} left the channel, at "
                f"({X1[k, 0]:.4g}, {X1[k, 1]:.4g}); the clot has blown up" + self._hint())
        rec.X1 = X1

    def relax(self, rec, step, t):
        eq = self.equilibrium
        ldlt = eq.ldlt
        eq.solve(rec.lengths, step=step, topology=self._topo_version)
        if eq.ldlt and not ldlt:
            # (CHOLMOD prints its own "not positive definite" warning: say what follows)
            log.info(f"clot_petsc: step {step}: the interior's Jacobian is not positive "
                     "definite (compressed bonds): MUMPS LDL^T replaces CHOLMOD's Cholesky "
                     "for the rest of the run")
        if eq.snap_through is not None:
            # no static equilibrium: the interior took one overdamped step (equilibrium.py)
            self.records.event(step, t, "snap_through", drag=eq.snap_through)
        self.lprev = rec.lengths

    def force_defect(self, rec):
        """The boundary beads' force at the end of the step, with the interior in its
        equilibrium there (the force a massless clot exerts on the fluid: minus the
        anchors' adhesion, summed), minus the linearised force the fluid received; None
        where their sums agree within ``balance_tol`` (the force balance the diagnostics
        report).

        The implicit coupling linearises the force about the bond directions of the
        last K_eff; a soft clot deforming fast leaves a defect of a few % a step, which
        the integrator's chord iteration removes.  The explicit coupling has none.

        A porous surface slips its beads under the force they exert, U = W + B F, which
        its coupling folds in as F0' = A^T F0 and K' (porous_surface).  A defect e of
        that force is a part of it the fold did not know: the beads' next move slips
        under F0 + e, and the fluid receives A^T e (the fold of it), so that the force
        the fluid receives and the one the beads exert stay the same force.
        """
        if self.coupling != "implicit" or self.balance_tol <= 0:
            return None
        F = self.law.forces(self.net.X, self.lprev)[self.moving()]
        if self._F_random is not None:
            F = F + self._F_random
        d = F - rec.F_applied
        # the summed defect: the momentum the fluid and the clot exchange (bead by bead,
        # a stiff clot's linearisation error lies near this tolerance on most steps,
        # where correcting it would add a correction to nearly every step: docs/model.md)
        if np.hypot(*d.sum(axis=0)) <= self.balance_tol * np.hypot(*F.sum(axis=0)):
            return None
        if self.surface_slip > 0:
            self._F0_sealed = self._F0_sealed + d
            return porous_surface.explicit_force(self._slip_maps()[3], d)
        return d

    def update_topology(self, step, t):
        """Snap, re-detect the boundary, label fragments, drop exited emboli."""
        net = self.net
        self._next_forces = None
        if self.coupling == "implicit" and self.lysis is None:
            # the next step's spring forces and lengths at these positions, from the
            # snap test's pass over the bonds; they stay valid while nothing but the
            # model's own step touches the network (an embolus leaving or a restart
            # drops them)
            out = (self._Fbuf, self._spare())
            snapped, complete = self.law.snap(forces_out=out)
            if complete:
                self._next_forces = out
        else:   # (lysis changes the bonds after the snap test; the explicit coupling's
            #      force has its dashpot)
            snapped = self.law.snap()
        if snapped.size:
            self.records.event(step, t, "snap", bonds=snapped.tolist())
        if self.lysis is not None:
            lysed = self.lysis.step(self.dt)
            if lysed.size:
                self.records.event(step, t, "lysed", bonds=lysed.tolist())
                snapped = np.union1d(snapped, lysed)   # both remove bonds for good
        # (kinds before update_kinds: an anchor stays an anchor)
        ends = net.kind[net.bonds[snapped]] == ANCHOR
        self._snapped_anchor = np.asarray(snapped[ends.any(axis=1)], dtype=np.int64)
        if snapped.size:
            self._stale_K = True
            topology.update_kinds(net)
        if snapped.size or self._frags is None:
            self._relabel()
        if snapped.size:
            self.records.new_fragments(step, t, self._frags, self.active)
        self._drop_exited(step, t)

    def _relabel(self):
        """Labels, anchoring and the boundary edges: they change only when bonds snap."""
        net = self.net
        self._frags = topology.fragments(net, bead_area=self.bead_area,
                                         min_area=self.embolus_min_area)
        self._topo_version += 1
        self._bedges = topology.boundary_edges(net)
        self._tri_alive = topology.surviving_triangles(net)

    def _drop_exited(self, step, t):
        """Free pieces (emboli, debris) whose beads reach the last cells before the
        outflow leave the model."""
        frags = self._frags
        if not frags.any_free:   # the labelling has no free piece (the whole clot held)
            return
        # one pass over the active beads of free pieces: those with a bead past exit_x
        sel = np.flatnonzero(self.active & frags.free[frags.labels])
        if not sel.size:
            return
        past = np.unique(frags.labels[sel[self.net.X[sel, 0] > self.exit_x]])
        for f in past:
            beads = np.flatnonzero((frags.labels == f) & self.active)
            if beads.size:
                self.active[beads] = False
                touching = np.isin(self.net.bonds, beads).any(axis=1)
                self.net.alive[touching] = False
                self._next_forces = None   # (their bonds' forces were in them)
                self._stale_K = True
                self.records.exited(step, t, int(beads.size), float(frags.size[f]),
                                    embolus=bool(frags.embolus[f]))
                self._topo_version += 1
                self._frags = None
        if self._frags is None:
            self._relabel()

    def _record_sets(self):
        """What the diagnostics need that changes only with the topology (made when the
        fragment labels are new or an embolus left), so that the per-step record is a
        few array passes."""
        net, frags = self.net, self._frags
        present = np.bincount(frags.labels[self.active], minlength=frags.n) > 0
        # areas move with the beads: the surviving triangles of anchored fragments
        tri = np.flatnonzero(self._tri_alive)
        tri = tri[frags.anchored[frags.labels[net.triangles[tri, 0]]]]
        anchor = (net.kind == ANCHOR).view(np.uint8)
        alive = np.flatnonzero(net.alive)
        ends = anchor[net.bonds[alive]]
        return dict(
            fragments=int(np.count_nonzero(present)),
            emboli=int(np.count_nonzero(present & frags.embolus)),
            debris=int(np.count_nonzero(present & frags.debris)),
            is_anchor=np.ascontiguousarray(anchor),
            anchor_bonds=alive[(ends[:, 0] | ends[:, 1]) > 0],
            triangles=np.ascontiguousarray(net.triangles[tri], dtype=np.int64),
            stretch_bonds=alive,
            edges=np.flatnonzero(self._bedges))

    def record(self, rec, step, t):
        self._K_age += 1
        net, g, law = self.net, self.grid, self.law
        c = self._cached("record", self._record_sets)
        # the adhesion over the step: with the anchors' bonds that snapped at its end
        held = (c["anchor_bonds"] if not self._snapped_anchor.size else
                np.concatenate([c["anchor_bonds"], self._snapped_anchor]))
        stretch, edge, ax, ay, speed, fx, fy = _bonds.network_diagnostics(
            net.X, net.bonds, net.L0, self.lprev, c["stretch_bonds"], held,
            c["is_anchor"], c["edges"], law.kappa, law.eta, law.dt, law.tension_only,
            law.scale, rec.X, rec.X1, np.ascontiguousarray(rec.F_applied))
        area = _bonds.triangle_area_sum(net.X, c["triangles"])
        eq = self.equilibrium
        self.records.history.append(dict(
            step=int(step), t=float(t), t_phys=float(self.scales.physical_time(t)),
            mean_boundary_speed=speed,
            bonds_alive=int(c["stretch_bonds"].size),
            fragments=c["fragments"],
            emboli=c["emboli"],
            emboli_exited=int(self.records.emboli_exited),
            debris=c["debris"],
            debris_exited=int(self.records.debris_exited),
            max_stretch=stretch,
            force_x=fx, force_y=fy,
            adhesion_x=ax, adhesion_y=ay,
            # the same in N per metre of depth: a 2-D force per depth times rho U^2 L
            adhesion_x_N_per_m=ax * self.scales.rho * self.scales.U ** 2 * self.scales.L,
            adhesion_y_N_per_m=ay * self.scales.rho * self.scales.U ** 2 * self.scales.L,
            area=area,
            spacing_ratio=(edge if self._layout is None else self._marker_gap(rec.X1))
            / min(g.hx, g.hy),
            beads_on_wall=int(np.count_nonzero((rec.X1[:, 1] <= 0.0)
                                               | (rec.X1[:, 1] >= g.ly))),
            snes_iterations=int(eq.iterations),
            snes_residual=float(eq.residual_norm),
            snes_tolerance=float(eq.tolerance),
            **(rec.solve or {}),
            **self._stress_columns(area),
        ))

    def _stress_columns(self, area):
        """The clot's stress (Pa) and largest bond strain this step (:mod:`.stress`)."""
        sets = self._cached("stress", lambda: stress.anchored_sets(
            self.net, self._frags, self._tri_alive))
        _, tension = self.law.forces(None, self.lprev, return_tension=True)
        return stress.columns(self.net, tension, sets, area,
                              self.scales.rho * self.scales.U ** 2)

    # ---------------------------------------------------------------- checkpoints
    def state(self):
        """The evolving state, and where the lagged K_eff was built (so that a restart
        rebuilds it identically and continues bit for bit)."""
        n = self.net
        st = {"X": n.X, "kind": n.kind, "alive": n.alive, "active": self.active,
              "lprev": self.lprev, **self.records.state()}
        st.update({f"eq_{k}": v for k, v in self.equilibrium.state().items()})
        if self.brownian is not None:
            st["rng"] = self.brownian.state()
        if self.lysis is not None:
            st["scale"] = self.law.scale
        if self._K_built is not None and self.coupling == "implicit":
            Xk, kk, ak, mk, sk = self._K_built
            # (K_stale: a snap in the last step asked for a new K_eff at the next one)
            st.update(K_X=Xk, K_kind=kk, K_alive=ak, K_moving=mk, K_age=self._K_age,
                      K_stale=self._stale_K)
            if sk is not None:
                st["scale_built"] = sk
        return st

    def set_state(self, st):
        n = self.net
        self._cache, self._next_forces = {}, None   # (of the topology before)
        self._moving = (None, None)
        self._topo_version += 1
        n.X[...] = st["X"]
        n.kind[...] = st["kind"]
        n.alive[...] = st["alive"].astype(bool)
        self.active[...] = st["active"].astype(bool)
        self.lprev = np.array(st["lprev"])
        self._lbuf = [np.empty_like(self.lprev), self.lprev]
        self.records.set_state(st)
        if "scale" in st:
            self.law.scale[...] = st["scale"]
        self.equilibrium.set_state({k[3:]: v for k, v in st.items() if k.startswith("eq_")})
        if "rng" in st:
            self.brownian.set_state(st["rng"])
        self._frags, self._stale_K = None, True
        self._relabel()
        if "K_X" in st:
            # K_eff as it was built, at the positions, flags and lysis factors of then
            sk = np.array(st["scale_built"]) if "scale_built" in st else None
            self.response.kmat = self.law.stiffness if sk is None else self.law.stiffness * sk
            cur = (n.X.copy(), n.kind.copy(), n.alive.copy())
            n.X[...], n.kind[...], n.alive[...] = st["K_X"], st["K_kind"], st["K_alive"]
            mk = np.array(st["K_moving"], dtype=np.int64)
            self.response.update(n.X, n.alive, mk)
            self._K_built = (n.X.copy(), n.kind.copy(), n.alive.copy(), mk, sk)
            n.X[...], n.kind[...], n.alive[...] = cur
            self._stale_K = bool(st.get("K_stale", False))
            self._K_age = int(st.get("K_age", 0))

    # ---------------------------------------------------------------- reports
    def progress_text(self):
        h = self.history[-1] if self.history else None
        if h is None:
            return ""
        return (f"  t_phys {h['t_phys']:.4f} s  bonds {h['bonds_alive']}  "
                f"emboli {h['emboli'] + h['emboli_exited']}  "
                f"debris {h['debris'] + h['debris_exited']}")

    def stop_reason(self, emboli=0):
        """Why the run should end: ``emboli`` (clot.stop_at_emboli; 0 = never) emboli
        formed (detachment studies need only the first ones); debris does not count."""
        if emboli and len(self.records.emboli()) >= emboli:
            return f"{emboli} emboli formed (clot.stop_at_emboli)"
        return None

    def foot_cells(self):
        """The rest length of the clot's shortest foot bond as built (a boundary bead's
        bond to its wall anchor) in grid cells; inf for a clot without one.

        The first bond to snap is a foot bond, stretched by the flow within its own
        length of the wall at the clot's corner: its stretch converges under grid
        refinement only where this is several cells (FOOT_CELLS_MIN;
        docs/benchmarks/foot_resolution.md), however well the grid resolves the clot.
        """
        return self._foot_length / min(self.grid.hx, self.grid.hy)

    def resolution_notes(self):
        """What the grid does not resolve of this clot, for the run's log (a list of
        str): a foot bond narrower than ``FOOT_CELLS_MIN`` cells.  Not a warning: the
        run is sound, only its first snap is not converged in the grid."""
        cells = self.foot_cells()
        if cells >= FOOT_CELLS_MIN:
            return []
        need = math.ceil(self.grid.ny * FOOT_CELLS_MIN / cells)
        return [f"the clot's shortest foot bond (to the wall) spans {cells:.2f} grid cells: "
                f"its first snap is not converged in the grid below about "
                f"{FOOT_CELLS_MIN:g} (domain.ny >= {need}, or a coarser network: "
                "clot.n_boundary)"]

    def pending_warnings(self):
        if self._warned_spacing or not self.history:
            return []
        ratio = self.history[-1]["spacing_ratio"]
        if ratio <= 1.0:
            return []
        self._warned_spacing = True
        what = "boundary beads" if self._layout is None else "markers"
        return [f"{what} are {ratio:.2f} grid cells apart somewhere; fluid leaks "
                "through a boundary sparser than 1 cell"]

    def summary(self):
        """What happened to the clot: first snap, first embolus and first debris, the
        emboli (each one's beads and size) and the debris (count, total size, times), in
        both units."""
        h = self.history[-1] if self.history else {}
        emb, deb = self.records.emboli(), self.records.debris()
        foot = self.foot_cells()
        mm2 = (self.scales.L * 1e3) ** 2   # an area in mm^2 per unit of L^2
        return dict(self.records.first(), bonds_initial=int(self.net.n_bonds),
                    bonds_alive=h.get("bonds_alive", int(self.net.n_bonds)),
                    embolus_min_area=self.embolus_min_area,
                    embolus_min_area_mm2=self.embolus_min_area * mm2,
                    emboli_formed=len(emb), emboli_exited=self.emboli_exited,
                    emboli_beads=[e["beads"] for e in emb],
                    emboli_area=[e["area"] for e in emb],
                    emboli_area_mm2=[e["area"] * mm2 for e in emb],
                    debris_formed=len(deb), debris_exited=self.debris_exited,
                    debris_beads=sum(e["beads"] for e in deb),
                    debris_area=sum(e["area"] for e in deb),
                    debris_area_mm2=sum(e["area"] for e in deb) * mm2,
                    debris_t_phys_s=[e["t_phys"] for e in deb],
                    max_stretch=max((r["max_stretch"] for r in self.history), default=1.0),
                    coupling=self.coupling, kappa_star=self.law.kappa, eta_star=self.law.eta,
                    time_scale_s=self.scales.T,
                    foot_cells=None if math.isinf(foot) else foot,
                    **stress.summary(self.history))

    def fields(self, history=False):
        """The network's state; with ``history`` also the diagnostics of every step so
        far (the time series is in diagnostics.csv as the run goes: a copy in every
        fields file would make a long run's output grow with the square of its steps)."""
        n = self.net
        return {"beads": n.X, "bead_kind": n.kind, "bead_active": self.active,
                "bead_area": self.bead_area,
                "bonds": n.bonds, "bond_alive": n.alive, "bond_rest_length": n.L0,
                **self.records.arrays(history)}

    def flush_records(self, out):
        self.records.flush(out)

    def restore_records(self, folder):
        self.records.restore(folder)

    def write_records(self, out):
        self.records.write(out)

