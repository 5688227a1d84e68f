"""Immersed boundary: delta kernels (Python reference) and marker-grid transfer."""
from .kernels import KERNELS, Kernel, get_kernel
from .transfer import INTERPOLATIONS, Transfer

__all__ = ["KERNELS", "Kernel", "get_kernel", "INTERPOLATIONS", "Transfer"]
