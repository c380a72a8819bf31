import os

import pytest
from hypothesis import settings

from exo_bringup.environment import FASTDDS_PROFILE
from exo_plant.model import ExoskeletonModel, PlantParams

# Fast DDS reads its XML profile once per process, at the first participant: this process
# runs graphs in-process (their orchestrator checks its own sockets, network.py), so every
# participant it makes gets a run's host-only profile, whichever test makes the first one.
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)

# Property tests: the same examples on every run (a result, and a mutation score, that can
# be reproduced), and no per-example deadline (tests never assert wall-clock speed).
settings.register_profile("exo", derandomize=True, deadline=None)
settings.load_profile("exo")


@pytest.fixture(params=["paper", "textbook"])
def model(request):
    return ExoskeletonModel(PlantParams(variant=request.param))


@pytest.fixture
def textbook():
    return ExoskeletonModel(PlantParams(variant="textbook"))


@pytest.fixture
def graph():
    """A private ROS 2 context on a leased domain (tests/rosutil.py); imported only here, so
    tests that start no ROS node never load rclpy."""
    from tests.rosutil import Graph

    g = Graph()
    yield g
    g.close()
