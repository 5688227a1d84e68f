"""One-dimensional immersed-boundary delta kernels phi(r): the Python reference.

The discrete delta on the (possibly non-square) MAC cells is the tensor product

    delta_h(x, y) = phi(x / hx) phi(y / hy) / (hx hy)

(docs/model.md, 'Immersed boundary').  The functions here are vectorised numpy versions written for
clarity; the spreading and interpolation loops use the C versions in
``csrc/ib_transfer.pyx``, which the tests check against these.  Each kernel carries an
integer ``kid`` that selects its C twin; ``clot_petsc._ib_transfer.KERNEL_IDS`` must agree.

Moment conditions (sums over all integers i, for every real r; Peskin 2002, section 6):

* zeroth      sum phi(r - i) = 1                    (every kernel here)
* even-odd    sum over even i = sum over odd i = 1/2 (no checkerboard forcing)
* first       sum (r - i) phi(r - i) = 0            (linear fields interpolated exactly,
                                                     spread force has the right centroid)
* second      sum (r - i)^2 phi(r - i) = K          (constant K)
* third       sum (r - i)^3 phi(r - i) = 0
* squares     sum phi(r - i)^2 = C                  (constant C: approximate translation
                                                     invariance of the spread/interp pair)

Which kernel holds which is recorded on each :class:`Kernel` and asserted both ways by
``tests/test_ib_kernels.py`` (a property marked absent is checked to be really absent).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from ..errors import SceneError

#: K of the Bao-Kaye-Peskin 6-point kernel: the value that makes phi three times
#: continuously differentiable (and the smallest that keeps it non-negative).
K6 = 59.0 / 60.0 - np.sqrt(29.0) / 20.0


@dataclass(frozen=True)
class Kernel:
    """A 1-D delta kernel and the moment conditions it satisfies.

    Attributes
    ----------
    name : str
        Registry key (scene value).
    support : float
        Half-width in cells: phi(r) = 0 for |r| >= support.
    kid : int
        Identifier of the C implementation in ``clot_petsc._ib_transfer``.
    phi : callable
        Vectorised ``phi(r) -> ndarray``.
    even_odd : bool
        Even and odd grid points each receive weight 1/2.
    first_moment : bool
        sum (r - i) phi(r - i) = 0 exactly.
    second_moment : float or None
        Constant value of the second moment, None where it varies with r.
    third_moment : bool
        sum (r - i)^3 phi(r - i) = 0 exactly.
    sum_squares : float or None
        Constant value of sum phi(r - i)^2, None where it varies with r.
    description : str
        One line: origin and why one would choose it.
    """

    name: str
    support: float
    kid: int
    phi: Callable[[np.ndarray], np.ndarray]
    even_odd: bool
    first_moment: bool
    second_moment: Optional[float]
    third_moment: bool
    sum_squares: Optional[float]
    description: str

    @property
    def npoints(self):
        """Grid points per direction that can carry weight (2 * support)."""
        return int(round(2 * self.support))

    def __call__(self, r):
        return self.phi(r)


# ---------------------------------------------------------------------------- kernels
def phi_hat2(r):
    """Linear hat, 1 - |r| for |r| < 1: bilinear interpolation, cheapest, not smooth."""
    a = np.abs(np.asarray(r, dtype=float))
    return np.where(a < 1.0, 1.0 - a, 0.0)


def phi_roma3(r):
    """Roma, Peskin & Berger (1999) 3-point kernel, support 1.5."""
    a = np.abs(np.asarray(r, dtype=float))
    q = 1.0 - a
    inner = (1.0 + np.sqrt(np.maximum(1.0 - 3.0 * a * a, 0.0))) / 3.0
    outer = (5.0 - 3.0 * a - np.sqrt(np.maximum(1.0 - 3.0 * q * q, 0.0))) / 6.0
    return np.where(a <= 0.5, inner, np.where(a < 1.5, outer, 0.0))


def phi_peskin4(r):
    """Peskin's (2002) 4-point kernel, support 2 (the thesis's, section 3.2.1)."""
    a = np.abs(np.asarray(r, dtype=float))
    inner = (3.0 - 2.0 * a + np.sqrt(np.maximum(1.0 + 4.0 * a - 4.0 * a * a, 0.0))) / 8.0
    outer = (5.0 - 2.0 * a - np.sqrt(np.maximum(-7.0 + 12.0 * a - 4.0 * a * a, 0.0))) / 8.0
    return np.where(a <= 1.0, inner, np.where(a < 2.0, outer, 0.0))


def phi_cosine4(r):
    """Peskin's cosine kernel (1 + cos(pi r / 2)) / 4 for |r| < 2, support 2."""
    a = np.abs(np.asarray(r, dtype=float))
    return np.where(a < 2.0, 0.25 * (1.0 + np.cos(0.5 * np.pi * a)), 0.0)


