"""Inflow profiles and the imposed pressure gradient that drives the channel.

The pressure is split p = -A(t) x + p0 + p~ (docs/model.md, 'Pressure split and inflow'):
the uniform driving ``A(t)`` enters the u-momentum equation as a body force, p~ is what
the projection solves for.  For a driving A(t) = A1 + A2 sin(w t) and a fluid starting
from rest, the flow in a channel without obstacles is the exact solution of
u_t = A(t) + u_yy / Re, u(0, y) = 0, u = 0 on the walls; in a sine series
(s = y / ly, lambda_n = (n pi / ly)^2 / Re):

    u(t, y) = sum_{n odd} c_n b_n(t) sin(n pi s),   c_n = 4 / (n pi)
    b_n(t)  = A1 (1 - e^{-lambda_n t}) / lambda_n
            + A2 (lambda_n sin w t - w cos w t + w e^{-lambda_n t}) / (lambda_n^2 + w^2)

With A2 = 0 this is the thesis's start-up Poiseuille series (same section of
docs/model.md); with A1 = 12 U / (Re ly^2) its steady limit is 6 U s (1 - s), mean speed
U.  The same series serves as the inflow profile and, in tests, as the exact answer in the
whole channel.

Every profile offers ``profile(t, y)`` and ``profile.bind(y)`` -> ``f(t)`` for the fixed
heights the stepper needs each step (the sine table of the series is built once).
"""
from __future__ import annotations

import numpy as np

from ..errors import SceneError

#: odd modes kept in the series: the n^-3 tail beyond 2001 is below 1e-12 relative
N_MODES = 1001


class ChannelSeries:
    """Exact start-up flow of a channel driven by A1 + A2 sin(w t) from rest.

    Parameters
    ----------
    Re : float
    ly : float
    A1, A2, omega : float
        Driving force per unit mass: steady part, pulsatile amplitude, angular frequency.
    """

    def __init__(self, Re, ly, A1, A2=0.0, omega=0.0):
        self.Re, self.ly = float(Re), float(ly)
        self.A1, self.A2, self.omega = float(A1), float(A2), float(omega)
        n = 2 * np.arange(N_MODES) + 1.0
        self._k = n * np.pi / self.ly
        self._lam = self._k ** 2 / self.Re
        self._c = 4.0 / (n * np.pi)

    def driving(self, t):
        """Body force A(t) of the imposed pressure gradient."""
        return self.A1 + self.A2 * np.sin(self.omega * t)

    def amplitudes(self, t):
        """Coefficients of sin(n pi y / ly) in u(t, y) (all kept modes)."""
        lam, w = self._lam, self.omega
        e = np.exp(-lam * t)
        b = self.A1 * (1.0 - e) / lam
        if self.A2 != 0.0:
            b = b + self.A2 * (lam * np.sin(w * t) - w * np.cos(w * t) + w * e) / (lam ** 2 + w ** 2)
        return self._c * b

    def __call__(self, t, y):
        """u(t, y) at the given heights (any shape)."""
        return self.bind(y)(t)

    def bind(self, y):
        """``f(t)`` = u(t, y) at fixed heights, cheap enough to call every step.

        The series is split into its quasi-steady part, A(t) Re y (ly - y) / 2 in closed
        form (the sum of c_n sin / lambda_n), and the corrections: the start-up transient
        -A1 c_n e^{-lambda_n t} / lambda_n, summed only over modes with lambda_n t < 40
        (the rest are below 1e-17), and for pulsatile driving the lag term, of size
        A2 w c_n / lambda_n^2, kept while above 1e-17 of A2 / lambda_1.  The sine table is
        built once.
        """
        y = np.asarray(y, dtype=float)
        shape = y.shape
        yf = y.ravel()
        table = np.sin(np.multiply.outer(yf, self._k))
        quasi = self.Re * yf * (self.ly - yf) / 2.0
        lam, c, w = self._lam, self._c, self.omega
        if self.A2 != 0.0:
            lag = np.nonzero(c * w / lam ** 2 > 1e-17 / lam[0])[0]
            n_lag = int(lag[-1]) + 1 if lag.size else 0
        else:
            n_lag = 0

        def f(t):
            out = self.driving(t) * quasi
            n_tr = int(np.searchsorted(lam * t, 40.0)) if t > 0 else lam.size
            if n_tr:
                out = out - table[:, :n_tr] @ (self.A1 * c[:n_tr] * np.exp(-lam[:n_tr] * t)
                                               / lam[:n_tr])
            if n_lag:
                L = lam[:n_lag]
                corr = (self.A2 * w * (L * (np.exp(-L * t) - np.cos(w * t)) - w * np.sin(w * t))
                        / (L * (L ** 2 + w ** 2)))
                out = out + table[:, :n_lag] @ (c[:n_lag] * corr)
            return out.reshape(shape)
        return f


class SteadyProfile:
    """A time-independent inflow profile with a constant driving force."""

    def __init__(self, func, A1):
        self._func, self.A1 = func, float(A1)

    def driving(self, t):
        return self.A1

    def __call__(self, t, y):
        return self._func(np.asarray(y, dtype=float))

    def bind(self, y):
        """``f(t)`` = u(t, y) at fixed heights (computed once: the profile is steady)."""
        values = self._func(np.asarray(y, dtype=float))
        return lambda t: values


INFLOW_NAMES = ("startup_poiseuille", "poiseuille", "uniform", "pulsatile")


def make_inflow(name, Re, ly, mean_speed=1.0, pulse_amplitude=0.0, pulse_frequency=1.0):
    """Inflow profile by its scene name.

    Parameters
    ----------
    name : {'startup_poiseuille', 'poiseuille', 'uniform', 'pulsatile'}
        ``startup_poiseuille``: the series above with A2 = 0 (thesis); ``poiseuille``: the
        steady parabola of mean ``mean_speed``; ``uniform``: plug flow; ``pulsatile``:
        the series with A2 = ``pulse_amplitude`` * A1 and w = 2 pi ``pulse_frequency``.
    """
    A1 = 12.0 * mean_speed / (Re * ly * ly)
    if name == "startup_poiseuille":
        return ChannelSeries(Re, ly, A1)
    if name == "pulsatile":
        return ChannelSeries(Re, ly, A1, pulse_amplitude * A1, 2.0 * np.pi * pulse_frequency)
    if name == "poiseuille":
        return SteadyProfile(lambda y: 6.0 * mean_speed * (y / ly) * (1.0 - y / ly), A1)
    if name == "uniform":
        return SteadyProfile(lambda y: np.full_like(y, mean_speed), A1)
    raise SceneError(f"flow.inflow: unknown profile {name!r}; allowed: {', '.join(INFLOW_NAMES)}")
