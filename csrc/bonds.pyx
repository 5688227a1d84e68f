# cython: language_level=3
"""Kelvin-Voigt bond forces, their Jacobian blocks and stretches (docs/model.md, 'Clot');
the per-step network passes built on them (equilibrium residual, snapping, clot area).

For a bond (i, j) with r = X[j] - X[i], l = |r|, rest length L0 and previous length lprev,

    T = kappa (l - L0) + eta (l - lprev) / dt        (thesis eq. 2.2.13)
    F_on_i = T r / l,    F_on_j = -F_on_i

T > 0 pulls the two beads together.  With ``tension_only`` the *whole* bracket is clipped,
T <- max(T, 0): a bond never pushes, neither through its spring (compressed) nor through
its dashpot (a stretched bond shortening fast); its Jacobian is then zero too.

The Jacobian block of one bond is K = dF_on_i / dX_j
(= dF_on_j / dX_i = -dF_on_i / dX_i = -dF_on_j / dX_j):

    K = (kappa + eta/dt) r r^T / l^2 + (T / l) (I - r r^T / l^2)

Why Cython: these loops run over every bond in every Newton iteration of every step.
Index arrays are int64 and the alive flags uint8 (pass ``alive.view(np.uint8)``): the
buffer formats of numpy's bool and of a platform ``long`` are not portable across
Cython 0.29 / 3 and numpy 1 / 2.
"""
import numpy as np
from libc.math cimport sqrt
from libc.stdint cimport int32_t, int64_t, uint8_t
from petsc4py.PETSc cimport SNES, Vec, PetscSNES, PetscVec
from petsc_capi cimport (PetscErrorCode, PetscInt, PETSC_ERR_ARG_SIZ, PETSC_ERR_USER,
                         SNESConvergedReason, SNESGetConvergedReason,
                         SNESGetFunctionNorm, SNESGetIterationNumber,
                         SNESSetFunction, SNESSetInitialFunction, VecGetArray, VecGetArrayRead,
                         VecGetLocalSize, VecNorm, VecRestoreArray, VecRestoreArrayRead,
                         NORM_2, check)

cdef extern from "petscsnes.h" nogil:
    # (the Jacobian lag of InteriorResidual's SNES: not in petsc4py 3.18)
    ctypedef enum PetscBool:
        PETSC_FALSE
        PETSC_TRUE
    PetscErrorCode SNESSetLagJacobian(PetscSNES, PetscInt)
    PetscErrorCode SNESGetLagJacobian(PetscSNES, PetscInt*)
    PetscErrorCode SNESSetLagJacobianPersists(PetscSNES, PetscBool)


cdef Py_ssize_t _check(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                       const double[::1] L0, Py_ssize_t nother) except -1:
    """Validate shapes and bond indices; return the number of bonds."""
    cdef Py_ssize_t m = bonds.shape[0], n = X.shape[0], k
    if X.shape[1] != 2 or bonds.shape[1] != 2:
        raise ValueError("bonds: X must be (n, 2) and bonds (m, 2)")
    if L0.shape[0] != m or (nother >= 0 and nother != m):
        raise ValueError(f"bonds: per-bond arrays must have length {m}")
    for k in range(m):
        if bonds[k, 0] < 0 or bonds[k, 0] >= n or bonds[k, 1] < 0 or bonds[k, 1] >= n:
            raise IndexError(f"bonds: bond {k} refers to a bead outside 0..{n - 1}")
    return m


cdef inline double _bracket(double l, double L0, double lprev, double kappa,
                            double eta_dt, bint tension_only) noexcept nogil:
    cdef double T = kappa * (l - L0) + eta_dt * (l - lprev)
    if tension_only and T < 0.0:
        return 0.0
    return T


cdef inline double _bond_vector(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                                Py_ssize_t k, double* rx, double* ry) noexcept nogil:
    """r = X[j] - X[i] of bond k = (i, j) into (rx, ry); returns |r|."""
    cdef Py_ssize_t i = bonds[k, 0], j = bonds[k, 1]
    rx[0] = X[j, 0] - X[i, 0]
    ry[0] = X[j, 1] - X[i, 1]
    return sqrt(rx[0] * rx[0] + ry[0] * ry[0])


cdef inline int _add_bond_force(const double[:, ::1] X, Py_ssize_t i, Py_ssize_t j,
                                double L0, double lprev, double kappa, double eta_dt,
                                bint tension_only, double scale, double[:, ::1] F,
                                double* T) noexcept nogil:
    """Add bond (i, j)'s Kelvin-Voigt force to F[i] and F[j]; its bracket into T[0].

    The one per-bond formula of :func:`bond_forces` and :class:`InteriorResidual`.
    Returns 1 for a zero-length bond (no direction; nothing added), else 0.
    """
    cdef double rx = X[j, 0] - X[i, 0], ry = X[j, 1] - X[i, 1]
    cdef double l = sqrt(rx * rx + ry * ry), t
    if l == 0.0:
        return 1
    t = _bracket(l, L0, lprev, kappa, eta_dt, tension_only) * scale
    T[0] = t
    t = t / l
    F[i, 0] += t * rx
    F[i, 1] += t * ry
    F[j, 0] -= t * rx
    F[j, 1] -= t * ry
    return 0


def bond_lengths(const double[:, ::1] X, const int64_t[:, ::1] bonds, double[::1] out):
    """Write |X[j] - X[i]| of every bond into ``out`` (m,)."""
    cdef Py_ssize_t m = _check(X, bonds, out, -1), k
    cdef double rx, ry
    with nogil:
        for k in range(m):
            out[k] = _bond_vector(X, bonds, k, &rx, &ry)


