import time

import pytest

from reflexviz.robot import CollisionModel, RobotModel, load_scene


def wait(predicate, timeout: float = 10.0, every: float = 0.005) -> bool:
    """Poll ``predicate`` until it holds or ``timeout`` seconds pass; whether it held."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(every)
    return False


@pytest.fixture(scope="session")
def scene():
    return load_scene()


@pytest.fixture(scope="session")
def robot(scene):
    return RobotModel(scene)


@pytest.fixture(scope="session")
def collision(robot):
    return CollisionModel(robot)
