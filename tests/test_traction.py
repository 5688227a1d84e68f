"""The control-volume momentum balance (clot_petsc.fluid.traction) against exact
answers: plane Poiseuille flow, and a known force spread in a steady channel flow."""
import numpy as np
import pytest

from clot_petsc.fluid.inflow import make_inflow
from clot_petsc.fluid.stepper import Stepper
from clot_petsc.fluid.traction import ControlBox, chorin_viscous_operand
from clot_petsc.grid import MACGrid


def discrete_poiseuille(g, Re):
    """The scheme's own steady channel flow: the parabola plus 1.5 h^2 (the ghost rule
    puts the mean of the first cell and its ghost at zero), so 2 u_0 / h = 6 exactly."""
    Y = g.coords("u", extent=None)[1]
    u = 6.0 * Y * (1.0 - Y) + 1.5 * g.hy ** 2
    return u, np.zeros_like(u), np.zeros_like(u)


@pytest.mark.parametrize("y1", [0.25, 0.5, 0.8])
def test_poiseuille_wall_shear_balances_the_pressure_drop(y1):
    """Steady Poiseuille flow (Re 20, mean speed 1): the wall shear 6/Re per unit
    length, the viscous flux through the top side and the driving A |box| balance to
    round-off; the columns' wall shear is the exact 6/Re each."""
    Re = 20.0
    g = MACGrid(2.0, 1.0, 40, 20)
    u, v, p = discrete_poiseuille(g, Re)
    box = ControlBox(g, 0.5, 1.5, y1)
    A = 12.0 / Re
    b = box.balance(u, v, p, Re, A=A)
    assert np.allclose(b.wall_x, -g.hx * 6.0 / Re, rtol=1e-12)
    assert np.allclose(b.wall_y, 0.0, atol=1e-14)
    x0, x1, yt = box.extent
    length = (x1 - x0) - g.hx                 # the x-balance's u control volumes
    assert b.body[0] == pytest.approx(A * length * yt, rel=1e-12)
    # the top side's viscous flux is (1/Re) u'(y1) = (6 - 12 y1)/Re, exactly for a parabola
    assert b.viscous[0] == pytest.approx(length * (6.0 - 12.0 * yt) / Re, rel=1e-12,
                                         abs=1e-14)
    assert np.abs(b.residual).max() < 1e-13
    assert abs(b.convective[0]) < 1e-13 and abs(b.pressure[0]) < 1e-14


def test_poiseuille_continuous_profile_at_second_order():
    """The exact parabola (not the scheme's steady state) misses the balance by the
    closure's O(h^2): the wall shear 2 u_0 / h = 6 - 3 h, against a driving that asks
    for 6 -- the residual falls fourfold per halving of h."""
    Re, res = 20.0, []
    for ny in (10, 20, 40):
        g = MACGrid(2.0, 1.0, 2 * ny, ny)
        Y = g.coords("u")[1]
        u = 6.0 * Y * (1.0 - Y)
        b = ControlBox(g, 0.5, 1.5, 0.5).balance(u, 0 * u, 0 * u, Re, A=12.0 / Re)
        res.append(abs(b.residual[0]) / abs(b.body[0]))
    res = np.array(res)
    assert np.all(res[:-1] / res[1:] > 1.9)
    assert res[-1] < 0.05


def bump(g, X0, Y0, s, fx, fy):
    """A smooth force field of total (fx, fy) centred at (X0, Y0), on the u and v faces."""
    out = []
    for field, f in (("u", fx), ("v", fy)):
        X, Y = g.coords(field)
        w = np.exp(-((X - X0) ** 2 + (Y - Y0) ** 2) / s ** 2)
        if field == "v":
            w[-1] = 0.0                         # the dummy upper-wall row
        out.append(f * w / (w.sum() * g.hx * g.hy))
    return out


def steady_forced_channel(scheme, dt, steps, F=(0.7, -1.3), Re=2.0):
    g = MACGrid(2.5, 1.0, 50, 20)
    inflow = make_inflow("poiseuille", Re, 1.0)
    st = Stepper(g, Re, dt, inflow, scheme=scheme)
    g.set_from_function(st.u, "u", lambda X, Y: inflow(0.0, Y))
    fu, fv = bump(g, 1.2, 0.3, 0.12, *F)

    def force(t, ru, rv, scale):
        g.owned_array(ru)[...] += scale * fu
        g.owned_array(rv)[...] += scale * fv

    for _ in range(steps):
        u_prev, v_prev = g.gather(st.u), g.gather(st.v)
        st.step(force)
    fields = [g.gather(x) for x in (st.u, st.v, st.p)]
    return g, st, fields, (u_prev, v_prev), (fu, fv), inflow.driving(st.t)


