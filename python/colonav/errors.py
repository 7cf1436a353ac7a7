"""Exceptions raised by colonav.

``str(error)`` is the one line the ``colonav`` command-line tool prints after
``error: `` for the same mistake (file, field, what is wrong). The Rust core
raises these classes; it never panics or aborts the interpreter on bad input.
"""


class ColonavError(Exception):
    """Base class of every error colonav raises."""


class ConfigError(ColonavError, ValueError):
    """The config, a config override, the colon model (built-in name or mesh
    file) or the depth network's weights are unusable."""


class ActionError(ColonavError, ValueError):
    """An action of the wrong shape, or with a component that is not a finite number."""


class SimulationError(ColonavError, RuntimeError):
    """The simulation failed (renderer, target extraction); reset the env."""


class ResetNeeded(ColonavError, RuntimeError):
    """``step()`` on a single env whose episode has ended (call ``reset()``)."""
