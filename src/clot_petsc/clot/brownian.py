"""Brownian forces on the clot's boundary beads (Bajd--Serša, thesis ch. 1).

Each step every boundary bead receives an independent Gaussian force of standard
deviation sqrt(2 k_B T gamma / dt_phys), gamma = 6 pi mu R (Stokes drag of a bead of
radius R in plasma of viscosity mu): the discrete form of white noise of intensity
2 k_B T gamma.  It is nondimensionalised like the bond forces, whose kappa* = kappa /
(rho U^2) (thesis Table 4.I) amounts to a force scale rho U^2 L per metre of depth, so
F* = F / (rho U^2 L x 1 m).  At body temperature and cell-sized beads the force is ~1e-10
of the bond forces: the part exists for small beads, hot studies and noise-sensitivity
tests, and a scene without a [brownian] section builds none of it.  Interior beads, being
massless and in equilibrium, are not kicked.

The generator is seeded and replicated on every rank (the same draws everywhere); its
state is part of a checkpoint, so a restarted run draws the same numbers.
"""
from __future__ import annotations

import math

import numpy as np

K_BOLTZMANN = 1.380649e-23  # J/K


class Brownian:
    """Random forces for the boundary beads, one draw per bead per step.

    Parameters
    ----------
    temperature_K, bead_radius_m, viscosity_Pa_s : float
    scales : clot_petsc.units.Scales
    dt : float
        Dimensionless time step.
    seed : int
    """

    def __init__(self, temperature_K, bead_radius_m, viscosity_Pa_s, scales, dt, seed=0):
        gamma = 6.0 * math.pi * viscosity_Pa_s * bead_radius_m
        dt_phys = dt * scales.T
        sigma_N = math.sqrt(2.0 * K_BOLTZMANN * temperature_K * gamma / dt_phys)
        force_scale = scales.rho * scales.U ** 2 * scales.L  # N per metre of depth
        self.sigma = sigma_N / force_scale
        self.rng = np.random.Generator(np.random.PCG64(seed))

    def sample(self, n):
        """(n, 2) dimensionless forces for this step."""
        return self.sigma * self.rng.standard_normal((n, 2))

    def state(self):
        return self.rng.bit_generator.state

    def set_state(self, st):
        self.rng.bit_generator.state = st