def bond_stretch(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                 const double[::1] L0, double[::1] out):
    """Write the stretch l / L0 of every bond (alive or not) into ``out`` (m,)."""
    cdef Py_ssize_t m = _check(X, bonds, L0, out.shape[0]), k
    cdef double rx, ry
    with nogil:
        for k in range(m):
            out[k] = _bond_vector(X, bonds, k, &rx, &ry) / L0[k]


def bond_forces(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                const double[::1] L0, const double[::1] lprev, const uint8_t[::1] alive,
                double kappa, double eta, double dt, bint tension_only,
                double[:, ::1] F, double[::1] T, const double[::1] scale=None):
    """Accumulate the Kelvin-Voigt forces of the alive bonds into ``F``.

    Parameters
    ----------
    X : (n, 2) float64
        Bead positions.
    bonds : (m, 2) int64
        Bead indices of each bond.
    L0, lprev : (m,) float64
        Rest lengths and lengths at the previous time step.
    alive : (m,) uint8
        Nonzero for bonds that still act.
    kappa, eta, dt : float
        Spring constant, viscous coefficient, time step (dt > 0).
    tension_only : bool
        Clip the bracket at zero (see the module docstring).
    F : (n, 2) float64
        Per-bead forces, *added to* (zero it first for a fresh sum).
    T : (m,) float64
        Output: the bracket applied by each bond (0 for dead bonds).
    scale : (m,) float64, optional
        Per-bond factor on kappa and eta (the integrity of a bond under lysis).

    Raises
    ------
    ValueError
        On bad shapes, dt <= 0, or an alive bond of zero length (no direction).
    """
    cdef Py_ssize_t m = _check(X, bonds, L0, lprev.shape[0]), k
    cdef Py_ssize_t bad = -1
    cdef double eta_dt
    if alive.shape[0] != m or T.shape[0] != m or F.shape[0] != X.shape[0] or F.shape[1] != 2:
        raise ValueError("bond_forces: alive/T must be (m,) and F (n, 2)")
    cdef bint scaled = scale is not None
    if scaled and scale.shape[0] != m:
        raise ValueError("bond_forces: scale must be (m,)")
    if not dt > 0.0:
        raise ValueError(f"bond_forces: dt must be positive, got {dt}")
    eta_dt = eta / dt
    with nogil:
        for k in range(m):
            T[k] = 0.0
            if not alive[k]:
                continue
            if _add_bond_force(X, bonds[k, 0], bonds[k, 1], L0[k], lprev[k], kappa, eta_dt,
                               tension_only, scale[k] if scaled else 1.0, F, &T[k]):
                bad = k
                break
    if bad >= 0:
        raise ValueError(f"bond_forces: bond {bad} has zero length (beads coincide)")


def bond_jacobian(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                  const double[::1] L0, const double[::1] lprev, const uint8_t[::1] alive,
                  double kappa, double eta, double dt, bint tension_only,
                  double[:, :, ::1] K, const double[::1] scale=None):
    """Write the 2x2 block K = dF_on_i / dX_j of every bond into ``K`` (m, 2, 2).

    Dead bonds, and bonds clipped by ``tension_only``, get K = 0.  Arguments as in
    :func:`bond_forces`; raises ValueError likewise.
    """
    cdef Py_ssize_t m = _check(X, bonds, L0, lprev.shape[0]), k
    cdef Py_ssize_t bad = -1
    cdef double rx, ry, l, t, eta_dt, ex, ey, a, b
    if alive.shape[0] != m or K.shape[0] != m or K.shape[1] != 2 or K.shape[2] != 2:
        raise ValueError("bond_jacobian: alive must be (m,) and K (m, 2, 2)")
    cdef bint scaled = scale is not None
    cdef double sk = 1.0
    if scaled and scale.shape[0] != m:
        raise ValueError("bond_jacobian: scale must be (m,)")
    if not dt > 0.0:
        raise ValueError(f"bond_jacobian: dt must be positive, got {dt}")
    eta_dt = eta / dt
    with nogil:
        for k in range(m):
            K[k, 0, 0] = 0.0
            K[k, 0, 1] = 0.0
            K[k, 1, 0] = 0.0
            K[k, 1, 1] = 0.0
            if not alive[k]:
                continue
            l = _bond_vector(X, bonds, k, &rx, &ry)
            if l == 0.0:
                bad = k
                break
            t = kappa * (l - L0[k]) + eta_dt * (l - lprev[k])
            if tension_only and t < 0.0:
                continue
            ex = rx / l
            ey = ry / l
            if scaled:
                sk = scale[k]
            a = sk * (kappa + eta_dt)   # dT/dl: along the bond
            b = sk * t / l              # geometric stiffness: across the bond
            K[k, 0, 0] = a * ex * ex + b * (1.0 - ex * ex)
            K[k, 0, 1] = (a - b) * ex * ey
            K[k, 1, 0] = (a - b) * ex * ey
            K[k, 1, 1] = a * ey * ey + b * (1.0 - ey * ey)
    if bad >= 0:
        raise ValueError(f"bond_jacobian: bond {bad} has zero length (beads coincide)")


def snap_bonds(const double[:, ::1] X, const int64_t[:, ::1] bonds, const double[::1] L0,
               uint8_t[::1] alive, double ratio, int64_t[::1] snapped):
    """Kill every alive bond with l / L0 >= ratio; write their indices, return how many.

    ``snapped`` must hold m entries; the first (returned count) are the bonds killed, in
    increasing order.  Same test as ``BondLaw.snap`` (stretch >= ratio), without its
    temporaries (the test runs every step).
    """
    cdef Py_ssize_t m = _check(X, bonds, L0, alive.shape[0]), k, c = 0
    cdef double rx, ry
    if snapped.shape[0] < m:
        raise ValueError("snap_bonds: snapped must hold one entry per bond")
    with nogil:
        for k in range(m):
            if not alive[k]:
                continue
            if _bond_vector(X, bonds, k, &rx, &ry) / L0[k] >= ratio:
                alive[k] = 0
                snapped[c] = k
                c += 1
    return c


