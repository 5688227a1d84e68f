"""Exceptions that the command line turns into one-line messages and exit status 2."""


class SceneError(ValueError):
    """A scene (file or command-line override) is malformed or out of range.

    The message is one line that names the offending key and what is allowed.
    """


class SimulationError(RuntimeError):
    """A run stopped because the solution became unphysical (NaN, blow-up, solver failure)."""
