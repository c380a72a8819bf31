"""The environment of every process of a run: the domain, the host-only Fast DDS profile
(fastdds.xml) and its settings, set for this process while a block lasts."""
from __future__ import annotations

import contextlib
import os

from exo_common.data import package_file

FASTDDS_PROFILE = package_file("exo_bringup", "fastdds.xml")


# Unset for every process of a run: rcl still honours ROS_LOCALHOST_ONLY, which Jazzy
# deprecated, and 1 (common in older set-ups) overrides the discovery range and opens UDP
# on every interface; 0 would print rcl's deprecation warning in every process.
CLEARED = ("ROS_LOCALHOST_ONLY",)


def cleared(variables) -> dict[str, str]:
    """``variables`` (an environment) without the CLEARED ones: a run's child's base."""
    return {key: value for key, value in variables.items() if key not in CLEARED}


def ros_environment(domain_id: int, profile=None) -> dict[str, str]:
    """The ROS 2 variables of every process of a run (and of ``exo bench``'s ping-pong),
    with the Fast DDS ``profile`` (default: the shipped host-only FASTDDS_PROFILE)."""
    return {"ROS_DOMAIN_ID": str(domain_id),
            # the profile's host-only transports decide (fastdds.xml): LOCALHOST would
            # make rmw_fastrtps add a UDP transport on every interface
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
            "ROS_STATIC_PEERS": "",  # any peer named there would be on another host
            "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
            # publish() writes in the calling thread: no hand-off to a sender thread on
            # the 1 kHz path (ASYNCHRONOUS halves the lockstep rate)
            "RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS",
            "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile or FASTDDS_PROFILE)}


@contextlib.contextmanager
def environment(values: dict[str, str]):
    """Set environment variables for the duration of the block, and unset the CLEARED
    ones, then restore them all."""
    saved = {key: os.environ.get(key) for key in (*values, *CLEARED)}
    for key in CLEARED:
        os.environ.pop(key, None)
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