cdef Py_ssize_t _spring_pass(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                             const double[::1] L0, uint8_t* alive, double ratio,
                             int64_t* snapped, Py_ssize_t* nsnapped, double kappa,
                             bint tension_only, double[:, ::1] F, double[::1] lengths,
                             const double* scale) noexcept nogil:
    """One pass over the bonds: every length into ``lengths``; each alive bond with
    l / L0 >= ratio killed (alive[k] = 0) and listed in ``snapped`` (``nsnapped``
    counts them; no test where ``snapped`` is NULL); the spring forces of the others, their dashpots at rest (the bracket
    of _add_bond_force with lprev = l: its dashpot term is 0; times scale[k] unless
    ``scale`` is NULL), summed into F (zeroed first) in bond order.  Returns the first
    alive bond of zero length that did not snap (F then lacks it and the bonds after
    it), or -1."""
    cdef Py_ssize_t m = lengths.shape[0], k, i, j, bad = -1
    cdef double rx, ry, l, t
    F[:, :] = 0.0
    for k in range(m):
        l = _bond_vector(X, bonds, k, &rx, &ry)
        lengths[k] = l
        if not alive[k]:
            continue
        if snapped != NULL and l / L0[k] >= ratio:    # (snap_bonds's test)
            alive[k] = 0
            snapped[nsnapped[0]] = k
            nsnapped[0] += 1
            continue
        if bad >= 0:
            continue
        if l == 0.0:
            bad = k
            continue
        t = _bracket(l, L0[k], l, kappa, 0.0, tension_only) * (scale[k] if scale != NULL
                                                                else 1.0)
        t = t / l
        i, j = bonds[k, 0], bonds[k, 1]
        F[i, 0] += t * rx
        F[i, 1] += t * ry
        F[j, 0] -= t * rx
        F[j, 1] -= t * ry
    return bad


def snap_spring_forces(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                       const double[::1] L0, uint8_t[::1] alive, double ratio,
                       int64_t[::1] snapped, double kappa, bint tension_only,
                       double[:, ::1] F, double[::1] lengths,
                       const double[::1] scale=None):
    """:func:`snap_bonds`, then :func:`spring_forces` at the same positions, in one pass.

    The end of a step tests every bond for snapping at the new positions, and the next
    step starts with the spring forces and lengths at those same positions: one pass
    over the bonds serves both (a pass of the thesis clot's 921 bonds cost ~8 us inside
    the time step).  ``snapped``, the count returned, ``lengths`` and ``F`` are exactly
    those of the two calls in turn -- the bonds that snap contribute no force, the sums
    run in the same order -- except where an alive bond that did not snap has zero
    length: ``F`` is then not complete, and the second number returned is that bond
    (-1 otherwise), for the caller to report as :func:`spring_forces` does.

    Returns
    -------
    (int, int)
        Bonds snapped (their indices are the first entries of ``snapped``); the first
        alive bond of zero length, or -1.
    """
    cdef Py_ssize_t m = _check(X, bonds, L0, alive.shape[0]), c = 0
    cdef Py_ssize_t bad = -1
    cdef bint scaled = scale is not None
    if snapped.shape[0] < m or lengths.shape[0] != m:
        raise ValueError("snap_spring_forces: snapped and lengths must hold one entry "
                         "per bond")
    if F.shape[0] != X.shape[0] or F.shape[1] != 2:
        raise ValueError("snap_spring_forces: F must be (n, 2)")
    if scaled and scale.shape[0] != m:
        raise ValueError("snap_spring_forces: scale must be (m,)")
    with nogil:
        bad = _spring_pass(X, bonds, L0, &alive[0] if m else NULL, ratio,
                           &snapped[0] if m else NULL, &c, kappa, tension_only, F, lengths,
                           &scale[0] if scaled and m else NULL)
    return c, bad


def triangle_area_sum(const double[:, ::1] X, const int64_t[:, ::1] tri):
    """Sum of the signed areas of the triangles ``tri`` (k, 3) at positions X.

    The clot-area diagnostic, every step: a gather of (k, 3, 2) corners and six array
    expressions in numpy cost ~50 us for the thesis clot; this is one loop.
    """
    cdef Py_ssize_t k, a, b, c, n = X.shape[0]
    cdef double s = 0.0
    if tri.shape[1] != 3 or X.shape[1] != 2:
        raise ValueError("triangle_area_sum: X must be (n, 2) and tri (k, 3)")
    for k in range(tri.shape[0]):
        a, b, c = tri[k, 0], tri[k, 1], tri[k, 2]
        if a < 0 or a >= n or b < 0 or b >= n or c < 0 or c >= n:
            raise ValueError(f"triangle_area_sum: triangle {k} indexes a bead out of range")
        s += (X[b, 0] - X[a, 0]) * (X[c, 1] - X[a, 1]) - (X[b, 1] - X[a, 1]) * (X[c, 0] - X[a, 0])
    return 0.5 * s


