"""The clot in the flow: one time step of the bead network coupled to the fluid.

Per step (MODEL.md sections 3 and 8):

1. ``force`` (before the viscous solve): interpolate u^n at the boundary beads; spread
   the explicit force -- for the default ``implicit`` coupling the linearised end-of-step
   force's known part F0 (spring forces, with the interior's response condensed in), for
   the thesis's ``explicit`` coupling the full Kelvin--Voigt force of the current state;
2. ``after_projection`` (implicit coupling only): apply the stiffness part -dt K_eff U
   to the projected velocity by the marker-space solve of clot_petsc.ib.implicit;
3. ``finish``: move the boundary beads -- implicit coupling: with the end-of-step
   velocity U = J u^{n+1} that its force used (backward Euler, so the bond rates the
   force assumed are the rates the bonds get); explicit coupling: the thesis's modified
   Euler with u^n and u^{n+1} -- bring the interior to equilibrium with SNES, snap over-stretched bonds
   (the same pass over the bonds makes the next step's spring forces and lengths at
   these positions), re-detect the boundary, label fragments, drop emboli that reach the
   outflow, record events and diagnostics.

The network is replicated on every rank and every rank does the same marker arithmetic,
so the clot evolves identically everywhere; only the grid work is distributed.
"""
from __future__ import annotations

import logging

import numpy as np

from .. import _bonds, _clot_step
from ..errors import SimulationError
from ..ib.implicit import ImplicitForce
from ..ib.transfer import Transfer
from ..timing import phases
from . import topology
from .bonds import BondLaw
from .equilibrium import Equilibrium
from .network import ANCHOR, BOUNDARY
from .stiffness import BoundaryResponse

COUPLINGS = ("implicit", "explicit")
log = logging.getLogger("clot_petsc")


