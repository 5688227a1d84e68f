"""The Kelvin-Voigt bond law applied to a network's bonds, and bond rupture.

Thin wrapper over the Cython kernels of ``clot_petsc._bonds`` (see its docstring for the
formulas).  Sign convention: the bracket T = kappa (l - L0) + eta (l - lprev) / dt is
positive in tension; the force on bead i of bond (i, j) is T (X_j - X_i) / l.

Rupture is irreversible: :meth:`BondLaw.snap` only ever clears ``network.alive``; nothing
in clot_petsc sets a flag back, so a snapped bond never re-forms.

Rupture over a length.  The thesis's rule snaps a bond when its own stretch l / L0 reaches
the ratio: a strength criterion at the scale of one bond.  Where the strain is singular
-- the corner where the clot's free surface meets the wall it is bonded to, a crack's
tip -- the stretch of the bond at the singularity grows as the network is refined, so
the first snap moves with the network's resolution (lattice models of fracture are known
to).  With a snap length ell > 0 the test reads instead the stretch averaged over the
alive bonds whose rest midpoints lie within ell of the bond's (weights L0 (1 - r^2 /
ell^2)^2: each bond counts by its length, the nearer more), the integral-type nonlocal
regularisation of damage models (Pijaudier-Cabot and Bazant 1987, J. Eng. Mech.
113:1512): a singular stretch field has a finite mean over a disc of radius ell, so the
test converges as the network is refined at a fixed ell.  A bond whose neighbours have
all snapped is averaged with itself alone and snaps at the ratio again.

Rupture at a fracture energy.  A crack runs when the elastic energy released per unit
length of new crack reaches the material's fracture energy G (Griffith); in a lattice a
crack of unit length cuts about 1 / L0 bonds, each holding kappa (lambda_c - 1)^2 L0^2 / 2
at its snap (the bracket kappa (l - L0) makes the lattice's modulus independent of its
spacing), so G = kappa (lambda_c - 1)^2 L0 / 2 up to the lattice's geometry.  A fixed
snap ratio therefore makes finer networks weaker (G ~ L0); with a reference length
l_G > 0 each bond snaps instead at

    lambda_c = 1 + (snap_ratio - 1) sqrt(l_G / L0),

the snap ratio of a bond of rest length l_G, and the same G for every bead spacing.  At a
crack's tip, where the strain grows like r^(-1/2), the bond at the tip is stretched by
(lambda - 1) ~ L0^(-1/2) at a given load: the two scalings cancel, so the load at which
the tip bond snaps no longer depends on the network's resolution (the lattice models'
energy regularisation; e.g. Jirasek and Bazant 1995, J. Eng. Mech. 121:1016).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import _bonds
from ..errors import SceneError

#: what :meth:`BondLaw.snap` returns when nothing snapped (nearly every step): one
#: read-only empty array instead of a new one each time
_NONE = np.empty(0, dtype=np.int64)
_NONE.flags.writeable = False


class BondLaw:
    """Kelvin-Voigt bonds of one network (dimensionless parameters).

    Parameters
    ----------
    network : Network
        The network whose bonds (``bonds``, ``L0``, ``alive``) this law acts on.
    kappa : float
        Spring constant kappa* (>= 0).
    eta : float
        Viscous coefficient eta* (>= 0).
    dt : float
        Time step of the rate term (l - lprev) / dt (> 0).
    tension_only : bool
        If true, a bond whose bracket T is negative exerts no force at all (the whole
        bracket, spring and dashpot, is clipped at 0); default: the law both ways.
    snap_ratio : float
        A bond snaps for good when l / L0 >= snap_ratio (> 1).
    snap_length : float
        0: the stretch of the bond itself is tested; > 0: the stretch averaged over the
        alive bonds within this distance (module docstring), their rest midpoints those
        of the network as given (its rest state).
    snap_reference : float
        0: every bond snaps at ``snap_ratio``; > 0: a bond of rest length L0 snaps at
        1 + (snap_ratio - 1) sqrt(snap_reference / L0), the same fracture energy for any
        bead spacing (module docstring).
    """

    def __init__(self, network, kappa, eta, dt, *, tension_only=False, snap_ratio=3.0,
                 snap_length=0.0, snap_reference=0.0):
        for name, value, low in (("kappa", kappa, 0.0), ("eta", eta, 0.0)):
            if not (math.isfinite(value) and value >= low):
                raise SceneError(f"bonds: {name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise SceneError(f"bonds: dt must be positive, got {dt!r}")
        if not (math.isfinite(snap_ratio) and snap_ratio > 1):
            raise SceneError(f"bonds: snap_ratio must be > 1, got {snap_ratio!r}")
        if not (math.isfinite(snap_length) and snap_length >= 0):
            raise SceneError(f"bonds: snap_length must be >= 0, got {snap_length!r}")
        if not (math.isfinite(snap_reference) and snap_reference >= 0):
            raise SceneError(f"bonds: snap_reference must be >= 0, got {snap_reference!r}")
        self.network = network
        self.kappa = float(kappa)
        self.eta = float(eta)
        self.dt = float(dt)
        self.tension_only = bool(tension_only)
        self.snap_ratio = float(snap_ratio)
        self.snap_length = float(snap_length)
        self.snap_reference = float(snap_reference)
        #: each bond's snap ratio where it depends on the rest length (None: snap_ratio)
        self._ratios = None if self.snap_reference == 0 else \
            1.0 + (self.snap_ratio - 1.0) * np.sqrt(self.snap_reference / network.L0)
        #: the averaging weights of the snap test over ell (None: each bond alone)
        self._mean = None if self.snap_length == 0 else averaging_weights(network,
                                                                        self.snap_length)
        #: per-bond factor on kappa and eta (1 = intact); lysis lowers it; None = all 1
        self.scale = None
        self._snapped = None   # snap()'s work array
        self._alive_view = self._alive_of = None   # (_alive_u8)

    def _alive_u8(self):
        """The network's alive flags as uint8 (a view, for the kernels; made once per
        flags array: the network changes it in place)."""
        alive = self.network.alive
        if self._alive_of is not alive:
            self._alive_view, self._alive_of = alive.view(np.uint8), alive
        return self._alive_view

    def __repr__(self):
        return (f"BondLaw(kappa={self.kappa:g}, eta={self.eta:g}, dt={self.dt:g}, "
                f"tension_only={self.tension_only}, snap_ratio={self.snap_ratio:g})")

    @property
    def snap_ratios(self):
        """The stretch at which each bond snaps (m,) (the tested stretch: its own, or its
        mean over ``snap_length``)."""
        if self._ratios is None:
            return np.full(self.network.n_bonds, self.snap_ratio)
        return self._ratios

    @property
    def stiffness(self):
        """dT/dl = kappa + eta / dt: the stiffness of a bond along itself within a step."""
        return self.kappa + self.eta / self.dt

    def _X(self, X):
        X = self.network.X if X is None else X
        return np.ascontiguousarray(X, dtype=np.float64)

    def _lprev(self, lprev):
        lprev = np.ascontiguousarray(lprev, dtype=np.float64)
        if lprev.shape != (self.network.n_bonds,):
            raise ValueError(f"bonds: lprev must have shape ({self.network.n_bonds},), "
                             f"got {lprev.shape}")
        return lprev

    def lengths(self, X=None):
        """Length (m,) of every bond at ``X`` (default: the network's positions)."""
        out = np.empty(self.network.n_bonds)
        _bonds.bond_lengths(self._X(X), self.network.bonds, out)
        return out

    def stretch(self, X=None):
        """l / L0 (m,) of every bond, alive or not."""
        out = np.empty(self.network.n_bonds)
        _bonds.bond_stretch(self._X(X), self.network.bonds, self.network.L0, out)
        return out

    def forces(self, X, lprev, return_tension=False):
        """Net bond force on every bead.

        Parameters
        ----------
        X : (n, 2) float or None
            Positions (None: the network's).
        lprev : (m,) float
            Bond lengths at the previous time step (for the dashpot).
        return_tension : bool
            Also return the bracket T (m,) of each bond (0 for dead or clipped bonds).

        Returns
        -------
        F : (n, 2) float
            F[i] = sum over alive bonds (i, j) of T (X_j - X_i) / l.
        T : (m,) float, only with ``return_tension``
        """
        X = self._X(X)
        net = self.network
        F = np.zeros_like(X)
        T = np.empty(net.n_bonds)
        _bonds.bond_forces(X, net.bonds, net.L0, self._lprev(lprev), self._alive_u8(),
                           self.kappa, self.eta, self.dt, self.tension_only, F, T, self.scale)
        return (F, T) if return_tension else F

    def spring_forces(self, X=None, out=None):
        """(F, l): the net force with every dashpot at rest, and all bond lengths.

        Equal, bit for bit, to ``(forces(X, l), lengths(X))`` -- the known part of the
        implicit coupling's end-of-step force -- in one pass over the bonds.  ``out``:
        arrays (n, 2) and (m,) to write F and l into (the per-step caller's buffers).
        """
        X = self._X(X)
        net = self.network
        F, lengths = (np.empty_like(X), np.empty(net.n_bonds)) if out is None else out
        _bonds.spring_forces(X, net.bonds, net.L0, self._alive_u8(), self.kappa,
                             self.tension_only, F, lengths, self.scale)
        return F, lengths

    def jacobian_blocks(self, X, lprev):
        """K (m, 2, 2) = dF_i / dX_j of every bond (i, j); dF_i / dX_i gets -K.

        Zero for dead bonds and for bonds clipped by ``tension_only``.
        """
        X = self._X(X)
        net = self.network
        K = np.empty((net.n_bonds, 2, 2))
        _bonds.bond_jacobian(X, net.bonds, net.L0, self._lprev(lprev),
                             self._alive_u8(), self.kappa, self.eta, self.dt,
                             self.tension_only, K, self.scale)
        return K

    def mean_stretch(self, X=None):
        """The stretch the snap test reads (m,): each bond's own l / L0, or with a snap
        length its mean over the alive bonds within it (NaN for dead bonds)."""
        lam = self.stretch(X)
        if self._mean is None:
            return np.where(self.network.alive, lam, np.nan)
        a = self.network.alive.astype(np.float64)
        den = self._mean @ a
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.network.alive, (self._mean @ (a * lam)) / den, np.nan)

    def snap(self, X=None, forces_out=None):
        """Kill, for good, every alive bond whose tested stretch (:meth:`mean_stretch`)
        is >= its snap ratio (:attr:`snap_ratios`).

        ``forces_out``: arrays (n, 2) and (m,) that receive, from the same pass over the
        bonds, :meth:`spring_forces` at these positions after the snap (the next
        step's first need).

        Returns
        -------
        (k,) int
            Indices of the bonds that snapped in this call (in increasing order).
        bool, only with ``forces_out``
            Whether the forces are complete (False where an alive bond has zero length:
            :meth:`spring_forces` reports it).
        """
        net = self.network
        if self._mean is not None or self._ratios is not None:
            with np.errstate(invalid="ignore"):   # (NaN: the dead bonds)
                hit = np.flatnonzero(net.alive & (self.mean_stretch(X) >= self.snap_ratios))
            net.alive[hit] = False
            snapped = hit if hit.size else _NONE
            # (the next step's forces are made afresh: False says they are not here)
            return snapped if forces_out is None else (snapped, False)
        if self._snapped is None or self._snapped.shape[0] != net.n_bonds:
            self._snapped = np.empty(net.n_bonds, dtype=np.int64)   # (kept: every step)
        if forces_out is None:
            k = _bonds.snap_bonds(self._X(X), net.bonds, net.L0, self._alive_u8(),
                                  self.snap_ratio, self._snapped)
        else:
            k, bad = _bonds.snap_spring_forces(
                self._X(X), net.bonds, net.L0, self._alive_u8(), self.snap_ratio,
                self._snapped, self.kappa, self.tension_only, forces_out[0], forces_out[1],
                self.scale)
        snapped = self._snapped[:k].copy() if k else _NONE
        return snapped if forces_out is None else (snapped, bad < 0)


def averaging_weights(network, ell):
    """The snap test's averaging weights (m, m) CSR over a distance ``ell``: entry (b, c)
    = L0_c (1 - r^2 / ell^2)^2 for rest midpoints r < ell apart (b itself included)."""
    X, bonds, m = network.X, network.bonds, network.n_bonds
    mid = 0.5 * (X[bonds[:, 0]] + X[bonds[:, 1]])
    D = cKDTree(mid).sparse_distance_matrix(cKDTree(mid), ell, output_type="coo_matrix")
    off = D.row != D.col   # (b itself, at distance 0, is the identity below)
    w = (1.0 - (D.data[off] / ell) ** 2) ** 2
    near = sp.coo_matrix((w, (D.row[off], D.col[off])), shape=(m, m)) + sp.identity(m)
    return sp.csr_matrix(near @ sp.diags(network.L0))