def stress_sums(const double[:, ::1] X, const int64_t[:, ::1] pairs,
                const double[::1] tension, const double[::1] L0,
                const int64_t[:, ::1] sides, const double[::1] rest_area):
    """The stress diagnostics' reductions in one pass (clot_petsc.clot.stress.columns).

    Returns (sxx, syy, sxy, smax, smin, vmax, strain): the sums over the bonds ``pairs``
    (m, 2) of T r (x) r / l (T = ``tension``); the largest and smallest principal and the
    largest von Mises stress of the triangles whose sides are the rows of ``sides``
    (t, 3: positions in ``pairs``), each half its sides' dyads over its ``rest_area``
    (0 where that is not positive; 0, 0, 0 for no triangle); and the largest l / L0 - 1.

    Why by hand: every step, over every bond and triangle of the clot; the numpy version
    (stress.bond_dyads, triangle_stresses, principal, von_mises) makes a dozen passes and
    temporaries of the bonds' and triangles' size, several times the cost of one pass
    that reads each bond and triangle once.  The same arithmetic term for term, so the
    same values to round-off.
    """
    cdef Py_ssize_t m = pairs.shape[0], t = sides.shape[0], n = X.shape[0], k, q, a, b
    cdef double rx, ry, l, w, sxx = 0.0, syy = 0.0, sxy = 0.0, strain = -1.0
    cdef double txx, tyy, txy, A, c, r, s1, s2, vm
    cdef double smax = -1e300, smin = 1e300, vmax = 0.0
    if pairs.shape[1] != 2 or tension.shape[0] != m or L0.shape[0] != m \
            or sides.shape[1] != 3 or rest_area.shape[0] != t:
        raise ValueError("stress_sums: inconsistent shapes")
    for k in range(m):
        if pairs[k, 0] < 0 or pairs[k, 0] >= n or pairs[k, 1] < 0 or pairs[k, 1] >= n:
            raise ValueError(f"stress_sums: bond {k} indexes a bead out of range")
    for k in range(t):
        for q in range(3):
            if sides[k, q] < 0 or sides[k, q] >= m:
                raise ValueError(f"stress_sums: triangle {k} indexes a bond out of range")
    dy = np.empty((m, 3))
    cdef double[:, ::1] d = dy
    with nogil:
        for k in range(m):
            a, b = pairs[k, 0], pairs[k, 1]
            rx = X[b, 0] - X[a, 0]
            ry = X[b, 1] - X[a, 1]
            l = sqrt(rx * rx + ry * ry)
            w = tension[k] / l if l > 0 else 0.0
            d[k, 0] = w * rx * rx
            d[k, 1] = w * ry * ry
            d[k, 2] = w * rx * ry
            sxx = sxx + d[k, 0]
            syy = syy + d[k, 1]
            sxy = sxy + d[k, 2]
            if l / L0[k] - 1.0 > strain:
                strain = l / L0[k] - 1.0
        for k in range(t):
            txx = d[sides[k, 0], 0] + d[sides[k, 1], 0] + d[sides[k, 2], 0]
            tyy = d[sides[k, 0], 1] + d[sides[k, 1], 1] + d[sides[k, 2], 1]
            txy = d[sides[k, 0], 2] + d[sides[k, 1], 2] + d[sides[k, 2], 2]
            A = rest_area[k]
            if A > 0:
                txx = 0.5 * txx / A
                tyy = 0.5 * tyy / A
                txy = 0.5 * txy / A
            else:
                txx = tyy = txy = 0.0
            c = 0.5 * (txx + tyy)
            r = sqrt(0.25 * (txx - tyy) * (txx - tyy) + txy * txy)
            s1, s2 = c + r, c - r
            if s1 > smax:
                smax = s1
            if s2 < smin:
                smin = s2
            vm = txx * txx - txx * tyy + tyy * tyy + 3.0 * txy * txy
            vm = sqrt(vm) if vm > 0 else 0.0
            if vm > vmax:
                vmax = vm
    if t == 0:
        smax = smin = vmax = 0.0
    return sxx, syy, sxy, smax, smin, vmax, strain


cdef bint _bonds_in_range(const int64_t[::1] idx, const int64_t[:, ::1] bonds,
                          Py_ssize_t n) noexcept nogil:
    """Whether every bond idx[q] exists and both its beads lie in 0..n-1."""
    cdef Py_ssize_t q, k, m = bonds.shape[0]
    for q in range(idx.shape[0]):
        k = idx[q]
        if k < 0 or k >= m or bonds[k, 0] < 0 or bonds[k, 0] >= n or bonds[k, 1] < 0 \
                or bonds[k, 1] >= n:
            return False
    return True


