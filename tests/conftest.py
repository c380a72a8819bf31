import pytest

from exo_plant.model import ExoskeletonModel, PlantParams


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
