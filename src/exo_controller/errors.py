"""Exceptions of the controller core; each subclasses ExoError and a builtin."""
from exo_common.errors import Diverged, ExoError


class NonFiniteInputError(ExoError, ValueError):
    """A measurement, reference or period is NaN or infinite; nothing was updated."""


class TimeWentBackwardsError(ExoError, ValueError):
    """compute() was called with dt < 0; nothing was updated."""


class DivergenceError(Diverged):
    """The observer state became non-finite; no torque was produced."""
