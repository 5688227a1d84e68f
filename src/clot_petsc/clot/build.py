"""Build the clot model a scene's [clot] and [units] sections describe."""
from __future__ import annotations

import numpy as np

from ..errors import SceneError
from ..scene import boundary_spacing
from ..units import Scales
from . import network as nw
from . import topology
from .model import ClotModel


def _one_network(clot, center=None, seed=None):
    """One clot of the section's shape, its base centred at x = ``center`` if given."""
    ds = boundary_spacing(clot)
    spacing = None if ds is None else clot["interior_spacing"] * ds
    seed = clot["seed"] if seed is None else seed
    if clot["shape"] == "semi_ellipse":
        cx = clot["cx"] if center is None else center
        return nw.semi_ellipse(cx, clot["a"], clot["b"], n_boundary=clot["n_boundary"],
                               min_spacing=spacing, seed=seed)
    V = np.asarray(clot["vertices"], dtype=np.float64)
    if center is not None:
        V = V + [center - 0.5 * (V[:, 0].min() + V[:, 0].max()), 0.0]
    return nw.from_polygon(V, n_boundary=clot["n_boundary"], min_spacing=spacing, seed=seed)


def build_network(clot):
    """The bead network of a [clot] section (semi-ellipse, polygon or point file).

    With ``clot.centers`` the section describes several clots of one shape: clot k is
    centred at ``centers[k]``, gets its own interior (seed + k), is triangulated on its
    own, and the clots are merged into one Network (:func:`network.merge`) in which no
    bond joins two of them.
    """
    if clot["shape"] == "points":
        X, kind = nw.load_points(clot["points_file"])
        return nw.from_points(X, kind)
    if not clot["centers"]:
        return _one_network(clot)
    return nw.merge(_one_network(clot, float(x), clot["seed"] + k)
                    for k, x in enumerate(clot["centers"]))


def darcy_number(clot, scales):
    """Da = k / L^2 of a [clot] section: ``darcy_number`` if given, else
    ``permeability_um2`` (um^2) over the length unit L of ``scales`` (m)."""
    if clot["darcy_number"] > 0:
        return float(clot["darcy_number"])
    return float(clot["permeability_um2"]) * 1e-12 / scales.L ** 2


def marker_length(clot, h, network=None):
    """The largest distance between the clot's immersed-boundary markers along its
    boundary edges: ``marker_spacing`` cells and the rest boundary spacing over
    ``markers_per_edge``, whichever is smaller (0: the boundary beads are the markers).

    The boundary spacing is the shape's (:func:`clot_petsc.scene.boundary_spacing`); a
    clot read from a points file has none, and its ``network``'s median boundary edge
    stands for it."""
    bounds = []
    if clot["marker_spacing"] > 0:
        bounds.append(clot["marker_spacing"] * h)
    ds = boundary_spacing(clot)
    if ds is None and network is not None:
        edges = topology.boundary_edges(network)
        ds = float(np.median(network.L0[edges])) if edges.any() else None
    if clot["markers_per_edge"] > 1 and ds is not None:
        bounds.append(ds / clot["markers_per_edge"])
    return min(bounds, default=0.0)


def build_clot(scene, grid, exit_x=None):
    """(ClotModel, Scales) for a scene with an enabled [clot] section; emboli leave the
    model past ``exit_x`` (see :class:`ClotModel`)."""
    c, u = scene["clot"], scene["units"]
    if c["interpolation"] == "bilinear" and c["coupling"] == "implicit":
        raise SceneError("clot.interpolation = 'bilinear' works only with clot.coupling = "
                         "'explicit' (the implicit coupling needs the adjoint of spreading)")
    Re = scene["flow"]["Re"]
    scales = Scales.from_reynolds(Re, rho=u["rho"], mu=u["mu"], D=u["D"], Q=u["Q"],
                                  kappa=u["kappa"], eta=u["eta"])
    f = c["stiffness_factor"]
    slip = 0.0
    if c["surface"] == "porous":
        if c["coupling"] != "implicit":
            raise SceneError("clot.surface = 'porous' works only with clot.coupling = "
                             "'implicit'")
        slip = Re * darcy_number(c, scales)   # gamma* (clot/porous_surface.py)
    network = build_network(c)
    model = ClotModel(network, grid, scales.kappa_star(f), scales.eta_star(f),
                      scene["time"]["dt"], scales, coupling=c["coupling"],
                      tension_only=c["tension_only"], snap_ratio=c["snap_ratio"],
                      snap_length=c["snap_length"],
                      snap_reference=c["snap_reference_length"],
                      jacobian_lag=c["jacobian_lag"], exit_x=exit_x,
                      balance_tol=c["balance_tol"], embolus_min_area=c["embolus_min_area"],
                      marker_spacing=marker_length(c, min(grid.hx, grid.hy), network),
                      surface_slip=slip)
    ly = scene["lysis"]
    if ly["enabled"]:
        from .lysis import Lysis
        model.lysis = Lysis(model.law, ly["rate_per_s"], ly["stretch_factor"],
                            ly["interior_fraction"], scales.T)
    br = scene["brownian"]
    if br["enabled"]:
        from .brownian import Brownian
        model.brownian = Brownian(br["temperature_K"], br["bead_radius_m"], u["mu"], scales,
                                  scene["time"]["dt"], seed=br["seed"])
    return model, scales