def network_diagnostics(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                        const double[::1] L0, const double[::1] lprev,
                        const int64_t[::1] alive_idx, const int64_t[::1] anchor_bonds,
                        const uint8_t[::1] is_anchor, const int64_t[::1] edges,
                        double kappa, double eta, double dt, bint tension_only,
                        const double[::1] scale, const double[:, ::1] X0,
                        const double[:, ::1] X1, const double[:, ::1] Fm):
    """The per-step bond diagnostics of a clot in one pass over the bonds that matter.

    Parameters
    ----------
    X : (n, 2) float64
        Bead positions.
    bonds, L0, lprev : (m, 2) int64, (m,), (m,)
        As for :func:`bond_forces`.
    alive_idx : (a,) int64
        The alive bonds (their largest stretch is reported).
    anchor_bonds : (b,) int64
        The alive bonds with an anchor bead at one end or both.
    is_anchor : (n,) uint8
        1 for anchor beads.
    edges : (e,) int64
        The boundary edges (bonds) whose largest length is reported.
    kappa, eta, dt, tension_only, scale
        The bond law, as for :func:`bond_forces` (scale None: all 1).
    X0, X1 : (nb, 2) float64
        The moving beads' positions at the start and the end of the step.
    Fm : (nb, 2) float64
        The force the moving beads applied to the fluid in the step.

    Returns
    -------
    (max_stretch, max_edge_length, adhesion_x, adhesion_y, mean_speed, force_x, force_y)
        max l / L0 over ``alive_idx`` (0 if none); max l over ``edges`` (0 if none); the
        net Kelvin-Voigt force of the bonds on the anchor beads (what the wall holds),
        the sum ``bond_forces(...)[anchors].sum(axis=0)`` up to summation order; the mean
        of |X1 - X0| / dt (0 without moving beads); the sum of Fm.

    Why one kernel: the diagnostics run every step, and the numpy version (all bond
    forces and lengths, then four gathers and reductions) cost more than the flow's
    velocity correction at 250x50.  Zero-length bonds add no force here (the force
    kernels raise on them; a diagnostic must not).
    """
    cdef Py_ssize_t n = X.shape[0], m = bonds.shape[0], q, k, i, j
    cdef double rx, ry, l, s, smax = 0.0, emax = 0.0, fx = 0.0, fy = 0.0, t
    cdef double eta_dt
    cdef bint scaled = scale is not None
    cdef Py_ssize_t nb = X0.shape[0]
    cdef double sp = 0.0, gx = 0.0, gy = 0.0, dx, dy
    if (X.shape[1] != 2 or bonds.shape[1] != 2 or L0.shape[0] != m or lprev.shape[0] != m
            or is_anchor.shape[0] != n or (scaled and scale.shape[0] != m)
            or X0.shape[1] != 2 or X1.shape[0] != nb or X1.shape[1] != 2
            or Fm.shape[0] != nb or Fm.shape[1] != 2):
        raise ValueError("network_diagnostics: inconsistent shapes")
    if not dt > 0.0:
        raise ValueError(f"network_diagnostics: dt must be positive, got {dt}")
    if not (_bonds_in_range(alive_idx, bonds, n) and _bonds_in_range(anchor_bonds, bonds, n)
            and _bonds_in_range(edges, bonds, n)):
        raise ValueError("network_diagnostics: bond index out of range")
    eta_dt = eta / dt
    with nogil:
        for q in range(alive_idx.shape[0]):
            k = alive_idx[q]
            s = _bond_vector(X, bonds, k, &rx, &ry) / L0[k]
            if s > smax:
                smax = s
        for q in range(edges.shape[0]):
            l = _bond_vector(X, bonds, edges[q], &rx, &ry)
            if l > emax:
                emax = l
        for q in range(anchor_bonds.shape[0]):
            k = anchor_bonds[q]
            l = _bond_vector(X, bonds, k, &rx, &ry)
            if l == 0.0:
                continue
            t = _bracket(l, L0[k], lprev[k], kappa, eta_dt, tension_only)
            t = t * (scale[k] if scaled else 1.0) / l
            i, j = bonds[k, 0], bonds[k, 1]
            if is_anchor[i]:        # force on i: T r / l
                fx += t * rx
                fy += t * ry
            if is_anchor[j]:        # force on j: -T r / l
                fx -= t * rx
                fy -= t * ry
        for q in range(nb):
            dx = X1[q, 0] - X0[q, 0]
            dy = X1[q, 1] - X0[q, 1]
            sp += sqrt(dx * dx + dy * dy)
            gx += Fm[q, 0]
            gy += Fm[q, 1]
    return smax, emax, fx, fy, (sp / nb / dt if nb else 0.0), gx, gy


