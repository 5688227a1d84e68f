"""The clot: bead-spring network, Kelvin-Voigt bond law, interior equilibrium, topology.

* :mod:`.network`     -- the :class:`Network` arrays and its builders
* :mod:`.bonds`       -- :class:`BondLaw`: forces, Jacobian blocks, snapping
* :mod:`.equilibrium` -- :class:`Equilibrium`: interior beads placed by one SNES solve
* :mod:`.topology`    -- surviving triangles, boundary beads, fragments and emboli
"""
from .bonds import BondLaw
from .equilibrium import Equilibrium
from .network import (ANCHOR, BOUNDARY, INTERIOR, Network, from_points, from_polygon,
                      load_points, semi_ellipse)
from .topology import Fragments, classify, fragments, update_kinds

__all__ = [
    "ANCHOR", "BOUNDARY", "INTERIOR", "Network", "from_points", "from_polygon",
    "load_points", "semi_ellipse", "BondLaw", "Equilibrium", "Fragments", "classify",
    "fragments", "update_kinds",
]
