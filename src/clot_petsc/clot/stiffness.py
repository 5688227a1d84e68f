"""Linearised response of the bead network, as seen by its boundary beads.

The fluid moves the BOUNDARY beads; ANCHOR beads are held by the wall; INTERIOR beads are
massless and stay in equilibrium.  Over one step the boundary beads move by
Delta_b = dt U_b.  Linearising the bead forces about the current state (stiffness
``S = -dF/dX``) and letting the interior follow in equilibrium gives the force on the
boundary beads at the end of the step

    F_b(X + Delta) = F0 - K_eff Delta_b,
    F0    = F_b - S_bi S_ii^{-1} F_i,
    K_eff = S_bb - S_bi S_ii^{-1} S_ib        (Schur complement over the interior).

Only the *material* stiffness (kappa + eta/dt) e e^T of each bond is used: it is positive
semi-definite, so the implicit coupling built on it (see :mod:`clot_petsc.ib.implicit`)
can only remove energy from the fluid; the geometric (tension) part is left to the
explicit force F0.

Cost with many beads
--------------------
K_eff is held as a :class:`clot_petsc.markerspace.CondensedStiffness`: the sparse blocks
of S and a sparse factorisation of S_ii.  Applying it costs one interior solve; the dense
(2 nb, 2 nb) matrix (what the dense implicit solve needs) is formed only on request, by
interior solves in blocks of columns, so memory stays O(interior beads x block) instead
of O(interior beads x boundary beads).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .. import _condense
from ..markerspace import CondensedStiffness
from .network import INTERIOR



def material_stiffness(net, X, kmat, active_bonds):
    """Sparse (2n, 2n) stiffness sum over bonds of kmat e e^T (bead-major x, y ordering)."""
    b = net.bonds[active_bonds]
    k = np.broadcast_to(kmat, (len(net.bonds),))[active_bonds]
    r = X[b[:, 1]] - X[b[:, 0]]
    e = r / np.linalg.norm(r, axis=1)[:, None]
    blk = k[:, None, None] * e[:, :, None] * e[:, None, :]          # (m, 2, 2)
    i, j = b[:, 0], b[:, 1]
    rows, cols, vals = [], [], []
    for a in range(2):
        for c in range(2):
            v = blk[:, a, c]
            # +B on the diagonal blocks (i,i), (j,j); -B off the diagonal (i,j), (j,i)
            rows += [2 * i + a, 2 * j + a, 2 * i + a, 2 * j + a]
            cols += [2 * i + c, 2 * j + c, 2 * j + c, 2 * i + c]
            vals += [v, v, -v, -v]
    n2 = 2 * net.n_beads
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n2, n2))


class BoundaryResponse:
    """(F0, K_eff) of the moving beads, with the expensive condensation cached.

    The condensation needs a sparse factorisation of the interior stiffness.  The
    stiffness depends only on the bond directions and the set of alive bonds, which
    change slowly, so it is rebuilt only when :meth:`update` is told to (topology
    changed, or markers moved enough to rebuild the mobility as well); in between, F0
    reuses the factorisation with the current forces.  A lagged K_eff stays symmetric
    positive semi-definite, so the coupling stays stable; F0 is always the current force,
    condensed with the lagged interior response.

    ``K`` is a :class:`CondensedStiffness` (``K @ u``, ``K.toarray()``), a new object on
    every update (the implicit force tells a rebuilt K from a lagged one by identity).
    """

    def __init__(self, net, kmat):
        self.net, self.kmat = net, kmat
        self.K = None
        self._fast = None
        self.builds = 0

    def update(self, X, active_bonds, moving):
        """Rebuild S, its interior factorisation and K_eff at positions X."""
        net = self.net
        S = material_stiffness(net, X, self.kmat, active_bonds)
        interior = np.flatnonzero(net.kind == INTERIOR)
        bi = np.stack([2 * moving, 2 * moving + 1], axis=1).ravel()
        ii = np.stack([2 * interior, 2 * interior + 1], axis=1).ravel()
        Sb = S[bi]
        Sbb = Sb[:, bi]
        self.moving, self.interior = moving.copy(), interior
        self.lu = None
        if ii.size:
            Sii = S[ii][:, ii]
            # interior beads cut off from every bond have a zero row: they do not respond
            diag = Sii.diagonal()
            Sii = (Sii + sp.diags(np.where(diag > 0, 0.0, 1.0))).tocsr()
            self.K = CondensedStiffness(Sbb, Sb[:, ii], Sii)
            self.lu = self.K.factor
            self.SibT = self.K.Sbi
            # SuperLU's factors (small interiors): the whole condensation in one C pass
            self._fast = (None if self.lu.ksp is not None else
                          _condense.CondensedForce(self.lu.lu, self.SibT, moving, interior))
        else:
            self.K = CondensedStiffness(Sbb)
            self._fast = None
        self.builds += 1
        return self.K

    def force(self, F, out=None):
        """F0 = F_b - S_bi S_ii^{-1} F_i for bead forces F (n, 2); into ``out`` (nb, 2)
        if given (the small-interior C path)."""
        if self._fast is not None:
            if out is None or out.shape != (len(self.moving), 2):
                out = np.empty((len(self.moving), 2))
            self._fast.boundary_force(np.ascontiguousarray(F, dtype=np.float64), out)
            return out
        Fb = F[self.moving].ravel()
        if self.lu is not None:
            Fb -= self.SibT @ self.lu.solve(F[self.interior].ravel())
        return Fb.reshape(-1, 2)
