"""Exact solutions used to verify the fluid solver (tests and the accuracy benchmarks).

* :class:`~clot_petsc.fluid.inflow.ChannelSeries` -- start-up (and pulsatile) Poiseuille
  flow, exact in the whole channel when there is no obstacle;
* :class:`ManufacturedFlow` -- a smooth unsteady field that meets every boundary condition
  of the channel (no slip on the walls, v = 0 and prescribed u at the inflow, du/dx = 0,
  v = 0 and p~ = 0 at the outflow, dp~/dn = 0 on walls and inflow) and exercises advection,
  viscosity and the projection together; its residual is supplied as a body force.

Manufactured solution (a = pi/lx, b = pi/ly, c = pi/(2 lx)), from the stream function
psi = A(t) cos(a x) sin^2(b y):

    u = A b cos(a x) sin(2 b y),   v = A a sin(a x) sin^2(b y),   p~ = B(t) cos(c x) cos(b y)

with A = cos t, B = cos t / 2.  It is exactly divergence-free.
"""
from __future__ import annotations

import numpy as np


class ManufacturedFlow:
    """Manufactured solution and its forcing; also usable as the stepper's ``inflow``.

    Parameters
    ----------
    Re, lx, ly : float
    """

    def __init__(self, Re, lx, ly):
        self.Re, self.lx, self.ly = float(Re), float(lx), float(ly)
        self.a, self.b, self.c = np.pi / lx, np.pi / ly, np.pi / (2 * lx)

    @staticmethod
    def A(t):
        return np.cos(t)

    @staticmethod
    def dA(t):
        return -np.sin(t)

    @staticmethod
    def B(t):
        return 0.5 * np.cos(t)

    # fields -----------------------------------------------------------------------
    def u(self, t, x, y):
        return self.A(t) * self.b * np.cos(self.a * x) * np.sin(2 * self.b * y)

    def v(self, t, x, y):
        return self.A(t) * self.a * np.sin(self.a * x) * np.sin(self.b * y) ** 2

    def p(self, t, x, y):
        return self.B(t) * np.cos(self.c * x) * np.cos(self.b * y)

    # stepper's inflow protocol ------------------------------------------------------
    def __call__(self, t, y):
        return self.u(t, 0.0, np.asarray(y, dtype=float))

    def bind(self, y):
        y = np.asarray(y, dtype=float)
        return lambda t: self.u(t, 0.0, y)

    def driving(self, t):
        return 0.0

    # forcing ------------------------------------------------------------------------
    def force_u(self, t, x, y):
        a, b, c, A, Re = self.a, self.b, self.c, self.A(t), self.Re
        cx, sx = np.cos(a * x), np.sin(a * x)
        s2, c2, sy = np.sin(2 * b * y), np.cos(2 * b * y), np.sin(b * y)
        u = A * b * cx * s2
        v = A * a * sx * sy ** 2
        u_t = self.dA(t) * b * cx * s2
        u_x = -A * a * b * sx * s2
        u_y = 2 * A * b * b * cx * c2
        v_y = A * a * b * sx * s2
        lap_u = -A * b * (a * a + 4 * b * b) * cx * s2
        p_x = -self.B(t) * c * np.sin(c * x) * np.cos(b * y)
        return u_t + 2 * u * u_x + u_y * v + u * v_y + p_x - lap_u / Re

    def force_v(self, t, x, y):
        a, b, c, A, Re = self.a, self.b, self.c, self.A(t), self.Re
        cx, sx = np.cos(a * x), np.sin(a * x)
        s2, c2, sy = np.sin(2 * b * y), np.cos(2 * b * y), np.sin(b * y)
        u = A * b * cx * s2
        v = A * a * sx * sy ** 2
        v_t = self.dA(t) * a * sx * sy ** 2
        u_x = -A * a * b * sx * s2
        v_x = A * a * a * cx * sy ** 2
        v_y = A * a * b * sx * s2
        lap_v = A * a * sx * (-a * a * sy ** 2 + 2 * b * b * c2)
        p_y = -self.B(t) * b * np.cos(c * x) * np.sin(b * y)
        return v_t + u_x * v + u * v_x + 2 * v * v_y + p_y - lap_v / Re

    def forcing(self, grid):
        """A body-force callback ``f(t, ru_vec, rv_vec, scale)`` for
        :meth:`Stepper.step`: adds scale times the forcing to the right-hand sides."""
        Xu, Yu = grid.coords("u")
        Xv, Yv = grid.coords("v")

        def fill(t, ru, rv, scale):
            grid.owned_array(ru)[...] += scale * self.force_u(t, Xu, Yu)
            grid.owned_array(rv)[...] += scale * self.force_v(t, Xv, Yv)
            grid.modified(ru, rv)
        return fill

    def set_initial(self, grid, u, v, t=0.0):
        """Fill the stepper's u and v vectors with the exact fields at time t."""
        grid.set_from_function(u, "u", lambda X, Y: self.u(t, X, Y))
        grid.set_from_function(v, "v", lambda X, Y: self.v(t, X, Y))

    def errors(self, grid, u, v, t):
        """Max-norm errors (u, v) of the given vectors against the exact field at t."""
        eu = np.abs(grid.owned_array(u) - self.u(t, *grid.coords("u")))
        ev = np.abs(grid.owned_array(v) - self.v(t, *grid.coords("v")))
        if grid.owned.ye == grid.ny:
            ev[-1] = 0.0
        comm = grid.comm.tompi4py()
        return comm.allreduce(eu.max(), op=_max()), comm.allreduce(ev.max(), op=_max())


def _max():
    from mpi4py import MPI
    return MPI.MAX
