"""Immersed boundary: the delta-kernel registry and the marker-grid transfer J."""
from .kernels import KERNELS, Kernel, get_kernel
from .transfer import INTERPOLATIONS, Transfer

__all__ = ["KERNELS", "Kernel", "get_kernel", "INTERPOLATIONS", "Transfer"]
