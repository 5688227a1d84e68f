"""The MAC staggered grid distributed with PETSc DMDA."""
from .mac import MACGrid

__all__ = ["MACGrid"]
