"""Build the clot model a scene's [clot] and [units] sections describe."""
from __future__ import annotations

from ..errors import SceneError
from ..scene import boundary_spacing
from ..units import Scales
from . import network as nw
from .model import ClotModel


def build_network(clot):
    """The bead network of a [clot] section (semi-ellipse, polygon or point file)."""
    ds = boundary_spacing(clot)
    spacing = None if ds is None else clot["interior_spacing"] * ds
    if clot["shape"] == "semi_ellipse":
        return nw.semi_ellipse(clot["cx"], clot["a"], clot["b"], n_boundary=clot["n_boundary"],
                               min_spacing=spacing, seed=clot["seed"])
    if clot["shape"] == "polygon":
        return nw.from_polygon(clot["vertices"], n_boundary=clot["n_boundary"],
                               min_spacing=spacing, seed=clot["seed"])
    X, kind = nw.load_points(clot["points_file"])
    return nw.from_points(X, kind)


def build_clot(scene, grid):
    """(ClotModel, Scales) for a scene with an enabled [clot] section."""
    c, u = scene["clot"], scene["units"]
    if c["interpolation"] == "bilinear" and c["coupling"] == "implicit":
        raise SceneError("clot.interpolation = 'bilinear' works only with clot.coupling = "
                         "'explicit' (the implicit coupling needs the adjoint of spreading)")
    Re = scene["flow"]["Re"]
    scales = Scales.from_reynolds(Re, rho=u["rho"], mu=u["mu"], D=u["D"], Q=u["Q"],
                                  kappa=u["kappa"], eta=u["eta"])
    f = c["stiffness_factor"]
    model = ClotModel(build_network(c), grid, scales.kappa_star(f), scales.eta_star(f),
                      scene["time"]["dt"], scales, coupling=c["coupling"], kernel=c["kernel"],
                      interpolation=c["interpolation"], tension_only=c["tension_only"],
                      snap_ratio=c["snap_ratio"], jacobian_lag=c["jacobian_lag"])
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
