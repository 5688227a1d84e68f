"""The hydrodynamic force carried across a closed contour: a control-volume momentum
balance over a box on the lower wall, in the scheme's own discrete fluxes.

The box is a rectangle of whole cells, [x0, x1] x [0, y1], standing on the lower wall.
Summing the discrete momentum equation of the stepper (:mod:`.stepper`) over the faces
inside it, every interior flux cancels and what is left are the fluxes across its three
sides in the fluid and across the wall, the driving body force A |box| (the pressure
split p = -A(t) x + p0 + p~ of docs/model.md, 'Pressure split and inflow': A is a body
force, the fields carry p~) and the immersed-boundary force spread onto the box's faces:

    d/dt (momentum in the box) = contour + wall + A |box| e_x + F_ib,

with, per unit length of the sides in the fluid (outward normal n),

    contour = integral of ( -p~ n + (1/Re) (grad u) n - u (u . n) ),
    wall    = the wall shear (1/Re) du/dy (x) and the normal stress p~ - (1/Re) dv/dy
              - v^2 half a cell above the wall (y), each per column of cells.

Everything is a force *on the fluid in the box*.  The viscous flux is the Laplacian's,
(grad u) n; it equals the stress form (grad u + grad u^T) n summed over the box for a
discretely divergence-free field (the difference telescopes to the divergence at the
box's edge cells), which the projection leaves at solver tolerance.  The u and v
momenta have their own control volumes on the staggered grid: the x-balance sums the u
faces strictly inside the box ([x0 + hx/2, x1 - hx/2] x [0, y1]: its x-sides pass
through cell centres, its wall side is the wall), the y-balance the v faces inside it
([x0, x1] x [hy/2, y1 - hy/2]: its lower side is the first row of cell centres, where
v^2 and dv/dy are O(h^2), so its normal stress is the wall pressure to the scheme's
order).

For a steady flow the balance holds to the solver tolerance in the ``ab2cn`` scheme.
``chorin``'s viscous term acts on the unprojected velocity u** = u + dt (G p~ - f_impl)
(f_impl: a force applied after the projection, the implicit coupling's): with the
viscous fluxes of that velocity (:func:`chorin_viscous_operand`) its balance is exact
too; with those of u it misses by the O(dt) term (dt/Re) L (G p~ - f_impl), which
tests/test_traction.py measures.

Uses: the load a body transmits through the flow around it (a box in the fluid beyond
the markers' delta supports) against what its own forces say (docs/benchmarks/adhesion.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc


@dataclass
class Balance:
    """One box's momentum balance; every entry a force (x, y) on the fluid in the box.

    Attributes
    ----------
    pressure, viscous, convective : (2,) ndarray
        The three parts of the contour's flux (the sides in the fluid).
    wall_x : (m,) ndarray
        Wall shear force per column of u control volumes (x of their centres:
        ``wall_x_at``).
    wall_y : (m,) ndarray
        Normal stress force across the lower side per column of cells (``wall_y_at``).
    body : (2,) ndarray
        The driving A |box| (x only).
    force : (2,) ndarray
        The immersed-boundary force on the box's faces (zero when none was given).
    storage : (2,) ndarray
        d/dt of the momentum in the box (zero when no earlier velocity was given).
    """

    pressure: np.ndarray
    viscous: np.ndarray
    convective: np.ndarray
    wall_x: np.ndarray
    wall_y: np.ndarray
    wall_x_at: np.ndarray
    wall_y_at: np.ndarray
    body: np.ndarray
    force: np.ndarray
    storage: np.ndarray

    @property
    def contour(self):
        """The force across the sides in the fluid."""
        return self.pressure + self.viscous + self.convective

    @property
    def wall(self):
        """The force across the wall side (on the fluid)."""
        return np.array([self.wall_x.sum(), self.wall_y.sum()])

    def wall_between(self, xa, xb):
        """The wall side's force from the columns whose centres lie in [xa, xb]."""
        sx = (self.wall_x_at >= xa) & (self.wall_x_at <= xb)
        sy = (self.wall_y_at >= xa) & (self.wall_y_at <= xb)
        return np.array([self.wall_x[sx].sum(), self.wall_y[sy].sum()])

    @property
    def residual(self):
        """storage - (contour + wall + body + force): zero for an exact balance."""
        return self.storage - (self.contour + self.wall + self.body + self.force)


