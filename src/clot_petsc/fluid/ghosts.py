"""Fill the ghost points of local u and v arrays that lie outside the channel.

Interior (MPI) ghosts come from ``globalToLocal``; the ones beyond a physical boundary are
set here from the boundary conditions, as odd or even reflections so that a stencil or a
delta kernel reaching up to ``STENCIL_WIDTH`` points beyond the boundary sees values
consistent with the closures used in :mod:`clot_petsc.fluid.operators`:

* walls y = 0, ly:   u odd about the wall (no slip); v odd about the wall node (v = 0);
* inflow x = 0:      u = u_in at the node x = 0, odd about it (u_in - (u - u_in));
                      v odd about x = 0 (v = 0 there);
* outflow x = lx:    u even about the outflow node (du/dx = 0); v odd about x = lx.
Only perimeter strips are touched, with numpy slicing: O(perimeter), no loop over cells.
"""
from __future__ import annotations


def fill_u(grid, U, u_in):
    """Physical ghosts of the ghosted local u array ``U`` ([j, i]), in place.

    Parameters
    ----------
    u_in : ndarray
        Inflow values at the ghosted rows' heights (length ``grid.ghosted.shape[0]``).
    """
    o, g, nx, ny = grid.owned, grid.ghosted, grid.nx, grid.ny
    ox, oy = o.xs - g.xs, o.ys - g.ys
    if o.xs == 0:  # inflow: the node i = -1 is x = 0
        U[:, ox - 1] = u_in
        for k in range(2, ox + 1):
            U[:, ox - k] = 2.0 * u_in - U[:, ox - 2 + k]
    if o.xe == nx:  # outflow: mirror about the node i = nx - 1
        last = ox + (o.xe - o.xs) - 1
        for k in range(1, g.xe - o.xe + 1):
            U[:, last + k] = U[:, last - k]
    if o.ys == 0:  # lower wall at y = 0, half a cell below row 0
        for k in range(1, oy + 1):
            U[oy - k, :] = -U[oy + k - 1, :]
    if o.ye == ny:
        last = oy + (o.ye - o.ys) - 1
        for k in range(1, g.ye - o.ye + 1):
            U[last + k, :] = -U[last - k + 1, :]
    return U


def fill_v(grid, V):
    """Physical ghosts of the ghosted local v array ``V`` ([j, i]), in place."""
    o, g, nx, ny = grid.owned, grid.ghosted, grid.nx, grid.ny
    ox, oy = o.xs - g.xs, o.ys - g.ys
    if o.xs == 0:  # v = 0 at x = 0, half a cell left of column 0
        for k in range(1, ox + 1):
            V[:, ox - k] = -V[:, ox + k - 1]
    if o.xe == nx:
        last = ox + (o.xe - o.xs) - 1
        for k in range(1, g.xe - o.xe + 1):
            V[:, last + k] = -V[:, last - k + 1]
    if o.ys == 0:  # lower wall: the node j = -1 (v = 0), odd about it
        V[oy - 1, :] = 0.0
        for k in range(2, oy + 1):
            V[oy - k, :] = -V[oy + k - 2, :]
    if o.ye == ny:  # upper wall: the (dummy, zero) node j = ny - 1, odd about it
        wall = oy + (o.ye - o.ys) - 1
        V[wall, :] = 0.0
        for k in range(1, g.ye - o.ye + 1):
            V[wall + k, :] = -V[wall - k, :]
    return V
