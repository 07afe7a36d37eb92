"""The hardware page's reach target in Debian's Chromium, against ``reflexviz sim-server``: the
target starts at the scene's object place, a typed target out of the arm's reach is
refused with a toast and put back, and Reach + grasp / Release, clicked three times with the
fingers left to open wide in between, reaches HOLDING each time."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from reflexviz.app.app import App
from reflexviz.config import BridgeSettings
from reflexviz.runtime.session import Session

from reflexviz.testing import free_port

from conftest import wait
from test_browser_safety import CHROMIUM, FLAGS, attribute

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.slow  # a browser and a robot process


def click(page, name: str) -> None:
    """A button, given the time a page drawing a moving robot in software takes to answer on a
    loaded machine (minutes of grasps redraw the scene at the render rate)."""
    page.get_by_role("button", name=name, exact=True).click(timeout=120_000)


@pytest.fixture(scope="module")
def page_on_robot(tmp_path_factory):
    bridge = BridgeSettings(channel_prefix=f"BR{os.getpid()}_")
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", bridge.url,
                               "--bridge.channel-prefix", bridge.channel_prefix],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    session = Session.on_robot(record_dir=None, bridge=bridge)
    app = App(session, port=free_port(), presets_dir=tmp_path_factory.mktemp("out") / "presets")
    session.start()
    app.start()
    try:
        with playwright.sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                str(tmp_path_factory.mktemp("chromium")), executable_path=CHROMIUM, args=FLAGS, headless=True,
                viewport={"width": 1280, "height": 900})  # as test_browser_safety.py
            page = ctx.new_page()
            page.goto(app.url)
            page.wait_for_selector("#reflexviz-link", timeout=60_000)
            attribute(page, "#reflexviz-link", "link", "up", timeout_ms=60_000)
            yield app, session, page
            ctx.close()
    finally:
        app.close()
        session.close()
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=10)


def test_the_target_starts_at_the_object_place_and_an_unreachable_one_is_refused(page_on_robot):
    app, session, page = page_on_robot
    x = page.get_by_label("Reach target (m)")  # (the marker's label is drawn in WebGL: test_reach.py reads it)
    assert float(x.input_value()) == 0.5
    np.testing.assert_allclose(app.reach_target.marker.position, [0.5, 0.0, 0.05])
    x.fill("1.2")
    x.press("Enter")
    toast = page.locator(".mantine-Notification-root", has_text="out of the arm's reach")
    toast.first.wait_for(state="visible", timeout=10_000)
    assert "past 0.747 m" in toast.first.inner_text()
    page.wait_for_function("v => document.getElementById(v).value === '0.5'", arg=x.get_attribute("id"),
                           timeout=10_000, polling=100)  # the field put back
    np.testing.assert_allclose(app.reach_target.value, [0.5, 0.0, 0.05])


def test_three_reach_and_grasp_release_home_cycles_each_reach_holding(page_on_robot):
    app, session, page = page_on_robot
    click(page, "Arm")
    attribute(page, "#reflexviz-safety", "state", "armed")
    fingers, home = session.robot.finger_joints, session.robot.spec.home
    for cycle in range(3):
        click(page, "Reach + grasp")
        attribute(page, "#reflexviz-mode", "mode", "holding", timeout_ms=60_000)
        click(page, "Release")
        attribute(page, "#reflexviz-mode", "mode", "idle", timeout_ms=60_000)  # opened to the home posture
        assert np.abs(session.frame.q[fingers] - home[fingers]).max() < 0.02, (cycle, session.frame.q[fingers])
        click(page, "Home")
        attribute(page, "#reflexviz-mode", "mode", "homing", timeout_ms=60_000)
        attribute(page, "#reflexviz-mode", "mode", "idle", timeout_ms=60_000)
        assert np.abs(session.frame.q - home).max() < 0.05, (cycle, session.frame.q - home)
    assert session.frame.safety.malformed == 0