class ControlBox:
    """A rectangle of whole cells standing on the lower wall.

    Parameters
    ----------
    grid : clot_petsc.grid.MACGrid
    x0, x1, y1 : float
        The box [x0, x1] x [0, y1], rounded to the nearest cell boundaries; it must keep
        two cells from the inflow and the outflow and one from the upper wall.

    Raises
    ------
    ValueError
        A box that is empty or reaches the channel's ends or upper wall.
    """

    def __init__(self, grid, x0, x1, y1):
        self.grid = grid
        self.i0 = int(round(x0 / grid.hx))
        self.i1 = int(round(x1 / grid.hx))
        self.j1 = int(round(y1 / grid.hy))
        if not (2 <= self.i0 < self.i1 - 1 and self.i1 <= grid.nx - 2
                and 2 <= self.j1 <= grid.ny - 1):
            raise ValueError(f"control box [{x0}, {x1}] x [0, {y1}] does not fit the "
                             f"channel {grid.lx} x {grid.ly} away from its ends")

    @property
    def extent(self):
        """(x0, x1, y1) of the box as rounded to the grid."""
        g = self.grid
        return self.i0 * g.hx, self.i1 * g.hx, self.j1 * g.hy

    @property
    def window(self):
        """(c0, c1, r1): the columns [c0, c1) and rows [0, r1) that :meth:`balance`
        (and :func:`chorin_viscous_operand` for it) reads."""
        return self.i0 - 2, self.i1 + 2, min(self.grid.ny, self.j1 + 2)

    def balance(self, u, v, p, Re, A=0.0, upwind=0.0, fu=None, fv=None,
                u_prev=None, v_prev=None, dt=None, viscous_on=None, origin=0):
        """The momentum balance of the box (:class:`Balance`).

        Parameters
        ----------
        u, v, p : (ny, nx) ndarray
            The whole fields (``grid.gather``): u and v of the step's end, p~.
        Re, A, upwind : float
            Reynolds number, the driving body force A(t), the advection's donor-cell
            blend (the stepper's ``upwind``).
        fu, fv : (ny, nx) ndarray, optional
            Immersed-boundary force densities on the faces (as spread).
        u_prev, v_prev : (ny, nx) ndarray, optional
            The velocity a step earlier, and ``dt``, for the storage term.
        viscous_on : (u, v) pair of (ny, nx) ndarray, optional
            The velocity the scheme's viscosity acted on, where it is not (u, v):
            :func:`chorin_viscous_operand`.
        origin : int
            The column of the grid that the arrays' column 0 is (arrays cut to
            :attr:`window`); default 0, the whole fields.
        """
        g = self.grid
        hx, hy, ire, gam = g.hx, g.hy, 1.0 / Re, float(upwind)
        i0, i1, j1 = self.i0 - origin, self.i1 - origin, self.j1
        nxw = u.shape[1]
        # u with the wall ghost row below (odd: no slip), v with its zero wall node
        U = np.vstack([-u[:1], u])          # U[j + 1] = u[j]
        V = np.vstack([np.zeros((1, nxw)), v])
        uw, vw = (u, v) if viscous_on is None else viscous_on
        Uw = np.vstack([-uw[:1], uw])
        Vw = np.vstack([np.zeros((1, nxw)), vw])

        def q(c, d, w):                      # a face-average product with its upwind part
            return c * w - gam * np.abs(w) * d

        # ---------------- x-momentum: u faces i0 .. i1-2, rows 0 .. j1-1
        rows = slice(1, j1 + 1)
        ic = np.array([i0, i1 - 1])          # the cell centres its x-sides pass through
        ce = 0.5 * (U[rows][:, ic - 1] + U[rows][:, ic])
        de = 0.5 * (U[rows][:, ic] - U[rows][:, ic - 1])
        flux_xx = q(ce, de, ce)              # (j1, 2)
        dudx = (Uw[rows][:, ic] - Uw[rows][:, ic - 1]) / hx
        px = p[:j1][:, ic]
        sgn = np.array([-1.0, 1.0])          # outward normal of the left, right side
        pres_x = hy * np.sum(-px * sgn)
        visc_x = hy * np.sum(ire * dudx * sgn)
        conv_x = -hy * np.sum(flux_xx * sgn)
        cols = np.arange(i0, i1 - 1)         # the u faces
        jt = j1                              # top side: the corners between rows j1-1, j1
        ut = 0.5 * (U[jt, cols] + U[jt + 1, cols])
        dut = 0.5 * (U[jt + 1, cols] - U[jt, cols])
        vt = 0.5 * (v[j1 - 1, cols] + v[j1 - 1, cols + 1])
        conv_x -= hx * np.sum(q(ut, dut, vt))
        visc_x += hx * np.sum(ire * (Uw[jt + 1, cols] - Uw[jt, cols]) / hy)
        wall_x = -hx * ire * 2.0 * uw[0, cols] / hy
        wall_x_at = (cols + origin + 1) * hx

        # ---------------- y-momentum: v faces rows 0 .. j1-2, cells i0 .. i1-1
        cells = np.arange(i0, i1)
        vr = slice(0, j1 - 1)                # v rows (v[j] is the top face of row j)
        side = np.array([i0, i1])            # x = i0 hx, i1 hx
        # (uv) at the corners on the sides: u at the faces x = side, v averaged across
        us = 0.5 * (u[vr][:, side - 1] + u[1:j1][:, side - 1])
        vs = 0.5 * (v[vr][:, side - 1] + v[vr][:, side])
        dvs = 0.5 * (v[vr][:, side] - v[vr][:, side - 1])
        flux_xy = us * vs - gam * np.abs(us) * dvs
        dvdx = (vw[vr][:, side] - vw[vr][:, side - 1]) / hx
        conv_y = -hy * np.sum(flux_xy * sgn)
        visc_y = hy * np.sum(ire * dvdx * sgn)
        # top side through the centres of row j1-1: v^2, p~, dv/dy there
        vn = 0.5 * (V[j1 - 1, cells] + V[j1, cells])        # (V[j+1] = v[j])
        dvn = 0.5 * (V[j1, cells] - V[j1 - 1, cells])
        conv_y -= hx * np.sum(q(vn, dvn, vn))
        pres_y = -hx * np.sum(p[j1 - 1, cells])
        visc_y += hx * np.sum(ire * (Vw[j1, cells] - Vw[j1 - 1, cells]) / hy)
        # lower side through the centres of row 0 (the wall node v = 0 below)
        vb = 0.5 * V[1, cells]
        dvb = 0.5 * V[1, cells]
        wall_y = hx * (p[0, cells] + q(vb, dvb, vb) - ire * Vw[1, cells] / hy)
        wall_y_at = (cells + origin + 0.5) * hx

        nu = j1 * (i1 - 1 - i0)               # u faces in the box
        body = np.array([A * nu * hx * hy, 0.0])
        force = np.zeros(2)
        if fu is not None:
            force[0] = hx * hy * fu[:j1, i0:i1 - 1].sum()
        if fv is not None:
            force[1] = hx * hy * fv[:j1 - 1, i0:i1].sum()
        storage = np.zeros(2)
        if u_prev is not None:
            storage[0] = hx * hy * (u - u_prev)[:j1, i0:i1 - 1].sum() / dt
            storage[1] = hx * hy * (v - v_prev)[:j1 - 1, i0:i1].sum() / dt
        return Balance(pressure=np.array([pres_x, pres_y]),
                       viscous=np.array([visc_x, visc_y]),
                       convective=np.array([conv_x, conv_y]),
                       wall_x=wall_x, wall_y=wall_y, wall_x_at=wall_x_at,
                       wall_y_at=wall_y_at, body=body, force=force, storage=storage)