class ClotModel:
    """A Kelvin--Voigt bead network attached to the wall, moving with the fluid.

    Parameters
    ----------
    network : Network
    grid : MACGrid
    kappa, eta : float
        Dimensionless spring and dashpot coefficients (kappa*, eta*).
    dt : float
    scales : clot_petsc.units.Scales
        For physical time in events and diagnostics.
    coupling : {'implicit', 'explicit'}
    kernel, interpolation : str
        Delta kernel and marker interpolation ('delta' or 'bilinear').
    tension_only : bool
    snap_ratio : float
    """

    def __init__(self, network, grid, kappa, eta, dt, scales, coupling="implicit",
                 kernel="peskin4", interpolation="delta", tension_only=False, snap_ratio=3.0,
                 jacobian_lag=1):
        if coupling not in COUPLINGS:
            raise ValueError(f"clot.coupling must be one of {COUPLINGS}")
        self.net, self.grid, self.dt, self.scales = network, grid, float(dt), scales
        self.coupling = coupling
        self.law = BondLaw(network, kappa, eta, dt, tension_only=tension_only,
                           snap_ratio=snap_ratio)
        self.equilibrium = Equilibrium(self.law, lag=jacobian_lag)
        self.transfer = Transfer(grid, kernel=kernel, interpolation=interpolation)
        self.implicit = ImplicitForce(grid, kernel) if coupling == "implicit" else None
        self.response = BoundaryResponse(network, kappa + eta / dt)
        self.lysis = None  # optional bond degradation (clot_petsc.clot.lysis)
        self.brownian = None  # optional random forces (clot_petsc.clot.brownian)
        self._scale_built = None
        self._topology_changed = True
        self.active = np.ones(network.n_beads, dtype=bool)   # False once an embolus left
        self.lprev = network.lengths()                         # bond lengths at step n-1
        # per-step work arrays: the moving beads' positions at the start and end of the
        # step and their explicit force, the spring forces, two length buffers (this
        # step's and self.lprev)
        self._X0 = self._X1 = self._F0 = None
        self._Fbuf = np.empty((network.n_beads, 2))
        self._lbuf = [np.empty(network.n_bonds), self.lprev]
        #: (F, l) at the current positions for the next step, made by the snap test
        #: (_topology), or None
        self._next_forces = None
        self.events = []
        self.history = []
        self.emboli_exited = 0
        #: fragment label of every bead at the last labelling (to tell new pieces)
        self._labels_prev = topology.fragments(network).labels
        self._frags = None
        self._topo_version = 0   # counts rebuilds of the labels (keys the caches below)
        self._moving_key = self._rec_key = None  # topology keys of moving() and the record
        #: wall seconds per phase of the marker work (also PETSc log stages): 'clot
        #: forces' (the step's explicit force; the marker-space maps' rebuilds), 'clot
        #: spread', 'clot implicit' (the marker-space solve with its interpolations;
        #: its projection is the 'ib projection' phase inside it), 'clot equilibrium'
        #: (the marker motion: the boundary beads' move and the interior equilibrium),
        #: 'clot topology' (snapping, re-detection, labels, emboli), 'clot diagnostics'
        self.timers = {}
        self._ph = phases(self.timers, "clot forces", "clot spread", "clot implicit",
                          "clot equilibrium", "clot topology", "clot diagnostics")

    # ---------------------------------------------------------------- checkpoints
    def state(self):
        """The evolving state, and where the lagged K_eff and N were built (so that a
        restart rebuilds them identically and continues bit for bit)."""
        n = self.net
        st = {"X": n.X, "kind": n.kind, "alive": n.alive, "active": self.active,
              "lprev": self.lprev, "events": self.events, "history": self.history,
              "emboli_exited": self.emboli_exited, "labels_prev": self._labels_prev}
        st.update({f"eq_{k}": v for k, v in self.equilibrium.state().items()})
        if self.brownian is not None:
            st["rng"] = self.brownian.state()
        if self.lysis is not None:
            st["scale"] = self.law.scale
            if self._scale_built is not None:
                st["scale_built"] = self._scale_built
        if self.implicit is not None and self.implicit._N_at is not None:
            Xk, kk, ak, mk = self._K_built
            st.update(K_X=Xk, K_kind=kk, K_alive=ak, K_moving=mk, N_at=self.implicit._N_at)
        return st

    def set_state(self, st, stepper):
        n = self.net
        self._moving_key = self._rec_key = None   # caches of the topology before
        self._next_forces = None
        self._topo_version += 1   # (a new topology for every cache keyed on it)
        n.X[...] = st["X"]
        n.kind[...] = st["kind"]
        n.alive[...] = st["alive"].astype(bool)
        self.active[...] = st["active"].astype(bool)
        self.lprev = np.array(st["lprev"])
        self._lbuf = [np.empty_like(self.lprev), self.lprev]
        self.events, self.history = list(st["events"]), list(st["history"])
        self.emboli_exited = int(st["emboli_exited"])
        self._labels_prev = np.array(st["labels_prev"], dtype=np.int64)
        if "scale" in st:
            self.law.scale[...] = st["scale"]
        self.equilibrium.set_state({k[3:]: v for k, v in st.items() if k.startswith("eq_")})
        if "rng" in st:
            self.brownian.set_state(st["rng"])
        if "N_at" in st:
            base = self.law.kappa + self.law.eta / self.dt
            if "scale_built" in st:
                self._scale_built = np.array(st["scale_built"])
                self.response.kmat = base * self._scale_built
            cur = (n.X.copy(), n.kind.copy(), n.alive.copy())
            n.X[...], n.kind[...], n.alive[...] = st["K_X"], st["K_kind"], st["K_alive"]
            mk = np.array(st["K_moving"], dtype=np.int64)
            self.response.update(n.X, n.alive, mk)
            self._K_built = (n.X.copy(), n.kind.copy(), n.alive.copy(), mk)
            n.X[...], n.kind[...], n.alive[...] = cur
            self.implicit.prepare(np.array(st["N_at"]), self.response.K, self.dt, stepper)
            self._topology_changed = False

    # ---------------------------------------------------------------- helpers
    def _topo_key(self):
        """Changes whenever the fragments are relabelled (a snap) or an embolus leaves:
        the key of everything cached per topology."""
        return (self._topo_version, self.emboli_exited)

    def moving(self):
        """Indices of the beads that move with the fluid and spread force."""
        key = self._topo_key()
        if self._moving_key != key:   # kinds change only with the topology
            self._moving = np.flatnonzero((self.net.kind == BOUNDARY) & self.active)
            self._moving_key = key
        return self._moving

    def _lysis_drift(self):
        """Rebuild the condensed stiffness once lysis has weakened a bond by 5 %."""
        if self.lysis is None or self._scale_built is None:
            return False
        return float(np.abs(self.law.scale - self._scale_built).max()) > 0.05

    def _interp(self, stepper, X):
        UL, VL = stepper.local_velocity()
        try:
            return self.transfer.interpolate(UL, VL, X)
        except ValueError as exc:  # a marker beyond the grid: the clot has blown up
            raise SimulationError(f"step {stepper.step_count}: {exc}; the clot has blown up"
                                  + self._hint()) from None

    def _hint(self):
        return (" (the explicit coupling is unstable for this eta*, dt and grid: use "
                "clot.coupling = 'implicit')" if self.coupling == "explicit" else "")

    # ---------------------------------------------------------------- the step
    def force(self, stepper):
        """Prepare this step; return the body-force callback for :meth:`Stepper.step`."""
        with self._ph["clot forces"]:
            return self._force(stepper)

    def _force(self, stepper):
        net, dt = self.net, self.dt
        self._mv = mv = self.moving()
        if self._X0 is None or len(self._X0) != len(mv):
            self._X0, self._X1, self._F0 = (np.empty((len(mv), 2)) for _ in range(3))
        # X0 = X[mv], and how far the markers are from where the implicit maps were built
        ref = None if self.implicit is None else self.implicit.built_at
        moved = _clot_step.gather_rows(
            net.X, mv, self._X0, ref if ref is not None and ref.shape == self._X0.shape
            else None)
        if self.coupling == "explicit":
            self._U0 = self._interp(stepper, self._X0)
        if self.coupling == "implicit":
            # the dashpots at rest (l = lprev); the lengths into the buffer that is not
            # self.lprev (which it becomes at the end of the step)
            if self._next_forces is not None:   # (made by the last step's snap test)
                F, l_now = self._next_forces
                self._next_forces = None
            else:
                lb = self._lbuf
                F, l_now = self.law.spring_forces(
                    net.X, out=(self._Fbuf, lb[0] if lb[0] is not self.lprev else lb[1]))
            if (self._topology_changed or self.implicit.stale(self._X0, moved=moved)
                    or self._lysis_drift()):
                base = self.law.kappa + self.law.eta / dt
                self.response.kmat = base if self.law.scale is None else base * self.law.scale
                self._scale_built = None if self.law.scale is None else self.law.scale.copy()
                self.response.update(net.X, net.alive, mv)
                self._K_built = (net.X.copy(), net.kind.copy(), net.alive.copy(), mv.copy())
                self._topology_changed = False
                # (only here: between rebuilds K and the markers' J, N stay as they are)
                self.implicit.prepare(self._X0, self.response.K, dt, stepper)
            self._F_explicit = self.response.force(F, out=self._F0)
        else:
            l_now = net.lengths()
            F = self.law.forces(net.X, self.lprev)     # thesis: dashpot of the last step
            self._F_explicit = F[mv]
        if self.brownian is not None:
            self._F_explicit = self._F_explicit + self.brownian.sample(len(mv))
        self._F_applied = self._F_explicit
        self._l_now = l_now

        def fill(t, ru, rv, scale):   # called by the stepper (in its 'advection' phase)
            try:
                with self._ph["clot spread"]:
                    self.transfer.spread(self._X0, self._F_explicit, ru, rv, add=True,
                                         scale=scale)
            except ValueError as exc:
                raise SimulationError(f"step {stepper.step_count}: {exc}; the clot has blown "
                                      "up" + self._hint()) from None
        return fill

    def after_projection(self, stepper):
        """Implicit stiffness force on the projected velocity (implicit coupling)."""
        if self.implicit is None:
            return
        with self._ph["clot implicit"]:
            self._U_end = self.implicit.correct(stepper)
        self._F_applied = None   # (made for the diagnostics: _applied_force)

    def _applied_force(self):
        """The force the moving beads applied to the fluid in this step: the explicit
        one, minus the implicit coupling's stiffness part dt K U with the U the
        marker-space solve used (C = dt^2 K / (hx hy), so dt K U = C U hx hy / dt).
        Only the diagnostics need it."""
        if self._F_applied is None and not len(self._F_explicit):   # (no moving bead)
            self._F_applied = self._F_explicit
        if self._F_applied is None:
            g = self.grid
            self._F_applied = self._F_explicit - (g.hx * g.hy / self.dt) * \
                self.implicit.CU.reshape(-1, 2)
        return self._F_applied

    def finish(self, stepper):
        """Move the beads, re-equilibrate, snap, re-detect, label; record diagnostics."""
        net, dt, mv = self.net, self.dt, self._mv
        step = stepper.step_count
        g = self.grid
        X1 = self._X1
        ldlt = self.equilibrium.ldlt
        # (the phase of the marker motion too: the boundary's move, then the interior's)
        with self._ph["clot equilibrium"]:
            if self.coupling == "implicit":
                U = self._U_end
            else:
                Xt = self._X0 + dt * self._U0
                U = 0.5 * (self._U0 + self._interp(stepper, Xt))
            # X1 = X0 + dt U into X1 and net.X[mv], unless a bead left the channel (with
            # one cell to spare) or is not finite
            k = _clot_step.move_boundary(net.X, mv, self._X0, np.ascontiguousarray(U), dt,
                                         X1, -g.hx, g.lx + g.hx, -g.hy, g.ly + g.hy)
            if k >= 0:
                raise SimulationError(
                    f"step {step}: boundary bead {mv[k]} left the channel, at "
                    f"({X1[k, 0]:.4g}, {X1[k, 1]:.4g}); the clot has blown up" + self._hint())
            self.equilibrium.solve(self._l_now, step=step, topology=self._topo_key())
        if self.equilibrium.ldlt and not ldlt:
            # (CHOLMOD prints its own "not positive definite" warning: say what follows)
            log.info(f"clot_petsc: step {step}: the interior's Jacobian is not positive "
                     "definite (compressed bonds): MUMPS LDL^T replaces CHOLMOD's Cholesky "
                     "for the rest of the run")
        if self.equilibrium.snap_through is not None:
            # no static equilibrium: the interior took one overdamped step (equilibrium.py)
            self._event(step, stepper.t, "snap_through", drag=self.equilibrium.snap_through)
        self.lprev = self._l_now
        with self._ph["clot topology"]:
            frags = self._topology(stepper, step)
        with self._ph["clot diagnostics"]:   # (not in issue 3's list of the marker work)
            self._record(step, stepper.t, X1, frags)

    def _topology(self, stepper, step):
        """Snap, re-detect the boundary, label fragments, drop exited emboli; the
        fragments."""
        net = self.net
        self._next_forces = None
        if self.coupling == "implicit" and self.lysis is None:
            # the next step's spring forces and lengths at these positions, from the
            # snap test's pass over the bonds (into the length buffer that is not
            # self.lprev, as _force would); they stay valid while nothing but the model's
            # own step touches the network -- an embolus leaving or a restart drops them
            lb = self._lbuf
            out = (self._Fbuf, lb[0] if lb[0] is not self.lprev else lb[1])
            snapped, complete = self.law.snap(forces_out=out)
            if complete:
                self._next_forces = out
        else:   # (lysis changes the bonds after the snap test; the explicit coupling's
            #      force has its dashpot)
            snapped = self.law.snap()
        t = stepper.t
        if snapped.size:
            self._event(step, t, "snap", bonds=snapped.tolist())
        if self.lysis is not None:
            lysed = self.lysis.step(self.dt)
            if lysed.size:
                self._event(step, t, "lysed", bonds=lysed.tolist())
                snapped = np.union1d(snapped, lysed)   # both remove bonds for good
        if snapped.size:
            self._topology_changed = True
            topology.update_kinds(net)
        if snapped.size or self._frags is None:
            # labels, anchoring and the boundary edges change only when bonds snap
            self._frags = topology.fragments(net)
            self._topo_version += 1
            self._bedges = topology.boundary_edges(net)
            self._tri_alive = topology.surviving_triangles(net)
        frags = self._frags
        if snapped.size:
            self._log_new_fragments(step, t, frags)
        self._drop_exited(frags, step, t)
        return frags

    def _log_new_fragments(self, step, t, frags):
        """One 'fragment' event per piece that broke off in this step.

        Fragments only ever split, so every new fragment lies inside one fragment of the
        last labelling.  Of the pieces of one old fragment, the anchored one (or else the
        one with the most beads, the lowest label on a tie) carries it on; each other
        piece is new.  Beads of emboli that left the channel (inactive, bondless) are no
        pieces.  So the log lists each embolus once, when it forms.
        """
        prev = self._labels_prev
        self._labels_prev = frags.labels
        # the first active bead of each fragment (one pass) and the old fragment it was in
        act = np.flatnonzero(self.active)
        fr, first = np.unique(frags.labels[act], return_index=True)
        pieces = {}
        for f, b in zip(fr.tolist(), act[first].tolist()):
            pieces.setdefault(int(prev[b]), []).append(f)
        for old, fs in pieces.items():
            if len(fs) < 2:
                continue
            keep = max(fs, key=lambda f: (bool(frags.anchored[f]), int(frags.count[f]), -f))
            for f in fs:
                if f != keep:
                    self._event(step, t, "fragment", beads=int(frags.count[f]),
                                area=float(frags.area[f]),
                                centroid=frags.centroid[f].tolist(),
                                embolus=bool(frags.embolus[f]), broke_from=old)

    def _drop_exited(self, frags, step, t):
        """Emboli whose beads reach the last cells before the outflow leave the model."""
        if not frags.any_embolus:   # the labelling has no embolus (the whole clot held)
            return
        g = self.grid
        xmax = g.lx - (self.transfer.kernel.support + 1.0) * g.hx
        # one pass over the active beads of emboli: the fragments with a bead past xmax
        sel = np.flatnonzero(self.active & frags.embolus[frags.labels])
        if not sel.size:
            return
        past = np.unique(frags.labels[sel[self.net.X[sel, 0] > xmax]])
        for f in past:
            beads = np.flatnonzero((frags.labels == f) & self.active)
            if beads.size:
                self.active[beads] = False
                touching = np.isin(self.net.bonds, beads).any(axis=1)
                self.net.alive[touching] = False
                self._next_forces = None   # (their bonds' forces were in them)
                self.emboli_exited += 1
                self._topology_changed = True
                self._frags = None
                self._event(step, t, "embolus_exit", beads=int(beads.size),
                            area=float(frags.area[f]))

    def _event(self, step, t, kind, **data):
        self.events.append(dict(step=int(step), t=float(t),
                                t_phys=float(self.scales.physical_time(t)), event=kind, **data))

    def _record_cache(self, frags):
        """What the diagnostics need that changes only with the topology.

        Rebuilt when the fragment labels are new (a snap) or an embolus left; in between
        every step reuses it, so that the per-step record is a few array passes.
        """
        key = self._topo_key()
        if self._rec_key == key:
            return self._rec
        net = self.net
        present = np.bincount(frags.labels[self.active], minlength=frags.n) > 0
        # areas move with the beads: the surviving triangles of anchored fragments
        tri = np.flatnonzero(self._tri_alive)
        tri = tri[frags.anchored[frags.labels[net.triangles[tri, 0]]]]
        anchor = (net.kind == ANCHOR).view(np.uint8)
        alive = np.flatnonzero(net.alive)
        ends = anchor[net.bonds[alive]]
        self._rec = dict(
            fragments=int(np.count_nonzero(present)),
            emboli=int(np.count_nonzero(present & frags.embolus)),
            is_anchor=np.ascontiguousarray(anchor),
            anchor_bonds=alive[(ends[:, 0] | ends[:, 1]) > 0],
            triangles=np.ascontiguousarray(net.triangles[tri], dtype=np.int64),
            stretch_bonds=alive,
            edges=np.flatnonzero(self._bedges))
        self._rec_key = key
        return self._rec

    def _record(self, step, t, X1, frags):
        net, g, dt = self.net, self.grid, self.dt
        c = self._record_cache(frags)
        law = self.law
        stretch, edge, ax, ay, speed, fx, fy = _bonds.network_diagnostics(
            net.X, net.bonds, net.L0, self.lprev, c["stretch_bonds"], c["anchor_bonds"],
            c["is_anchor"], c["edges"], law.kappa, law.eta, law.dt, law.tension_only,
            law.scale, self._X0, X1, np.ascontiguousarray(self._applied_force()))
        area = _bonds.triangle_area_sum(net.X, c["triangles"])
        eq = self.equilibrium
        self.history.append(dict(
            step=int(step), t=float(t), t_phys=float(self.scales.physical_time(t)),
            mean_boundary_speed=speed,
            bonds_alive=int(c["stretch_bonds"].size),
            fragments=c["fragments"],
            emboli=c["emboli"],
            emboli_exited=int(self.emboli_exited),
            max_stretch=stretch,
            force_x=fx, force_y=fy,
            adhesion_x=ax, adhesion_y=ay,
            area=area,
            spacing_ratio=edge / min(g.hx, g.hy),
            snes_iterations=int(eq.iterations),
            snes_residual=float(eq.residual_norm),
            snes_tolerance=float(eq.tolerance),
        ))
