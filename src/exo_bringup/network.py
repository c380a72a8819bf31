"""Where the processes of a run listen: their sockets, read from /proc, and the check that
every one is on this host.

A run's Fast DDS profile (fastdds.xml) keeps DDS on the loopback interface and shared
memory. A profile a user gives (``exo run --fastdds-profile``) may open other interfaces;
what the processes actually bound is the evidence, whatever the profile says, so the
orchestrator reads their sockets once the graph is connected and refuses the run when
one is bound beyond loopback (docs/safety.md).

Linux only: /proc/PID/fd links a socket to its inode, /proc/net/{udp,udp6,tcp,tcp6} give
each inode's local address. UDP sockets are all listening; TCP ones only in state LISTEN.
"""
from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass

from exo_common.errors import UsageError

_TABLES = (("udp", "/proc/net/udp"), ("udp", "/proc/net/udp6"),
           ("tcp", "/proc/net/tcp"), ("tcp", "/proc/net/tcp6"))
_TCP_LISTEN = "0A"


class ExposedRun(UsageError):
    """A process of the run listens beyond this host."""


@dataclass(frozen=True)
class Endpoint:
    """A socket a process listens on."""

    process: str
    protocol: str   # "udp" or "tcp"
    address: ipaddress.IPv4Address | ipaddress.IPv6Address
    port: int

    @property
    def host_only(self) -> bool:
        """Bound to loopback, or to a multicast group: a group socket receives only what
        arrives for the group, and Fast DDS answers through its unicast transports."""
        return self.address.is_loopback or self.address.is_multicast

    def __str__(self) -> str:
        host = f"[{self.address}]" if self.address.version == 6 else str(self.address)
        return f"{self.process} {self.protocol} {host}:{self.port}"


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address, or the name localhost) is this host's loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # another host name
        return False


def _address(text: str):
    """A /proc/net address: IPv4 as one little-endian word, IPv6 as four."""
    raw = bytes.fromhex(text)
    if len(raw) == 4:
        return ipaddress.IPv4Address(raw[::-1])
    return ipaddress.IPv6Address(b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))


def _listening_sockets() -> dict[int, tuple[str, object, int]]:
    """inode -> (protocol, address, port) of every listening socket of this network
    namespace."""
    sockets = {}
    for protocol, path in _TABLES:
        try:
            with open(path, encoding="ascii") as table:
                next(table)  # the header
                for line in table:
                    fields = line.split()
                    if protocol == "tcp" and fields[3] != _TCP_LISTEN:
                        continue
                    host, port = fields[1].split(":")
                    sockets[int(fields[9])] = (protocol, _address(host), int(port, 16))
        except FileNotFoundError:  # no IPv6 in this kernel
            continue
    return sockets


def _socket_inodes(pid: int) -> set[int]:
    inodes = set()
    try:
        descriptors = os.listdir(f"/proc/{pid}/fd")
    except FileNotFoundError:  # the process has exited
        return inodes
    for descriptor in descriptors:
        try:
            target = os.readlink(f"/proc/{pid}/fd/{descriptor}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(int(target[8:-1]))
    return inodes


def endpoints(processes: dict[str, int]) -> list[Endpoint]:
    """Every socket each process (name -> pid) listens on, sorted."""
    sockets = _listening_sockets()
    found = []
    for name, pid in processes.items():
        for inode in _socket_inodes(pid):
            if inode in sockets:
                found.append(Endpoint(name, *sockets[inode]))
    return sorted(found, key=lambda e: (e.process, e.protocol, e.address.packed, e.port))


def check_host_only(found: list[Endpoint], profile, opened=frozenset()) -> str:
    """One line saying where the run listens; ExposedRun (exit 2) naming the ``profile``
    and every endpoint beyond this host, except the TCP ports ``opened`` on purpose, as
    (process, port) pairs (the live view's server bound with --foxglove-host)."""
    exposed = [e for e in found if not e.host_only
               and not (e.protocol == "tcp" and (e.process, e.port) in opened)]
    if exposed:
        processes = sorted({e.process for e in exposed})
        raise ExposedRun(f"the Fast DDS profile {profile} opens interfaces beyond this "
                         f"host: {len(exposed)} sockets of {', '.join(processes)} on "
                         f"{_addresses(exposed)} (first: {exposed[0]}); a run listens on "
                         "loopback and shared memory only (docs/safety.md)")
    return (f"network: host only: {len(found)} sockets of the run, on {_addresses(found)}, "
            "and shared memory")


def _addresses(found: list[Endpoint]) -> str:
    addresses = sorted({e.address for e in found}, key=lambda a: (a.version, a.packed))
    return ", ".join(f"multicast group {a}" if a.is_multicast else str(a)
                     for a in addresses) or "none"