cdef class InteriorResidual:
    """The SNES residual of the interior equilibrium, R = -F(x)[free] (+ a drag term),
    handed to SNES as a C function (:meth:`attach`), and the equilibrium's per-solve
    passes around it (:meth:`predict`, :meth:`scatter_solution`).

    Scatter the unknowns x into the work positions ``Xw[free]``, sum the Kelvin-Voigt
    forces of the bonds that touch an unknown, gather minus the net force on the free
    beads (and add the snap-through drag of clot_petsc.clot.equilibrium), in one C pass
    and without a Python frame: the residual is evaluated twice a time step, and a
    Python callback's own overhead (attribute lookups, three array views, the argument
    parsing, a numpy negation) cost twice the bond loop on the thesis clot, and
    petsc4py's dispatch of even a Cython callable costs more than this C function
    pointer.  The index arrays are validated once, here; the object owns copies
    (bonds as 32-bit indices).  PETSc's C API is called on the petsc4py handles
    (csrc/petsc_capi.pxd).

    Parameters
    ----------
    Xw : (n, 2) float64
        Work positions, shared with the caller (fixed beads must hold their positions;
        the free beads' rows are overwritten with x on every call).
    free : (nf,) int64
        The unknown beads.
    bonds, L0 : (m, 2) int64, (m,) float64
        The bonds that touch an unknown.
    kappa, eta, dt : float
    tension_only : bool
    """
    cdef double[:, ::1] Xw
    cdef double[:, ::1] Fw
    cdef int64_t[::1] free
    cdef int32_t[:, ::1] bonds       # (32-bit: fewer bytes read per evaluation)
    cdef double[::1] L0
    cdef double[::1] lprev
    cdef double[::1] scale
    cdef double[::1] x0
    cdef object _rw_arr, _xc_arr  # predict's work arrays: R(start), the chord point
    cdef bint scaled
    cdef bint tension_only
    cdef double kappa, eta_dt, drag
    #: the bond whose zero length made the last SNES evaluation fail, or -1
    cdef readonly Py_ssize_t failed_bond

    def __init__(self, double[:, ::1] Xw, free, bonds, L0, double kappa, double eta,
                 double dt, bint tension_only):
        cdef Py_ssize_t n = Xw.shape[0], q, k
        self.Xw = Xw
        self.Fw = np.zeros((n, 2))
        self.free = np.array(free, dtype=np.int64)
        b64 = np.array(bonds, dtype=np.int64).reshape(-1, 2)
        if b64.size and (b64.min() < 0 or b64.max() >= n):
            raise ValueError("InteriorResidual: bond index out of range")
        self.bonds = b64.astype(np.int32)
        self.L0 = np.array(L0, dtype=np.float64)
        m = self.bonds.shape[0]
        if Xw.shape[1] != 2 or self.L0.shape[0] != m:
            raise ValueError("InteriorResidual: inconsistent shapes")
        if not dt > 0.0:
            raise ValueError(f"InteriorResidual: dt must be positive, got {dt}")
        for q in range(self.free.shape[0]):
            if self.free[q] < 0 or self.free[q] >= n:
                raise ValueError("InteriorResidual: free index out of range")
        for k in range(m):
            if not (0 <= self.bonds[k, 0] < n and 0 <= self.bonds[k, 1] < n):
                raise ValueError("InteriorResidual: bond index out of range")
        self.lprev = np.array(self.L0)
        self.kappa, self.eta_dt, self.tension_only = kappa, eta / dt, tension_only
        self.scaled, self.drag = False, 0.0

    def load(self, const double[::1] lprev, const int64_t[::1] active, scale=None):
        """This step's data from the whole network's arrays: lprev[active] (and
        scale[active], or all 1 for None), gathered in C; ``active`` maps the residual's
        bonds to the network's (m bonds in all)."""
        self._load(lprev, active, scale)

    cdef double _start(self, const double[:, ::1] X, past, double[::1] cur,
                       double[::1] start, r) except? -2.0:
        """cur = X[free] (flat); ``start`` extrapolated in time from ``past``, the last
        solutions (oldest first, each (2 nf,)): with three, x0, x1, x2, the quadratic
        start = cur + 2 (x2 - x1) - (x1 - x0); with two the linear cur + (x2 - x1); with
        fewer (or None) start = cur; the work positions Xw = X; and, if ``r`` is given,
        r = R(start) and its 2-norm is returned (else -1).  Raises ValueError on a
        zero-length bond, as :meth:`evaluate`."""
        cdef Py_ssize_t nf = self.free.shape[0], q, n = X.shape[0]
        cdef const double[::1] a
        cdef const double[::1] b
        cdef const double[::1] c
        cdef double[::1] rv
        cdef Py_ssize_t bad, k
        cdef int order = 0 if past is None else min(len(past), 3) - 1   # (0: none)
        if (n != self.Xw.shape[0] or X.shape[1] != 2 or cur.shape[0] != 2 * nf
                or start.shape[0] != 2 * nf):
            raise ValueError("InteriorResidual.predict: inconsistent shapes")
        if order >= 1:
            k = len(past)        # (no negative indices: wraparound is off)
            b = past[k - 2]
            c = past[k - 1]
            a = past[k - 3] if order == 2 else past[k - 1]
            if a.shape[0] != 2 * nf or b.shape[0] != 2 * nf or c.shape[0] != 2 * nf:
                raise ValueError("InteriorResidual.predict: the past solutions must have 2 "
                                 "entries per free bead")
        with nogil:
            self.Xw[:, :] = X
            for q in range(nf):
                cur[2 * q] = X[self.free[q], 0]
                cur[2 * q + 1] = X[self.free[q], 1]
            if order == 2:
                for q in range(2 * nf):
                    start[q] = cur[q] + (2.0 * (c[q] - b[q]) - (b[q] - a[q]))
            elif order == 1:
                for q in range(2 * nf):
                    start[q] = cur[q] + (c[q] - b[q])
            else:
                for q in range(2 * nf):
                    start[q] = cur[q]
        if r is None:
            return -1.0
        rv = r
        bad = self._eval(start, rv)
        if bad >= 0:
            raise ValueError(f"interior residual: bond {bad} has zero length (beads coincide)")
        return _norm2p(&rv[0], rv.shape[0]) if rv.shape[0] else 0.0

    def predict(self, const double[:, ::1] X, const double[::1] lprev,
                const int64_t[::1] active, scale, past, double[::1] cur,
                double[::1] start, chord, SNES snes, Vec x, Vec f, double atol=-1.0):
        """This step's data and the start of SNES (clot_petsc.clot.equilibrium's
        Predictor), in one call.

        :meth:`load` (lprev, active, scale), cur = X[free] (flat) and the
        extrapolation in time of ``past`` into ``start``; then, with
        a ``chord`` factorisation (clot_petsc._condense.CondensedForce of the material
        stiffness S) and unless ||R(start)||_2 < ``atol`` (a start that needs no
        improving), the chord step xc = start - S^{-1} R(start), taken if it does not
        raise the residual's 2-norm.  ``start`` and SNES's ``x`` receive the start
        chosen.  With a ``chord`` the residual there is evaluated anyway, so it goes to
        ``f`` and to ``snes`` as the function value at its next solve's start
        (SNESSetInitialFunction: SNES does not evaluate it again); without one SNES
        evaluates it.  In C because it runs every time step, where a few numpy calls
        would cost more than the arithmetic.

        Returns
        -------
        bool
            Whether the chord step was taken.
        """
        cdef Py_ssize_t n2 = 2 * self.free.shape[0], q
        cdef PetscInt m = 0
        cdef double* px = NULL
        cdef double* pf = NULL
        cdef double r_norm, c_norm
        cdef bint taken = False
        cdef Py_ssize_t bad = -1
        cdef double[::1] rw, xc
        check(VecGetLocalSize(x.vec, &m))
        if m != n2:
            raise ValueError("InteriorResidual.predict: x must have 2 entries per free bead")
        self._load(lprev, active, scale)
        if chord is None:
            self._start(X, past, cur, start, None)
        else:
            if self._rw_arr is None or len(self._rw_arr) != n2:
                # (numpy arrays: the chord's solve is a Python call, which would wrap
                # memoryviews in new objects)
                self._rw_arr, self._xc_arr = np.empty(n2), np.empty(n2)
            rw, xc = self._rw_arr, self._xc_arr
            r_norm = self._start(X, past, cur, start, self._rw_arr)
            check(VecGetLocalSize(f.vec, &m))
            if m != n2:
                raise ValueError("InteriorResidual.predict: f must have 2 entries per free "
                                 "bead")
            check(VecGetArray(f.vec, &pf))
            if not r_norm < atol:
                for q in range(n2):
                    xc[q] = start[q]
                chord.subtract_solve(self._rw_arr, self._xc_arr)
                if n2:
                    bad = self._eval_ptr(&xc[0], pf)
                c_norm = _norm2p(pf, n2)
                taken = bad < 0 and c_norm <= r_norm
            if taken:
                for q in range(n2):
                    start[q] = xc[q]
            else:
                for q in range(n2):     # (R(start), evaluated above)
                    pf[q] = rw[q]
            check(VecRestoreArray(f.vec, &pf))
            check(SNESSetInitialFunction(snes.snes, f.vec))
        check(VecGetArray(x.vec, &px))
        for q in range(n2):
            px[q] = start[q]
        check(VecRestoreArray(x.vec, &px))
        return taken

    @staticmethod
    def set_lag_jacobian(SNES snes, PetscInt lag, persists=None):
        """SNESSetLagJacobian (and, unless None, SNESSetLagJacobianPersists): petsc4py
        3.18 has neither."""
        check(SNESSetLagJacobian(snes.snes, lag))
        if persists is not None:
            check(SNESSetLagJacobianPersists(snes.snes,
                                             PETSC_TRUE if persists else PETSC_FALSE))

    @staticmethod
    def get_lag_jacobian(SNES snes):
        """SNESGetLagJacobian (petsc4py 3.18 has none)."""
        cdef PetscInt lag = 0
        check(SNESGetLagJacobian(snes.snes, &lag))
        return lag

    def scatter_solution(self, Vec x, double[:, ::1] X, double[::1] sol):
        """sol = the SNES solution x (2 nf,) and X[free] = sol, in C."""
        cdef Py_ssize_t nf = self.free.shape[0], q
        cdef PetscInt m = 0
        cdef const double* px = NULL
        check(VecGetLocalSize(x.vec, &m))
        if m != 2 * nf or sol.shape[0] != 2 * nf or X.shape[0] != self.Xw.shape[0] \
                or X.shape[1] != 2:
            raise ValueError("InteriorResidual.scatter_solution: inconsistent shapes")
        check(VecGetArrayRead(x.vec, &px))
        with nogil:
            for q in range(nf):
                sol[2 * q] = px[2 * q]
                sol[2 * q + 1] = px[2 * q + 1]
                X[self.free[q], 0] = px[2 * q]
                X[self.free[q], 1] = px[2 * q + 1]
        check(VecRestoreArrayRead(x.vec, &px))

    cdef int _load(self, const double[::1] lprev, const int64_t[::1] active,
                   scale) except -1:
        cdef Py_ssize_t q, nb = self.bonds.shape[0], m = lprev.shape[0]
        cdef const double[::1] sc
        if active.shape[0] != nb:
            raise ValueError("InteriorResidual.load: active must list the residual's bonds")
        for q in range(nb):
            if active[q] < 0 or active[q] >= m:
                raise ValueError(f"InteriorResidual.load: lprev has {m} entries, "
                                 f"bond index {active[q]} is out of range")
        for q in range(nb):
            self.lprev[q] = lprev[active[q]]
        if scale is None:
            self.scaled = False
            return 0
        sc = scale
        if sc.shape[0] != m:
            raise ValueError("InteriorResidual.load: scale must have one entry per bond")
        if self.scale is None or self.scale.shape[0] != nb:
            self.scale = np.empty(nb)
        for q in range(nb):
            self.scale[q] = sc[active[q]]
        self.scaled = True
        return 0

    @property
    def lprev_array(self):
        """The residual's lprev of its bonds: a view of the array :meth:`load` fills in
        place (the equilibrium's Jacobian reads it too)."""
        return np.asarray(self.lprev)

    def set_drag(self, double drag, x0=None):
        """R = -F(x) + drag (x - x0) (the overdamped snap-through step); drag 0: off."""
        if drag != 0.0:
            x = np.array(x0, dtype=np.float64)
            if x.shape != (2 * self.free.shape[0],):
                raise ValueError("InteriorResidual: x0 must have one entry per unknown")
            self.x0 = x
        self.drag = drag

    cdef Py_ssize_t _eval(self, const double[::1] xv, double[::1] r) except -2:
        """r = R(x); the first zero-length bond's index, or -1."""
        cdef Py_ssize_t nf = self.free.shape[0]
        if xv.shape[0] != 2 * nf or r.shape[0] != 2 * nf:
            raise ValueError("InteriorResidual: x and f must have 2 entries per free bead")
        if nf == 0:
            return -1
        return self._eval_ptr(&xv[0], &r[0])

    cdef Py_ssize_t _eval_ptr(self, const double* xv, double* r) noexcept nogil:
        """:meth:`_eval` on raw arrays of 2 nf entries."""
        cdef Py_ssize_t nf = self.free.shape[0], q, k
        cdef Py_ssize_t bad = -1
        cdef double t
        for q in range(nf):
            self.Xw[self.free[q], 0] = xv[2 * q]
            self.Xw[self.free[q], 1] = xv[2 * q + 1]
        self.Fw[:, :] = 0.0
        for k in range(self.bonds.shape[0]):
            if _add_bond_force(self.Xw, self.bonds[k, 0], self.bonds[k, 1], self.L0[k],
                               self.lprev[k], self.kappa, self.eta_dt,
                               self.tension_only,
                               self.scale[k] if self.scaled else 1.0, self.Fw, &t):
                bad = k
                break
        # the residual is minus the net force (clot_petsc.clot.equilibrium, "Sign")
        for q in range(nf):
            r[2 * q] = -self.Fw[self.free[q], 0]
            r[2 * q + 1] = -self.Fw[self.free[q], 1]
        if self.drag != 0.0:
            for q in range(2 * nf):
                r[q] += self.drag * (xv[q] - self.x0[q])
        return bad

    def evaluate(self, const double[::1] x, double[::1] r):
        """r = R(x) on plain arrays (2 nf,): what SNES gets through :meth:`attach`."""
        cdef Py_ssize_t bad = self._eval(x, r)
        if bad >= 0:
            raise ValueError(f"interior residual: bond {bad} has zero length (beads coincide)")

    def attach(self, SNES snes, Vec r):
        """Make this the residual of ``snes`` (with ``r`` its residual vector), as a C
        function: SNES calls it without petsc4py's Python callback (whose dispatch cost
        more than the residual on the thesis clot).  The caller keeps this object alive
        as long as ``snes``.  A zero-length bond makes SNES fail with a PETSc error;
        :attr:`failed_bond` then names the bond."""
        self.failed_bond = -1
        check(SNESSetFunction(snes.snes, r.vec, _snes_residual, <void*>self))

    cdef PetscErrorCode _snes_eval(self, PetscVec x, PetscVec f) noexcept:
        cdef const double* px = NULL
        cdef double* pf = NULL
        cdef PetscInt nx = 0, nf = 0
        cdef Py_ssize_t bad
        cdef PetscErrorCode ierr
        self.failed_bond = -1
        ierr = VecGetLocalSize(x, &nx) or VecGetLocalSize(f, &nf)
        if ierr:
            return ierr
        if nx != 2 * self.free.shape[0] or nf != nx:
            return PETSC_ERR_ARG_SIZ
        ierr = VecGetArrayRead(x, &px)
        if ierr:
            return ierr
        ierr = VecGetArray(f, &pf)
        if ierr:
            VecRestoreArrayRead(x, &px)
            return ierr
        bad = self._eval_ptr(px, pf) if nx else -1
        # (VecRestoreArray marks f modified: SNES recomputes its norm)
        ierr = VecRestoreArray(f, &pf) or VecRestoreArrayRead(x, &px)
        if ierr:
            return ierr
        if bad >= 0:
            self.failed_bond = bad
            return PETSC_ERR_USER
        return 0