@pytest.mark.parametrize("scheme", ["ab2cn", "chorin"])
@pytest.mark.parametrize("box", [(0.5, 1.9, 0.8), (0.2, 2.2, 0.9), (0.7, 1.7, 0.75)])
def test_known_force_crosses_every_contour(box, scheme):
    """A force of known total spread in a steady channel flow (Re 2): the contour, the
    wall and the driving carry exactly that force away, for every box that encloses it
    (to the steady state's and the solver's tolerance; chorin with its viscous operand)."""
    g, st, (u, v, p), (u0, v0), (fu, fv), A = steady_forced_channel(scheme, 0.02, 400)
    visc = None if scheme == "ab2cn" else chorin_viscous_operand(g, u, v, p, st.dt)
    b = ControlBox(g, *box).balance(u, v, p, st.Re, A=A, fu=fu, fv=fv, u_prev=u0,
                                    v_prev=v0, dt=st.dt, viscous_on=visc)
    assert b.force == pytest.approx([0.7, -1.3], rel=1e-6)
    assert abs(b.storage).max() < 1e-9           # steady
    carried = b.contour + b.wall + b.body
    assert np.allclose(-carried, b.force, rtol=0, atol=1e-9)
    # the same field with the force left out of the books does not balance
    b0 = ControlBox(g, *box).balance(u, v, p, st.Re, A=A, viscous_on=visc)
    assert np.abs(b0.residual).min() > 0.5


def test_chorin_splitting_residual_is_first_order_in_dt():
    """chorin's viscosity acts on the unprojected velocity: taken on u, the balance misses
    by an O(dt) term, halving with dt (large here: dt/(Re h^2) = 4 and 2)."""
    res = []
    for dt, n in ((0.02, 300), (0.01, 600)):
        g, st, (u, v, p), (u0, v0), (fu, fv), A = steady_forced_channel("chorin", dt, n)
        b = ControlBox(g, 0.6, 1.8, 0.7).balance(u, v, p, st.Re, A=A, fu=fu, fv=fv,
                                                 u_prev=u0, v_prev=v0, dt=st.dt)
        res.append(np.abs(b.residual).max() / np.abs(b.force).max())
    assert 1.6 < res[0] / res[1] < 2.4, res


def test_box_must_fit():
    g = MACGrid(2.0, 1.0, 40, 20)
    with pytest.raises(ValueError):
        ControlBox(g, 0.0, 1.0, 0.5)
    with pytest.raises(ValueError):
        ControlBox(g, 0.5, 1.0, 1.0)


def test_transmitted_load_is_the_balance_on_its_window():
    """TransmittedLoad reads only its box's window of the grid vectors; its load is the
    whole-field balance's contour + driving + wall beside the feet, with the pressure
    relative to the wall's at the box's corners -- and the force the bump puts in, less
    what the wall under the 'feet' takes."""
    from clot_petsc.fluid.traction import TransmittedLoad
    g, st, (u, v, p), _, (fu, fv), A = steady_forced_channel("chorin", 0.01, 600)
    probe = TransmittedLoad(g, (0.9, 1.5, 0.5), [(1.0, 1.3)], 0.1, st.Re, st.dt,
                            scheme="chorin")
    load, feet = probe(st.u, st.v, st.p, A)
    box = probe.box
    xc = (np.arange(g.nx) + 0.5) * g.hx
    a, b = box.i0, box.i1 - 1
    slope = (p[0, b] - p[0, a]) / (xc[b] - xc[a])
    pr = p - (p[0, a] + slope * (xc - xc[a]))[None, :]
    bal = box.balance(u, v, pr, st.Re, A=A - slope, fu=fu, fv=fv,
                      viscous_on=chorin_viscous_operand(g, u, v, p, st.dt))
    under = bal.wall_between(1.0, 1.3)
    assert np.allclose(load, bal.contour + bal.body + bal.wall - under, rtol=1e-12)
    assert np.allclose(feet, -under, rtol=1e-12)
    # steady: the load is the force put in plus what the wall under the feet takes
    assert np.allclose(load, -(bal.force + under), atol=1e-8)