def _peskin6_left(t, K=K6):
    """phi(t - 3) for t in [0, 1]: the root of the sum-of-squares quadratic.

    With w_m = phi(t - m), m = -2..3, the zeroth, even-odd, first, second (= K) and
    third moment conditions are linear and leave one free weight a = w_3; the
    sum-of-squares condition is then 28 a^2 + beta a + gamma = 0 (C chosen so that
    phi(-3) = 0).  The root with a(0) = 0 is taken in the form that does not cancel:
    -2 gamma / (beta + sqrt(D)) where beta > 0, (sqrt(D) - beta) / 56 elsewhere.
    """
    t2 = t * t
    beta = 9.0 / 4.0 - 1.5 * (K + t2) + (22.0 / 3.0 - 7.0 * K) * t - (7.0 / 3.0) * t2 * t
    gamma = (t2 * (161.0 / 288.0 - 59.0 / 48.0 * K + 5.0 / 8.0 * K * K)
             + t2 * t2 * (-109.0 / 288.0 + 5.0 / 12.0 * K) + (5.0 / 72.0) * t2 * t2 * t2)
    sq = np.sqrt(np.maximum(beta * beta - 112.0 * gamma, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        stable_pos = -2.0 * gamma / (beta + sq)
    return np.where(beta > 0.0, stable_pos, (sq - beta) / 56.0)


def phi_peskin6(r):
    """Bao, Kaye & Peskin (2016) 6-point kernel, C^3, support 3 (arXiv:1505.07529).

    For r in (m, m + 1], m = -3..2, write t = r - m in (0, 1]; then phi(r) = w_{-m}(t)
    where w_m(t) = phi(t - m) are the six weights solved from the moment conditions
    (see :func:`_peskin6_left`), with K = K6.
    """
    r = np.asarray(r, dtype=float)
    inside = np.abs(r) < 3.0
    rr = np.where(inside, r, 0.0)
    m = np.ceil(rr) - 1.0
    t = rr - m
    a = _peskin6_left(t)
    K = K6
    t2, t3 = t * t, t * t * t
    w = {  # w[m] = phi(t - m); derived with sympy from the five linear conditions
        3: a,
        2: a * -3.0 + K * t / 4.0 + K / 8.0 + t3 / 12.0 + t2 / 8.0 - t / 12.0 - 1.0 / 16.0,
        1: a * 2.0 - K * t / 2.0 - t3 / 6.0 + 2.0 * t / 3.0 + 0.25,
        0: a * 2.0 - K / 4.0 - t2 / 4.0 + 5.0 / 8.0,
        -1: a * -3.0 + K * t / 2.0 + t3 / 6.0 - 2.0 * t / 3.0 + 0.25,
        -2: a - K * t / 4.0 + K / 8.0 - t3 / 12.0 + t2 / 8.0 + t / 12.0 - 1.0 / 16.0,
    }
    phi = np.select([m == -mm for mm in w], list(w.values()), 0.0)
    return np.where(inside, phi, 0.0)


# ---------------------------------------------------------------------------- registry
KERNELS = {
    k.name: k
    for k in (
        Kernel("hat2", 1.0, 1, phi_hat2, even_odd=False, first_moment=True,
               second_moment=None, third_moment=False, sum_squares=None,
               description="linear hat = bilinear weights; cheapest, only C^0"),
        Kernel("roma3", 1.5, 2, phi_roma3, even_odd=False, first_moment=True,
               second_moment=None, third_moment=False, sum_squares=0.5,
               description="Roma et al. 1999 3-point; narrow, for staggered grids"),
        Kernel("peskin4", 2.0, 3, phi_peskin4, even_odd=True, first_moment=True,
               second_moment=None, third_moment=False, sum_squares=3.0 / 8.0,
               description="Peskin 2002 4-point; the thesis's kernel, the default"),
        Kernel("cosine4", 2.0, 4, phi_cosine4, even_odd=True, first_moment=False,
               second_moment=None, third_moment=False, sum_squares=3.0 / 8.0,
               description="Peskin's cosine 4-point; smooth, first moment only approximate"),
        Kernel("peskin6", 3.0, 5, phi_peskin6, even_odd=True, first_moment=True,
               second_moment=K6, third_moment=True,
               sum_squares=3.0 * K6 * K6 / 32.0 - 11.0 * K6 / 32.0 + 67.0 / 128.0,
               description="Bao-Kaye-Peskin 2016 6-point; C^3, best translation invariance"),
    )
}

#: Largest support half-width of any registered kernel; the DMDA stencil width (3) must
#: cover it for a rank's owned markers to spread into its ghosted local array.
MAX_SUPPORT = max(k.support for k in KERNELS.values())


def get_kernel(name):
    """Return the registered :class:`Kernel` called ``name``.

    Raises
    ------
    SceneError
        If ``name`` is not registered; the message lists the allowed names.
    """
    try:
        return KERNELS[name]
    except (KeyError, TypeError):
        allowed = ", ".join(sorted(KERNELS))
        raise SceneError(f"unknown delta kernel {name!r}; allowed: {allowed}") from None


def delta_2d(kernel, dx, dy, hx, hy):
    """The 2-D discrete delta phi(dx/hx) phi(dy/hy) / (hx hy) (reference, for tests).

    Parameters
    ----------
    kernel : Kernel or str
    dx, dy : array_like
        Offsets from the marker to the grid point.
    hx, hy : float
        Cell sizes.
    """
    k = get_kernel(kernel) if isinstance(kernel, str) else kernel
    return k.phi(np.asarray(dx) / hx) * k.phi(np.asarray(dy) / hy) / (hx * hy)
