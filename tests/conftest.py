import pytest

from reflexviz.robot import CollisionModel, RobotModel, load_scene


@pytest.fixture(scope="session")
def scene():
    return load_scene()


@pytest.fixture(scope="session")
def robot(scene):
    return RobotModel(scene)


@pytest.fixture(scope="session")
def collision(robot):
    return CollisionModel(robot)
