"""Physical <-> dimensionless scales of the clot problem (thesis Tables 2.I and 4.I).

The thesis fixes *one* characteristic length and lets only the velocity scale change
with the Reynolds number (docs/model.md, 'Units'):

    U_ref = Q / (pi D^2 / 4)                     mean carotid velocity
    L     = Re_L mu / (rho U_ref),  Re_L = 346   the characteristic length
    U(Re) = Re mu / (rho L),  T = L / U          velocity and time scales of a run
    kappa* = kappa / (rho U^2),  eta* = eta / (rho U L)        (thesis eq. 2.2.21)

so that a run at another Re is the *same* channel driven faster or slower.  The thesis's
"multiplicative factor" (1e4 or 1e5) stiffens the clot by multiplying both kappa* and
eta*.  Physical time is t_phys = t* T; equal step counts at different Re are different
physical times, which is why every output should carry both.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .errors import SceneError

#: Reynolds number at which the thesis's characteristic length L is defined.
RE_LENGTH = 346.0


def _positive(name, value):
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise SceneError(f"units: {name} must be a positive finite number, got {value!r}")
    return value


@dataclass(frozen=True)
class Scales:
    """Characteristic scales of one run (SI units throughout).

    Build with :meth:`from_reynolds`; the fields are the physical data, the properties
    the derived scales.

    Attributes
    ----------
    Re : float
        Reynolds number of the run, Re = rho U L / mu.
    rho : float
        Plasma density [kg/m^3].
    mu : float
        Dynamic viscosity [Pa s].
    D : float
        Vessel (carotid) diameter [m].
    Q : float
        Mean volumetric flow [m^3/s].
    kappa : float
        Fibrin-bond spring constant [N/m].
    eta : float
        Fibrin-bond viscous coefficient [N/(m/s)] (chapter 4's value; chapter 2's
        1.4e-3 is a slip).
    re_length : float
        Reynolds number that defines L through U_ref (346 in the thesis).
    """

    Re: float
    rho: float = 1035.0
    mu: float = 1.4e-3
    D: float = 6.3e-3
    Q: float = 6.0e-6
    kappa: float = 0.013
    eta: float = 4.6e-3
    re_length: float = RE_LENGTH

    @classmethod
    def from_reynolds(cls, Re, rho=1035.0, mu=1.4e-3, D=6.3e-3, Q=6.0e-6,
                      kappa=0.013, eta=4.6e-3, re_length=RE_LENGTH):
        """Scales for a run at Reynolds number ``Re`` (defaults: thesis Table 2.I).

        Raises
        ------
        SceneError
            If any value is not a positive finite number.
        """
        values = dict(Re=Re, rho=rho, mu=mu, D=D, Q=Q, kappa=kappa, eta=eta,
                      re_length=re_length)
        return cls(**{k: _positive(k, v) for k, v in values.items()})

    @property
    def U_ref(self):
        """Mean velocity of the vessel, Q / (pi D^2 / 4) [m/s]."""
        return self.Q / (math.pi * self.D ** 2 / 4.0)

    @property
    def L(self):
        """Characteristic length, re_length mu / (rho U_ref) [m]; the same for every Re."""
        return self.re_length * self.mu / (self.rho * self.U_ref)

    @property
    def U(self):
        """Velocity scale of this run, Re mu / (rho L) [m/s]."""
        return self.Re * self.mu / (self.rho * self.L)

    @property
    def T(self):
        """Time scale of this run, L / U [s]."""
        return self.L / self.U

    def kappa_star(self, factor=1.0):
        """Dimensionless spring constant kappa / (rho U^2), times the stiffness ``factor``."""
        return float(factor) * self.kappa / (self.rho * self.U ** 2)

    def eta_star(self, factor=1.0):
        """Dimensionless viscous coefficient eta / (rho U L), times the stiffness factor."""
        return float(factor) * self.eta / (self.rho * self.U * self.L)

    def physical_time(self, t):
        """Physical time [s] of dimensionless time ``t`` (scalar or array): t T."""
        return t * self.T

    def physical_length(self, x):
        """Physical length [m] of dimensionless length ``x``: x L."""
        return x * self.L

    def physical_velocity(self, u):
        """Physical velocity [m/s] of dimensionless velocity ``u``: u U."""
        return u * self.U

    def as_dict(self, factor=1.0):
        """Inputs and derived scales as plain floats, for logs and HDF5 attributes."""
        out = asdict(self)
        out.update(U_ref=self.U_ref, L=self.L, U=self.U, T=self.T, factor=float(factor),
                   kappa_star=self.kappa_star(factor), eta_star=self.eta_star(factor))
        return out
