"""Bond degradation (lysis), after the Bajd--Serša model summarised in the thesis ch. 1.

Each bond carries an integrity s in [0, 1] that multiplies its kappa and eta.  Lytic
agents reach the clot from the blood, so bonds at the surface degrade first ("spatial
corrosion") and stretched bonds faster ("deformational corrosion"):

    ds/dt = -r (1 + c max(l/L0 - 1, 0)) e,     e = 1 on a bond with a boundary bead,
                                               e = f for bonds inside the clot,

with r the degradation rate (``lysis.rate_per_s``, in physical 1/s, converted with the
flow's time scale), c ``lysis.stretch_factor`` and f ``lysis.interior_fraction``.  A bond
whose integrity reaches 0 is removed, like one that snaps (Bajd and Serša: "removed either
when it became totally degraded or when it was mechanically overstretched").  As the
surface erodes, beads that were inside become boundary and their bonds exposed in turn.
A scene without a [lysis] section builds none of this: bonds keep integrity 1 and the
kernels skip the factor.
"""
from __future__ import annotations

import numpy as np

from .network import BOUNDARY


class Lysis:
    """Integrity of every bond, degraded each step.

    Parameters
    ----------
    law : BondLaw
        Its ``scale`` becomes the integrity array (shared, updated in place).
    rate_per_s, stretch_factor, interior_fraction : float
    time_scale_s : float
        Physical seconds per unit of dimensionless time.
    """

    def __init__(self, law, rate_per_s, stretch_factor, interior_fraction, time_scale_s):
        self.law, self.net = law, law.network
        self.rate = float(rate_per_s) * float(time_scale_s)  # per unit dimensionless time
        self.c, self.f = float(stretch_factor), float(interior_fraction)
        law.scale = np.ones(self.net.n_bonds)

    @property
    def integrity(self):
        return self.law.scale

    def step(self, dt):
        """Degrade the alive bonds over dt; return the indices of those now fully lysed."""
        net, s = self.net, self.law.scale
        b = net.bonds
        exposed = (net.kind[b[:, 0]] == BOUNDARY) | (net.kind[b[:, 1]] == BOUNDARY)
        strain = np.maximum(net.lengths() / net.L0 - 1.0, 0.0)
        r = self.rate * (1.0 + self.c * strain) * np.where(exposed, 1.0, self.f)
        s[net.alive] -= dt * r[net.alive]
        gone = np.flatnonzero(net.alive & (s <= 0.0))
        s[gone] = 0.0
        net.alive[gone] = False
        return gone
