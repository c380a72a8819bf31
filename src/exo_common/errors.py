"""The one base of every exception exo-adrc raises on purpose.

Each error also subclasses the builtin it is a kind of (as python-control's
``exception.py`` does), so ``except ValueError`` still catches a bad value, and
``except ExoError`` catches every error of ours and nothing else.
"""
from __future__ import annotations


class ExoError(Exception):
    """Base of exo-adrc's own errors."""


class MissingDataFile(ExoError, FileNotFoundError):
    """A data file the installed package should ship is not there."""
