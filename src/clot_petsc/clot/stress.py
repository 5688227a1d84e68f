"""The clot's stress and strain from its bond forces (docs/model.md, 'Stress in the clot').

A bond (i, j) of tension T (the Kelvin--Voigt bracket, spring and dashpot, positive in
tension), length l and vector r = X_j - X_i contributes T r (x) r / l to the network's
virial.  Two stresses are made of it:

* the **mean stress** of the clot, sigma = (1/A) sum_bonds T r (x) r / l over the bonds of
  the anchored pieces and A the area of their surviving triangles (the ``area`` column).
  For a network in equilibrium under forces F_i at its beads this is exactly
  (1/A) sum_i x_i (x) F_i, the mean Cauchy stress of the body those loads act on;
* the **local stress** of each surviving triangle, tau_T = (1/A0_T) sum_{sides} T r (x) r
  / (2 l) over its rest area A0_T: each side counts half, the share of a bond that two
  triangles hold in the interior.  This is the Kirchhoff stress J sigma_T (J = A_T / A0_T:
  the Cauchy stress where the triangle keeps its area, and bounded where a triangle
  flattens).  On a uniformly deformed equilateral lattice every triangle, on the surface
  too, then carries the continuum stress of the lattice's modulus (docs/model.md).

A bond force is a force per unit of out-of-plane depth and the areas are in the plane,
so a force per depth over a length is a force over an area: the stresses are the
Cauchy stress of the slab the network stands for, whatever its depth.  In the solver's
units they are in units of rho U^2, in Pa once multiplied by it.
"""
from __future__ import annotations

import numpy as np

from .. import _bonds

#: the diagnostics columns this module adds, in order (docs/guide.md, diagnostics.csv)
COLUMNS = ("stress_mean_xx_Pa", "stress_mean_yy_Pa", "stress_mean_xy_Pa",
           "stress_mean_von_mises_Pa", "stress_max_principal_Pa", "stress_min_principal_Pa",
           "stress_max_von_mises_Pa", "max_bond_strain")


def bond_dyads(X, bonds, tension):
    """T r (x) r / l of each bond, as (xx, yy, xy) columns (m, 3).

    Parameters
    ----------
    X : (n, 2) float
        Bead positions.
    bonds : (m, 2) int
        Bead pairs.
    tension : (m,) float
        Tension of each bond (positive in tension).
    """
    r = X[bonds[:, 1]] - X[bonds[:, 0]]
    l = np.hypot(r[:, 0], r[:, 1])
    w = np.divide(tension, l, out=np.zeros_like(l), where=l > 0)
    return np.column_stack([w * r[:, 0] * r[:, 0], w * r[:, 1] * r[:, 1],
                            w * r[:, 0] * r[:, 1]])


def virial_stress(X, bonds, tension, area):
    """The mean (virial) stress (xx, yy, xy) of bonds over an area: sum T r (x) r / l / A.

    Returns zeros for a non-positive area.
    """
    if not area > 0 or len(bonds) == 0:
        return np.zeros(3)
    return bond_dyads(X, bonds, tension).sum(axis=0) / area


def rest_areas(L0, tri_bonds):
    """Area of each triangle at its bonds' rest lengths (Heron's formula), (t,)."""
    a, b, c = (L0[tri_bonds[:, k]] for k in range(3))
    s = 0.5 * (a + b + c)
    return np.sqrt(np.clip(s * (s - a) * (s - b) * (s - c), 0.0, None))