cdef PetscErrorCode _snes_residual(PetscSNES snes, PetscVec x, PetscVec f,
                                   void* ctx) noexcept nogil:
    """SNES's C residual callback: ctx is the InteriorResidual (see its ``attach``)."""
    with gil:
        return (<InteriorResidual>ctx)._snes_eval(x, f)


def snes_outcome(SNES snes):
    """(converged reason, iterations, final residual 2-norm) of the last SNES solve, in
    one call (three petsc4py calls each step otherwise)."""
    cdef int reason = 0
    cdef PetscInt its = 0
    cdef double fnorm = 0.0
    check(SNESGetConvergedReason(snes.snes, <SNESConvergedReason*>&reason))
    check(SNESGetIterationNumber(snes.snes, &its))
    check(SNESGetFunctionNorm(snes.snes, &fnorm))
    return reason, its, fnorm


cdef double _norm2p(const double* a, Py_ssize_t n) noexcept nogil:
    """||a||_2 of n entries, summed in order (the equilibrium compares two starts by it)."""
    cdef Py_ssize_t q
    cdef double t = 0.0
    for q in range(n):
        t += a[q] * a[q]
    return sqrt(t)


def spring_forces(const double[:, ::1] X, const int64_t[:, ::1] bonds,
                  const double[::1] L0, const uint8_t[::1] alive, double kappa,
                  bint tension_only, double[:, ::1] F, double[::1] lengths,
                  const double[::1] scale=None):
    """Every bond's length, and the spring forces of the alive bonds, in one pass.

    ``lengths[k] = |X[j] - X[i]|`` for every bond (alive or not), and F (zeroed first) the
    net force of the alive bonds with the dashpot at rest (lprev = l): exactly
    :func:`bond_forces` with ``lprev = lengths``, the known part of the implicit
    coupling's force that is taken every step (clot_petsc.clot.model).  Raises
    ValueError on an alive bond of zero length, like :func:`bond_forces`.
    """
    cdef Py_ssize_t m = _check(X, bonds, L0, lengths.shape[0]), c = 0
    cdef Py_ssize_t bad = -1
    cdef bint scaled = scale is not None
    if alive.shape[0] != m or F.shape[0] != X.shape[0] or F.shape[1] != 2:
        raise ValueError("spring_forces: alive must be (m,) and F (n, 2)")
    if scaled and scale.shape[0] != m:
        raise ValueError("spring_forces: scale must be (m,)")
    with nogil:   # (no snap test: ``alive`` is only read)
        bad = _spring_pass(X, bonds, L0, <uint8_t*>&alive[0] if m else NULL, 0.0,
                           NULL, &c, kappa, tension_only, F, lengths,
                           &scale[0] if scaled and m else NULL)
    if bad >= 0:
        raise ValueError(f"spring_forces: bond {bad} has zero length (beads coincide)")
