"""``python -m clot_petsc``: see :mod:`clot_petsc.cli`."""
import sys

from .cli import main

sys.exit(main())
