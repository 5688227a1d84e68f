"""Units: the thesis's Table 4.I from the physical data (MODEL.md section 5)."""
import math

import numpy as np
import pytest

from clot_petsc.errors import SceneError
from clot_petsc.units import Scales

# Reynolds number: (kappa*, eta*) as printed in the thesis's Table 4.I
TABLE_4I = {
    444: (0.0002058404, 0.0074002817),
    360: (0.000312025, 0.0090992269),
    346: (0.0003389546, 0.0096200096),
    100: (0.0040578345, 0.0328571656),
}


@pytest.mark.parametrize("Re", sorted(TABLE_4I))
def test_table_4I(Re):
    s = Scales.from_reynolds(Re)
    kappa, eta = TABLE_4I[Re]
    assert s.kappa_star() == pytest.approx(kappa, rel=0.015)
    assert s.eta_star() == pytest.approx(eta, rel=0.015)


def test_exact_rows():
    # MODEL.md: Re = 100 and 444 are reproduced to the thesis's printed digits
    for Re in (100, 444):
        s = Scales.from_reynolds(Re)
        assert s.kappa_star() == pytest.approx(TABLE_4I[Re][0], rel=5e-3)
        assert s.eta_star() == pytest.approx(TABLE_4I[Re][1], rel=1e-4)


def test_scales():
    s = Scales.from_reynolds(346)
    assert s.U_ref == pytest.approx(0.19248, rel=1e-4)
    assert s.L == pytest.approx(2.4316e-3, rel=1e-4)
    assert s.U == pytest.approx(s.U_ref)               # L is defined at Re = 346
    assert s.rho * s.U * s.L / s.mu == pytest.approx(346)
    # L is the same at every Re; U scales with Re
    s2 = Scales.from_reynolds(100)
    assert s2.L == pytest.approx(s.L)
    assert s2.U == pytest.approx(s.U * 100 / 346)
    assert s2.T == pytest.approx(s2.L / s2.U)


def test_factor_and_time():
    s = Scales.from_reynolds(360)
    assert s.kappa_star(1e5) == pytest.approx(1e5 * s.kappa_star())
    assert s.eta_star(1e4) == pytest.approx(1e4 * s.eta_star())
    t = np.array([0.0, 2.0, 7.9])
    np.testing.assert_allclose(s.physical_time(t), t * s.T)
    assert s.physical_length(5.0) == pytest.approx(5 * s.L)
    assert s.physical_velocity(1.0) == pytest.approx(s.U)
    d = s.as_dict(1e5)
    assert d["kappa_star"] == pytest.approx(s.kappa_star(1e5)) and d["Re"] == 360


@pytest.mark.parametrize("bad", [dict(Re=0), dict(Re=-1), dict(Re=100, mu=math.nan),
                                 dict(Re=100, rho=0)])
def test_invalid(bad):
    with pytest.raises(SceneError):
        Scales.from_reynolds(**bad)
