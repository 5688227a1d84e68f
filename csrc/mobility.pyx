# cython: language_level=3
"""The projection between two sets of MAC faces, read off a periodic box's lattice tables.

Why by hand: the dense marker solve reads its mobility N = J P J^T off the projection's
lattice Green's function (``clot_petsc.ib.mobility``) at every step its markers moved
far enough for the lagged one to cost projections.  The block P_box[S_a, S_b] between
the faces S_a, S_b of the markers' stencils has |S_a| |S_b| entries (a few thousand
faces a family along a clot's outline), each the sum of up to eight table entries (a
source face's images about the box's ends and the bottom wall).  As numpy expressions
that is a dozen passes over |S|^2-long index and value arrays; here it is one pass that
reads each table entry where it lies, with no temporaries.  Targets ordered by row, as
the faces' flat indices give them, keep consecutive reads within a few table rows.
"""

import numpy as np


def box_block(const double[:, ::1] tab, const long[::1] ti, const long[::1] tj,
              const long[:, ::1] si, const double[:, ::1] sg, const long[::1] sj,
              const long[::1] sjm, double sy, double[:, ::1] out,
              Py_ssize_t upper_from=-1):
    """out[q, p] = sum_m sg[m, q] (T[tj_p - sj_q, ti_p - si[m, q]]
    + sy T[tj_p - sjm_q, ti_p - si[m, q]]), indices taken periodically: the projection
    at target face p of a unit source at face q and its images.

    The block comes source-major (the transpose of P_box[targets, sources]), so that the
    sparse J of the sources multiplies it from the left as it is.

    Parameters
    ----------
    tab : (my, mx) float64
        A lattice kernel of the periodic box (``projection_tables``).
    ti, tj : (nt,) int
        The target faces' columns and rows (cells).
    si, sg : (nimg, ns)
        Each source face's images' columns and signs (images in x; a zero sign drops
        one).
    sj, sjm : (ns,) int
        The source faces' rows and the rows of their mirror images about the bottom
        wall, whose sign is ``sy``.
    out : (ns, nt) float64
        Overwritten.
    upper_from : int, optional
        Where targets and sources are one set of faces (a block of the symmetric
        P_box[S, S]) and target p is source ``upper_from + p``: only the entries with
        q >= upper_from + p are made, the diagonal's halved, the others set to zero
        (then J P J^T = X + X^T, X = J out^T J^T: half the reads).
    """
    cdef Py_ssize_t my = tab.shape[0], mx = tab.shape[1]
    cdef Py_ssize_t nt = ti.shape[0], ns = sj.shape[0], nimg = si.shape[0]
    cdef Py_ssize_t p, q, m, r0, r1, c, sjq, sjmq, pend
    cdef double acc
    cdef long col[8]
    cdef double sgn[8]
    if (tj.shape[0] != nt or si.shape[1] != ns or sg.shape[0] != nimg
            or sg.shape[1] != ns or sjm.shape[0] != ns
            or out.shape[0] != ns or out.shape[1] != nt):
        raise ValueError("box_block: inconsistent shapes")
    if nimg > 8:
        raise ValueError(f"box_block: at most 8 images, not {nimg}")
    with nogil:
        for q in range(ns):
            sjq, sjmq = sj[q], sjm[q]
            for m in range(nimg):
                col[m], sgn[m] = si[m, q], sg[m, q]
            pend = nt
            if upper_from >= 0:
                pend = min(nt, max(0, q - upper_from + 1))
                for p in range(pend, nt):
                    out[q, p] = 0.0
            for p in range(pend):
                # (periodic indices by adding or removing periods: every offset lies
                # within a few periods, and a division would cost more than the reads)
                r0 = tj[p] - sjq
                while r0 < 0:
                    r0 = r0 + my
                while r0 >= my:
                    r0 = r0 - my
                r1 = tj[p] - sjmq
                while r1 < 0:
                    r1 = r1 + my
                while r1 >= my:
                    r1 = r1 - my
                acc = 0.0
                for m in range(nimg):
                    if sgn[m] != 0.0:
                        c = ti[p] - col[m]
                        while c < 0:
                            c = c + mx
                        while c >= mx:
                            c = c - mx
                        acc = acc + sgn[m] * (tab[r0, c] + sy * tab[r1, c])
                if upper_from >= 0 and q == upper_from + p:
                    acc = 0.5 * acc
                out[q, p] = acc
