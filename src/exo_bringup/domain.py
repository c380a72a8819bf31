"""A ROS_DOMAIN_ID for one run: the environment's, else one no other exo run holds.

Each run holds an exclusive lock file for its domain while it lives, so two
``exo run`` on one host never share a domain. The range avoids the low IDs most
ROS 2 users work in. The lease keeps runs apart; it is no security boundary: the
host-only transports (fastdds.xml, docs/safety.md) keep other hosts out.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

from exo_common.errors import ExoError, UsageError

FIRST, LAST = 101, 232  # Fast DDS's highest usable domain with default ports is 232
LOCK_DIR = Path(tempfile.gettempdir()) / "exo-adrc-domains"


class DomainError(ExoError, RuntimeError):
    """No ROS domain for this run: the one asked for is taken, none is free, or the lock
    directory cannot be used; one line."""


class InvalidDomainId(UsageError, DomainError):
    """ROS_DOMAIN_ID is set to something that is not a usable domain ID."""


class DomainLease:
    """A domain ID held until :meth:`release` (or process exit)."""

    def __init__(self, domain_id: int, handle=None):
        self.domain_id = domain_id
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def _lock_dir() -> Path:
    """LOCK_DIR, created if need be; DomainError if this process cannot use it."""
    try:
        LOCK_DIR.mkdir(exist_ok=True)
    except OSError as err:
        raise DomainError(f"cannot use the domain lock directory {LOCK_DIR}: "
                          f"{err.strerror}") from None
    if not os.access(LOCK_DIR, os.W_OK):
        raise DomainError(f"cannot use the domain lock directory {LOCK_DIR}: not writable "
                          "(another user's?); point TMPDIR elsewhere")
    return LOCK_DIR


def _try_lock(directory: Path, domain: int):
    """The lock file's handle if this process now holds ``domain``, else None."""
    try:
        handle = open(directory / f"{domain}.lock", "a")  # "a": never truncates
    except PermissionError:
        return None  # another user's lock file: their run holds or held the domain
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


def lease_domain(environ=os.environ) -> DomainLease:
    """The ROS_DOMAIN_ID from ``environ`` when set, else a free one from FIRST..LAST.

    Either way the domain is locked for the run; a domain another exo run holds
    is refused (two runs on one domain would mix)."""
    given = environ.get("ROS_DOMAIN_ID", "").strip()
    if given:
        if not given.isdigit() or not 0 <= int(given) <= LAST:
            raise InvalidDomainId(f"ROS_DOMAIN_ID={given!r}: expected an integer in 0..{LAST}")
        handle = _try_lock(_lock_dir(), int(given))
        if handle is None:
            raise DomainError(f"ROS_DOMAIN_ID={given} is in use by another exo run; unset it "
                              "to get a free domain")
        return DomainLease(int(given), handle)
    directory = _lock_dir()
    start = FIRST + os.getpid() % (LAST - FIRST + 1)
    for offset in range(LAST - FIRST + 1):
        domain = FIRST + (start - FIRST + offset) % (LAST - FIRST + 1)
        handle = _try_lock(directory, domain)
        if handle is not None:
            return DomainLease(domain, handle)
    raise DomainError(f"no free ROS domain in {FIRST}..{LAST}: {LAST - FIRST + 1} exo runs "
                      "are running")