def triangle_stresses(X, triangles, tri_bonds, bond_dyad, area=None):
    """Stress (xx, yy, xy) of each triangle: half of each side's T r (x) r / l over the
    triangle's area, (t, 3).

    ``bond_dyad`` is :func:`bond_dyads` of all bonds (indexed by ``tri_bonds``).  ``area``
    (t,): the areas to divide by; default the current (unsigned) ones, which gives the
    Cauchy stress; the rest areas (:func:`rest_areas`) give the Kirchhoff stress J sigma,
    J = A / A_rest, which the diagnostics report.
    """
    if area is None:
        P = X[triangles]
        area = 0.5 * np.abs((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
                            - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    s = bond_dyad[tri_bonds].sum(axis=1)
    A = np.asarray(area, dtype=float)[:, None]
    return np.divide(0.5 * s, A, out=np.zeros_like(s), where=A > 0)


def principal(s):
    """(largest, smallest) principal stresses of (xx, yy, xy) rows (or one row)."""
    s = np.asarray(s, dtype=float)
    c = 0.5 * (s[..., 0] + s[..., 1])
    r = np.hypot(0.5 * (s[..., 0] - s[..., 1]), s[..., 2])
    return c + r, c - r


def von_mises(s):
    """Plane-stress von Mises stress of (xx, yy, xy) rows: the 2-D clot is a slab whose
    faces are free, sigma_zz = 0 (sqrt(s1^2 - s1 s2 + s2^2))."""
    s = np.asarray(s, dtype=float)
    return np.sqrt(np.maximum(s[..., 0] ** 2 - s[..., 0] * s[..., 1] + s[..., 1] ** 2
                              + 3.0 * s[..., 2] ** 2, 0.0))


def anchored_sets(net, frags, tri_alive):
    """The bonds and triangles the stress is taken over: the alive bonds and the
    surviving triangles of the anchored pieces (free pieces are emboli and debris, not
    the clot on the wall).  Changes only with the topology, so made once per topology;
    ``sides`` are the triangles' bonds as positions in ``bonds``, ``rest_area`` their
    rest areas."""
    anchored = frags.anchored[frags.labels]
    bonds = np.flatnonzero(net.alive & anchored[net.bonds[:, 0]])
    tri = np.flatnonzero(tri_alive)
    tri = tri[anchored[net.triangles[tri, 0]]]
    where = np.full(net.n_bonds, -1, dtype=np.int64)
    where[bonds] = np.arange(bonds.size)
    return dict(bonds=bonds, pairs=np.ascontiguousarray(net.bonds[bonds]), L0=net.L0[bonds],
                sides=where[net.tri_bonds[tri]], rest_area=rest_areas(net.L0, net.tri_bonds[tri]))


def columns(net, tension, sets, area, stress_scale):
    """The stress and strain columns of one step (:data:`COLUMNS`).

    The mean stress is :func:`virial_stress` (Cauchy, over the current area); the local
    extremes are those of :func:`triangle_stresses` over the rest areas (Kirchhoff).  A
    triangle's Cauchy stress grows without bound as a triangle flattens (three bonds
    nearly in line hold finite forces over a vanishing area: the springs have no areal
    stiffness of their own), which a Kirchhoff stress does not; where a triangle keeps its
    area the two agree.

    Parameters
    ----------
    net : Network
        Positions.
    tension : (m,) float
        Tension of every bond (0 for dead ones), dimensionless.
    sets : dict
        :func:`anchored_sets`.
    area : float
        Current area of the anchored triangles (dimensionless).
    stress_scale : float
        Pa per unit of dimensionless stress: rho U^2.
    """
    if not sets["bonds"].size:
        return dict.fromkeys(COLUMNS, 0.0)
    # (one pass of clot_petsc._bonds.stress_sums: the arithmetic of bond_dyads,
    # triangle_stresses over the rest areas, principal and von_mises)
    sxx, syy, sxy, smax, smin, vmax, strain = _bonds.stress_sums(
        net.X, sets["pairs"], np.ascontiguousarray(tension[sets["bonds"]]), sets["L0"],
        sets["sides"], sets["rest_area"])
    m = np.array([sxx, syy, sxy]) / area if area > 0 else np.zeros(3)
    k = float(stress_scale)
    return dict(zip(COLUMNS, (m[0] * k, m[1] * k, m[2] * k, float(von_mises(m)) * k,
                              smax * k, smin * k, vmax * k, strain)))


def summary(history):
    """The largest stresses and bond strain over a run's diagnostics (for summary.json):
    ``max_stress_von_mises_Pa``, ``max_stress_principal_Pa``,
    ``max_mean_stress_von_mises_Pa``, ``max_bond_strain``."""
    def peak(col):
        return max((float(r[col]) for r in history if col in r), default=0.0)
    return dict(max_stress_von_mises_Pa=peak("stress_max_von_mises_Pa"),
                max_stress_principal_Pa=peak("stress_max_principal_Pa"),
                max_mean_stress_von_mises_Pa=peak("stress_mean_von_mises_Pa"),
                max_bond_strain=peak("max_bond_strain"))