def chorin_viscous_operand(grid, u, v, p, dt, fu_impl=None, fv_impl=None):
    """The velocity ``chorin``'s implicit viscosity acted on in the step that ended
    with (u, v, p~): u** = u + dt (G p~ - f_impl).

    The main projection and the implicit coupling's correction each subtract dt G of
    their pressure (p~ is their sum) and the correction subtracts dt f_impl too, all
    after the viscous solve.

    Parameters
    ----------
    grid : MACGrid
    u, v, p : (ny, nx) ndarray
        The whole fields at the step's end.
    dt : float
    fu_impl, fv_impl : (ny, nx) ndarray, optional
        The force density applied after the projection.

    Returns
    -------
    (u**, v**) : pair of (ny, nx) ndarray
    """
    gx = np.empty_like(p)
    gx[:, :-1] = (p[:, 1:] - p[:, :-1]) / grid.hx
    gx[:, -1] = -2.0 * p[:, -1] / grid.hx          # p~ = 0 at the outflow face
    gy = np.zeros_like(p)
    gy[:-1] = (p[1:] - p[:-1]) / grid.hy            # (the upper-wall dummy row stays 0)
    us, vs = u + dt * gx, v + dt * gy
    if fu_impl is not None:
        us = us - dt * fu_impl
    if fv_impl is not None:
        vs = vs - dt * fv_impl
    return us, vs


