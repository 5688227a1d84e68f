# cython: language_level=3
"""Conservative advection terms on the MAC grid (thesis eq. 2.1.45-2.1.46, section 3.1).

Why Cython: the terms are a 2-D stencil over every face each step; numpy slicing makes
a dozen temporaries per term, each a pass over the whole grid, where one C loop makes
one pass and no temporary.

The discretisation is Seibold's: products of face averages, differenced conservatively,
with an optional donor-cell blend ``gamma`` in [0, 1] (0 = central, second order; 1 =
full upwind, first order).  Arrays are ``[j, i]`` ghosted local arrays whose ghost points
(MPI and physical) are already filled; see clot_petsc.grid.mac for the layout.
"""
from libc.math cimport fabs


def advection(const double[:, ::1] U, const double[:, ::1] V,
              double[:, ::1] Nu, double[:, ::1] Nv,
              int ox, int oy, double hx, double hy, double gamma,
              int v_dummy_row):
    """Compute Nu = (u^2)_x + (uv)_y and Nv = (uv)_x + (v^2)_y on the owned faces.

    Parameters
    ----------
    U, V : (gy, gx) float64
        Ghosted local u and v with all ghosts filled.
    Nu, Nv : (ym, xm) float64
        Output on the owned faces.
    ox, oy : int
        Offset of the owned block inside the ghosted one (xs - gxs, ys - gys).
    hx, hy : float
        Cell sizes.
    gamma : float
        Donor-cell blend in [0, 1].
    v_dummy_row : int
        Local row (in Nv) of the upper-wall dummy v row, or -1 if not owned; set to 0.
    """
    cdef Py_ssize_t ym = Nu.shape[0], xm = Nu.shape[1]
    cdef Py_ssize_t j, i, gj, gi
    cdef double ue, uw, due, duw, ut, ub, dut, dub, vt, vb
    cdef double ur, ul, vr, vl, dvr, dvl, vn, vs, dvn, dvs
    cdef double ihx = 1.0 / hx, ihy = 1.0 / hy
    if U.shape[0] < ym + 2 * oy or U.shape[1] < xm + 2 * ox or ox < 1 or oy < 1:
        raise ValueError("advection: ghosted arrays need at least one ghost layer")
    if V.shape[0] != U.shape[0] or V.shape[1] != U.shape[1] or \
            Nv.shape[0] != ym or Nv.shape[1] != xm:
        raise ValueError("advection: U/V and Nu/Nv shapes disagree")
    if not (0.0 <= gamma <= 1.0):
        raise ValueError(f"advection: gamma must be in [0, 1], got {gamma}")
    with nogil:
        for j in range(ym):
            gj = j + oy
            for i in range(xm):
                gi = i + ox
                # ---- u face: (u^2)_x + (uv)_y
                ue = 0.5 * (U[gj, gi] + U[gj, gi + 1])
                due = 0.5 * (U[gj, gi + 1] - U[gj, gi])
                uw = 0.5 * (U[gj, gi - 1] + U[gj, gi])
                duw = 0.5 * (U[gj, gi] - U[gj, gi - 1])
                ut = 0.5 * (U[gj, gi] + U[gj + 1, gi])
                dut = 0.5 * (U[gj + 1, gi] - U[gj, gi])
                ub = 0.5 * (U[gj - 1, gi] + U[gj, gi])
                dub = 0.5 * (U[gj, gi] - U[gj - 1, gi])
                vt = 0.5 * (V[gj, gi] + V[gj, gi + 1])
                vb = 0.5 * (V[gj - 1, gi] + V[gj - 1, gi + 1])
                Nu[j, i] = (((ue * ue - gamma * fabs(ue) * due)
                             - (uw * uw - gamma * fabs(uw) * duw)) * ihx
                            + ((ut * vt - gamma * fabs(vt) * dut)
                               - (ub * vb - gamma * fabs(vb) * dub)) * ihy)
                # ---- v face: (uv)_x + (v^2)_y
                ur = 0.5 * (U[gj, gi] + U[gj + 1, gi])
                ul = 0.5 * (U[gj, gi - 1] + U[gj + 1, gi - 1])
                vr = 0.5 * (V[gj, gi] + V[gj, gi + 1])
                dvr = 0.5 * (V[gj, gi + 1] - V[gj, gi])
                vl = 0.5 * (V[gj, gi - 1] + V[gj, gi])
                dvl = 0.5 * (V[gj, gi] - V[gj, gi - 1])
                vn = 0.5 * (V[gj, gi] + V[gj + 1, gi])
                dvn = 0.5 * (V[gj + 1, gi] - V[gj, gi])
                vs = 0.5 * (V[gj - 1, gi] + V[gj, gi])
                dvs = 0.5 * (V[gj, gi] - V[gj - 1, gi])
                Nv[j, i] = (((ur * vr - gamma * fabs(ur) * dvr)
                             - (ul * vl - gamma * fabs(ul) * dvl)) * ihx
                            + ((vn * vn - gamma * fabs(vn) * dvn)
                               - (vs * vs - gamma * fabs(vs) * dvs)) * ihy)
        if v_dummy_row >= 0:
            for i in range(xm):
                Nv[v_dummy_row, i] = 0.0
