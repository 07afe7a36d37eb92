import signal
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


def ctrl_c_reaches_it() -> None:
    """``preexec_fn`` for a child that a test stops with SIGINT, as Ctrl-C at a terminal would: a
    test run started in the background (``pytest &`` in a script, nohup) ignores SIGINT, and every
    child inherits that (the SIGINT then never reaches it: a sweep ran to its end, lcm-logger never
    stopped)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def scene():
    return load_scene()


@pytest.fixture(scope="session")
def robot(scene):
    return RobotModel(scene)


@pytest.fixture(scope="session")
def collision(robot):
    return CollisionModel(robot)


WALL_CLOCK = {"test_access", "test_app", "test_browser", "test_browser_reach", "test_browser_safety",
              "test_control_process", "test_foxglove_live", "test_lcm", "test_pacing", "test_page_updates", "test_plugin", "test_reach",
              "test_truth_app"}
"""The modules whose tests run in wall-clock time (a robot's period, a page drawing, a server)."""


def pytest_collection_modifyitems(config, items):
    """Under xdist (``-n auto --dist loadgroup``, the project's default) the wall-clock tests run
    one after another on one worker, so that no two of them share the machine's cores, while the
    simulated-time tests spread over every worker."""
    for item in items:
        if item.path.stem in WALL_CLOCK:
            item.add_marker(pytest.mark.xdist_group("wall_clock"))