class TransmittedLoad:
    """The load the flow puts on a wall-mounted body and what it encloses, each step:
    the exterior load of a box around it, less the wall's share beside its feet.

    The box is fixed where it is made (the body's extent plus ``margin``, beyond its
    markers' delta supports, so no immersed-boundary force lies on its contour).  The
    pressure is taken relative to the wall pressure beside the body: p_ref(x) linear
    through the wall row's p~ at two points (``reference``; default the box's two lower
    corners; the balance stays exact with the driving A - dp_ref/dx), so the
    wall-normal load is free of the gauge of p~.
    What it returns is

        load = contour + A |box| + (the wall's force on the fluid outside the feet),

    the force the box's contents other than the fluid beside the feet (the body, the
    fluid it encloses, the wall under its feet) receive from the flow; in a steady state
    it equals the anchors' adhesion plus the force the markers' wall images hand to the
    wall plus the enclosed fluid's force on the wall under the feet, which it also
    returns (docs/model.md, 'Adhesion and the enclosed fluid').  The momentum the box's
    fluid gains is taken off only where the call is given the previous velocity (the
    runs' diagnostics do not: a steady-state measure, for which a restart needs no
    earlier field).

    Parameters
    ----------
    grid : MACGrid
    extent : (x0, x1, y1)
        The body's markers' extent: its box is this plus ``margin`` on each side and
        above.
    feet : list of (xa, xb)
        The wall intervals the body stands on.
    margin : float
    Re, dt, upwind : float
    scheme : {'chorin', 'ab2cn'}
    reference : (xl, xr), optional
        Where p_ref is the wall's pressure (the wall cells holding them, within the box).
    """

    def __init__(self, grid, extent, feet, margin, Re, dt, upwind=0.0, scheme="chorin",
                 reference=None):
        x0, x1, y1 = extent
        self.box = ControlBox(grid, x0 - margin, x1 + margin, y1 + margin)
        box = self.box
        if reference is None:      # the cells at the box's lower corners
            self._ref = (box.i0, box.i1 - 1)
        else:
            self._ref = tuple(int(np.clip(np.floor(x / grid.hx), box.i0, box.i1 - 1))
                              for x in reference)
            if self._ref[0] >= self._ref[1]:
                raise ValueError(f"pressure reference points {reference} must lie apart "
                                 "in the box")
        self.grid, self.feet = grid, [tuple(map(float, f)) for f in feet]
        self.Re, self.dt, self.upwind, self.scheme = float(Re), float(dt), upwind, scheme
        c0, c1, r1 = self.box.window
        self._shape = (r1, c1 - c0)
        J, I = np.meshgrid(np.arange(r1), np.arange(c0, c1), indexing="ij")
        idx = grid.petsc_index(J, I).ravel().astype(PETSc.IntType)
        src = PETSc.IS().createGeneral(idx, comm=grid.comm)
        self._win = PETSc.Vec().createSeq(idx.size, comm=PETSc.COMM_SELF)
        dst = PETSc.IS().createStride(idx.size, 0, 1, comm=PETSc.COMM_SELF)
        self._scatter = PETSc.Scatter().create(grid.create_vec(), src, self._win, dst)

    def _window(self, vec):
        self._scatter.scatter(vec, self._win, addv=PETSc.InsertMode.INSERT_VALUES)
        return self._win.getArray().copy().reshape(self._shape)

    def __call__(self, u, v, p, A, previous=None):
        """The load and the enclosed fluid's share, from the grid vectors u, v, p~ at a
        step's end and the driving A of that step's force (collective: every rank gets
        them).

        Parameters
        ----------
        u, v, p : PETSc.Vec
        A : float
        previous : (u, v) pair of PETSc.Vec, optional
            The velocity a step earlier: the momentum the box's fluid gained over the
            step is then taken off the load, which makes it exact in a transient too.

        Returns
        -------
        load : (2,) ndarray
            What the box's contents other than the fluid beside the feet receive from
            the flow (the class docstring).
        feet : (2,) ndarray
            The force of the fluid above the feet on the wall under them (the enclosed
            fluid's pressure, relative to the wall's beside the body, and its shear).
        """
        g, box = self.grid, self.box
        u, v, p = self._window(u), self._window(v), self._window(p)
        c0 = box.window[0]
        xc = (np.arange(c0, c0 + p.shape[1]) + 0.5) * g.hx
        a, b = self._ref[0] - c0, self._ref[1] - c0
        slope = (p[0, b] - p[0, a]) / (xc[b] - xc[a])
        pr = p - (p[0, a] + slope * (xc - xc[a]))[None, :]
        visc = None
        if self.scheme == "chorin":
            # (no immersed-boundary force reaches the contour's stencils: f_impl = 0 there)
            visc = chorin_viscous_operand(g, u, v, p, self.dt)
        prev = {} if previous is None else dict(
            u_prev=self._window(previous[0]), v_prev=self._window(previous[1]), dt=self.dt)
        bal = box.balance(u, v, pr, self.Re, A=A - slope, upwind=self.upwind,
                          viscous_on=visc, origin=c0, **prev)
        under = sum((bal.wall_between(xa, xb) for xa, xb in self.feet), np.zeros(2))
        return bal.contour + bal.body + bal.wall - under - bal.storage, -under
