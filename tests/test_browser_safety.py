"""The hardware page in Debian's Chromium, driven by Playwright, against ``reflexviz sim-server``:
the banner and the Safety panel show one safety state (no robot, disarmed, armed, fault,
e-stopped), motion requests are refused during FAULT and E-STOP, and the robot-link indicator
turns red when the robot goes and green when it comes back."""

import itertools
import os
import shutil
import signal
import subprocess
import sys

import pytest

from reflexviz.app.app import App
from reflexviz.backends.base import SafetyState
from reflexviz.config import BridgeSettings
from reflexviz.control.controller import Phase
from reflexviz.runtime.session import Session

from reflexviz.testing import free_port

from conftest import wait

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Debian's chromium for the browser tests (apt-get install -y chromium)")
    pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)", allow_module_level=True)

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.slow  # a browser and a robot process per module
_ids = itertools.count()


class StandIn:
    """``reflexviz sim-server`` on channels of its own, to start and kill."""

    def __init__(self, bridge: BridgeSettings):
        self.bridge, self.process = bridge, None

    def start(self) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", self.bridge.url,
             "--bridge.channel-prefix", self.bridge.channel_prefix, "--yaw", "20"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def kill(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=10)


@pytest.fixture(scope="module")
def pw():
    with playwright.sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def robot_page(pw, tmp_path_factory):
    bridge = BridgeSettings(channel_prefix=f"BS{os.getpid()}_{next(_ids)}_")
    robot = StandIn(bridge)
    session = Session.on_robot(record_dir=None, bridge=bridge)
    app = App(session, port=free_port(), presets_dir=tmp_path_factory.mktemp("out") / "presets")
    session.start()
    app.start()
    ctx = pw.chromium.launch_persistent_context(
        str(tmp_path_factory.mktemp("chromium")), executable_path=CHROMIUM, args=FLAGS, headless=True,
        viewport={"width": 1280, "height": 900})
    page = ctx.new_page()
    page.goto(app.url)
    page.wait_for_selector("#reflexviz-link", timeout=60_000)
    page.evaluate("1")  # the page has taken in the scene (seconds on a loaded machine)
    yield app, session, page, robot
    ctx.close()
    app.close()
    session.close()
    robot.kill()


def attribute(page, selector: str, name: str, value: str, timeout_ms: int = 30_000) -> None:
    """Wait until the page's element ``selector`` has ``data-<name>`` = ``value``."""
    try:
        page.wait_for_function(
            f"(() => {{ const e = document.querySelector({selector!r}); return e && e.dataset[{name!r}] === {value!r}; }})()",
            timeout=timeout_ms, polling=100)  # by time: a page rendering in software may skip frames
    except playwright.TimeoutError:
        shown = page.evaluate(f"(() => {{ const e = document.querySelector({selector!r}); return e ? e.outerHTML : 'none'; }})()")
        raise AssertionError(f"{selector} never had data-{name}={value!r}; the page shows {shown[:300]}") from None


