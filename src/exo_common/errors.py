"""The one base of every exception exo-adrc raises on purpose, and the errors shared by
several packages (each package keeps its own errors beside the code that raises them).

Each error also subclasses the builtin it is a kind of (as python-control's
``exception.py`` does), so ``except ValueError`` still catches a bad value, and
``except ExoError`` catches every error of ours and nothing else.

``exo`` reports an ExoError in one line: a :class:`UsageError` with exit status 2,
every other one (a run that failed) with status 1. Anything else is a bug and keeps
its traceback.
"""
from __future__ import annotations


class ExoError(Exception):
    """Base of exo-adrc's own errors."""


class UsageError(ExoError, ValueError):
    """What the user asked for cannot be done as asked: an unknown scenario, a malformed
    parameter file, a bad option or environment setting; one line."""


class Diverged(ExoError, ArithmeticError):
    """The closed loop diverged: a state of the plant or of the observer would be NaN or
    infinite."""


class MissingDataFile(ExoError, FileNotFoundError):
    """A data file the installed package should ship is not there."""
