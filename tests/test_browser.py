"""The real page in Debian's Chromium, driven by Playwright: it renders the robot, and its
buttons, dropdown and fields reach the server-side session."""

import io
import os
import shutil
import time

import numpy as np
import pytest

from reflexviz.app.app import App
from reflexviz.runtime.session import Session
from reflexviz.control.controller import Phase

from conftest import wait

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
         "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Debian's chromium for the browser tests (apt-get install -y chromium)")
    pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)", allow_module_level=True)

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.slow  # a browser per module, seconds per page


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float)


def _scene_canvas(page):
    """The 3D view: the largest canvas on the page (uPlot draws on small ones)."""
    page.locator("canvas").first.wait_for(state="attached", timeout=30_000)

    def area(c):
        box = c.bounding_box()
        return 0 if box is None else box["width"] * box["height"]

    return max(page.locator("canvas").all(), key=area)


@pytest.fixture(scope="module")
def pw():
    with playwright.sync_playwright() as p:  # one per module: the sync API allows only one at a time
        yield p


@pytest.fixture(scope="module")
def live(pw, tmp_path_factory):
    session = Session.simulated(record_dir=tmp_path_factory.mktemp("logs"))
    app = App(session, port=8400)
    session.start()
    app.start()
    ctx = pw.chromium.launch_persistent_context(
        str(tmp_path_factory.mktemp("chromium")), executable_path=CHROMIUM, args=FLAGS, headless=True,
        viewport={"width": 1280, "height": 800})
    page = ctx.new_page()
    page.goto(app.url)
    page.wait_for_selector("#reflexviz-mode", timeout=60_000)
    yield app, session, page
    ctx.close()
    app.close()
    session.close()


def test_the_scene_renders_the_robot(live):
    app, session, page = live
    time.sleep(3.0)  # let the software renderer draw the meshes
    canvas = _scene_canvas(page)
    with_robot = _image(canvas.screenshot())
    assert with_robot.std() > 10, "the 3D view is blank"
    model = session.frame.model
    robot_root = model.body("base_link").id
    robot = [f for b, f in app.view.bodies.items() if model.body_rootid[b] == robot_root]
    assert len(robot) >= 10
    for f in robot:
        f.visible = False
    time.sleep(1.5)
    without = _image(canvas.screenshot())
    for f in robot:
        f.visible = True
    changed = np.abs(with_robot - without).max(axis=2) > 30
    assert changed.mean() > 0.01, "hiding the robot changed nothing on screen: it was not rendered"


def test_method_and_a_field_set_in_the_page_reach_the_session(live):
    app, session, page = live
    page.get_by_label("Method").first.click()
    page.get_by_role("option", name="pgd").click()
    assert wait(lambda: session.controller.params.method == "pgd"), "method did not reach the controller"
    field = page.get_by_label("V_c closing (m/s)")
    field.fill("0.05")
    field.press("Enter")
    assert wait(lambda: session.controller.params.closing_speed == 0.05), "V_c did not reach the controller"


def test_the_grasp_button_changes_the_mode_and_the_banner(live):
    app, session, page = live
    assert page.inner_text("#reflexviz-mode").strip() == "IDLE"
    t0 = time.monotonic()
    page.get_by_role("button", name="Reflexive grasp").click()
    assert wait(lambda: session.frame.phase is Phase.CLOSING), "the session did not start closing"
    page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'closing'", timeout=10_000)
    assert time.monotonic() - t0 < 10
    page.get_by_role("button", name="Reset").click()
    page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'idle'", timeout=10_000)


def test_the_grasp_hotkey_and_a_second_viewer_leaving(live, pw, tmp_path):
    app, session, page = live
    page.mouse.click(300, 650)  # focus the 3D view, not a field
    page.keyboard.press("g")
    assert wait(lambda: session.frame.phase is Phase.CLOSING), "the G hotkey did not start a grasp"
    page.get_by_role("button", name="Reset").click()
    assert wait(lambda: session.frame.phase is Phase.IDLE)
    ctx = pw.chromium.launch_persistent_context(str(tmp_path / "second"), executable_path=CHROMIUM, args=FLAGS,
                                                headless=True)
    second = ctx.new_page()
    second.goto(app.url)
    second.wait_for_selector("#reflexviz-mode", timeout=60_000)
    assert wait(lambda: len(app.server.get_clients()) == 2)
    ctx.close()  # one viewer leaves
    assert wait(lambda: len(app.server.get_clients()) == 1)
    tick = session.frame.tick
    assert wait(lambda: session.frame.tick > tick + 20), "the session stopped when a viewer left"
    page.get_by_role("button", name="Reflexive grasp").click()
    page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'closing'", timeout=10_000)
    page.get_by_role("button", name="Reset").click()


def test_an_exported_replay_opens_from_a_file_and_renders(pw, tmp_path):
    from reflexviz.app.export import export_replay
    from reflexviz.recording import Recording
    from reflexviz.studies.episode import EpisodeConfig, run_episode

    log = tmp_path / "e.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, log=log))
    html = export_replay(Recording.load(log), tmp_path / "export")
    ctx = pw.chromium.launch_persistent_context(
        str(tmp_path / "profile"), executable_path=CHROMIUM, args=FLAGS, headless=True,
        viewport={"width": 1000, "height": 700})
    page = ctx.new_page()
    page.goto(html.as_uri())  # from disk: no server, no Python
    assert "cfgd" in page.inner_text("#reflexviz-export")
    time.sleep(3.0)
    shot = _image(_scene_canvas(page).screenshot())
    ctx.close()
    assert shot.std() > 10, "the exported replay shows a blank scene"
    # The robot (light grey links) is in the picture, not only the table.
    grey = (np.abs(shot - np.array([191, 191, 199])).max(axis=2) < 40).mean()
    assert grey > 0.003