def click(page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def test_without_a_robot_the_page_says_so_and_the_link_comes_up_by_itself(robot_page):
    app, session, page, robot = robot_page
    attribute(page, "#reflexviz-mode", "safety", "no robot")
    attribute(page, "#reflexviz-link", "link", "lost")
    assert "no robot" in page.inner_text("#reflexviz-mode").lower()
    click(page, "Reflexive grasp")
    page.get_by_text("Refused: no robot", exact=False).wait_for(timeout=10_000)
    robot.start()
    attribute(page, "#reflexviz-link", "link", "up", timeout_ms=60_000)
    attribute(page, "#reflexviz-safety", "state", "disarmed")
    page.wait_for_function("!document.querySelector('#reflexviz-mode').dataset.safety", timeout=10_000, polling=100)
    assert page.inner_text("#reflexviz-mode").strip() == "IDLE"
    link = page.inner_text("#reflexviz-link")
    assert "joint state" in link and " ms" in link and "never" not in link  # live ages


def test_fault_banner_refuses_motion_until_a_re_arm_and_the_link_indicator_turns_red(robot_page):
    app, session, page, robot = robot_page
    click(page, "Arm")
    attribute(page, "#reflexviz-safety", "state", "armed")
    robot.kill()  # the link is cut mid-session
    attribute(page, "#reflexviz-mode", "safety", "fault")
    attribute(page, "#reflexviz-link", "link", "lost")
    attribute(page, "#reflexviz-safety", "state", "fault")
    assert "re-arm" in page.inner_text("#reflexviz-mode")
    page.mouse.click(300, 700)  # focus the 3D view, not a field
    page.keyboard.press("g")
    click(page, "Reflexive grasp")
    page.get_by_text("nothing moves until you re-arm", exact=False).first.wait_for(timeout=10_000)
    assert session.frame.phase is Phase.FAULT and session.frame.safety.state is SafetyState.FAULT
    robot.start()  # the robot comes back: the link recovers, the fault stays until a re-arm
    attribute(page, "#reflexviz-link", "link", "up", timeout_ms=60_000)
    attribute(page, "#reflexviz-mode", "safety", "fault")
    click(page, "Arm")
    attribute(page, "#reflexviz-safety", "state", "armed")
    page.wait_for_function("!document.querySelector('#reflexviz-mode').dataset.safety", timeout=10_000, polling=100)
    assert wait(lambda: session.frame.phase is Phase.IDLE)


def test_estop_banner_refuses_motion_until_a_re_arm(robot_page):
    app, session, page, robot = robot_page
    attribute(page, "#reflexviz-safety", "state", "armed")
    click(page, "E-stop")
    attribute(page, "#reflexviz-mode", "safety", "e-stopped")
    assert "E-STOP" in page.inner_text("#reflexviz-mode")
    attribute(page, "#reflexviz-safety", "state", "e-stopped")
    click(page, "Reflexive grasp")
    page.get_by_text("e-stopped: nothing moves", exact=False).first.wait_for(timeout=10_000)
    click(page, "Reach + grasp")
    assert session.frame.phase is Phase.IDLE and session.frame.safety.state is SafetyState.ESTOPPED
    click(page, "Arm")
    attribute(page, "#reflexviz-safety", "state", "armed")
    click(page, "Reflexive grasp")  # armed again: motion is allowed
    assert wait(lambda: session.frame.phase is Phase.CLOSING), session.frame.phase
    attribute(page, "#reflexviz-mode", "mode", "closing")
    page.mouse.click(300, 700)
    page.keyboard.press("e")  # the E hotkey stops it
    attribute(page, "#reflexviz-mode", "safety", "e-stopped")
    assert wait(lambda: session.frame.phase is Phase.IDLE)


FAULT_SEEN_S = 2.0  # the server's fault decision → the banner's FAULT painted, the hand moving (old page: 3.2–4.3 s)


def test_a_robot_lost_mid_reach_is_shown_faulted_on_the_page_soon_after_the_server_decides(robot_page):
    """The page is cheap enough that a fault reaches its screen at once: the sim-server killed
    while the armed hand reaches (the page drawing it), the banner's FAULT is painted within
    FAULT_SEEN_S of the server's decision, in the viewport (timed in the page, on the wall clock
    the server shares). Load average 7–8: 0.2–1.2 s; the page before issue 23, 3.2–4.3 s (this test
    failed on it at 4.26 s)."""
    import time

    import numpy as np

    from reflexviz.bench import PAGE_PROBE, STAND_IN_TARGET, _seen

    app, session, page, robot = robot_page
    if robot.process is None or robot.process.poll() is not None:
        robot.start()
    attribute(page, "#reflexviz-link", "link", "up", timeout_ms=60_000)
    click(page, "Arm")
    attribute(page, "#reflexviz-safety", "state", "armed")
    page.evaluate(PAGE_PROBE)
    session.reach(target=np.array(STAND_IN_TARGET))
    assert wait(lambda: session.frame.phase is Phase.REACHING)
    tick = session.frame.tick
    assert wait(lambda: session.frame.tick > tick + 100)  # half a second on the way: the page draws the hand moving
    page.evaluate("window.__watch('safety', 'fault')")
    decided: list[float] = []
    session.on_frame(lambda f: decided.append(time.time())
                     if f.safety.state is SafetyState.FAULT and not decided else None)
    robot.kill()
    seen = _seen(page, 30.0)
    assert decided and seen is not None, "the fault never reached the page"
    shown = f"in the DOM {seen[0] - decided[0]:.2f} s, painted {seen[1] - decided[0]:.2f} s after the decision " \
            f"(load average {os.getloadavg()[0]:.1f})"
    print(shown)
    assert seen[1] - decided[0] <= FAULT_SEEN_S, shown
    banner = page.locator("#reflexviz-mode")
    assert "FAULT" in banner.inner_text()
    box, viewport = banner.bounding_box(), page.viewport_size
    assert box is not None and box["x"] >= 0 and box["y"] >= 0 and \
        box["x"] + box["width"] <= viewport["width"] and box["y"] + box["height"] <= viewport["height"]
