"""The real page in Debian's Chromium, driven by Playwright: what a person sees and does — the
robot renders, the controls reach the session, a grasp draws its plots and overlays from the
default camera with no error in the console, the plots fit a 1280×720 screen, a refusal shows
in the viewport, compared ghosts come and go, the finger labels and ½(φ₁+φ₂) tell one tick."""

import io
import math
import os
import re
import shutil
import time

import numpy as np
import pytest

from reflexviz.app.app import App
from reflexviz.app.overlays import CONTACT, NORMAL, NORMAL_LENGTH, angle_colour
from reflexviz.app.plots import ANGLE_COLOUR
from reflexviz.control.controller import Phase
from reflexviz.runtime.session import Session
from reflexviz.testing import CHROMIUM_FLAGS as FLAGS
from reflexviz.testing import Page, free_port

from conftest import wait

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
WIDTH, HEIGHT = 1280, 720

if not os.path.exists(CHROMIUM):
    if os.environ.get("CI"):
        raise RuntimeError("CI needs Debian's chromium for the browser tests (apt-get install -y chromium)")
    pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)", allow_module_level=True)

playwright = pytest.importorskip("playwright.sync_api")
pytestmark = pytest.mark.slow  # a browser per module, seconds per page

# viser draws its labels into the WebGL canvas, one textured quad per glyph. Before the page's
# scripts run, this keeps its three.js scenes (three's devtools hook) and each glyph's cell in
# the label atlas (viser's GlyphAtlas files them in a Map), so that LABELS_SHOWN can read back
# the text of the quads the canvas last drew.
LABEL_PROBE = """(() => {
  const probe = { scenes: [], glyphs: new Map() };
  window.__labels = probe;
  const hook = new EventTarget();
  hook.addEventListener("observe", (e) => { if (e.detail && e.detail.isScene) probe.scenes.push(e.detail); });
  window.__THREE_DEVTOOLS__ = hook;
  const set = Map.prototype.set;
  Map.prototype.set = function (key, cell) {
    if (typeof key === "string" && cell && typeof cell === "object" && "penToLeft" in cell && "u0" in cell)
      probe.glyphs.set(cell.u0 + "," + cell.v0, key);
    return set.call(this, key, cell);
  };
})();"""
# The shown labels' text (glyphs left to right, without spaces) and the page's text, at one instant.
LABELS_SHOWN = """() => {
  const probe = window.__labels, labels = [];
  for (const scene of probe.scenes) scene.traverse((o) => {
    const u = o.material && o.material.uniforms, a = o.geometry && o.geometry.attributes;
    if (!u || !u.uAtlas || !u.uLabelData || !a.aLabelIndex) return;
    const shown = u.uLabelData.value.image.data, glyphs = {};
    for (let i = 0; i < o.geometry.instanceCount; i++) {
      const label = a.aLabelIndex.array[i];
      if (shown[4 * label + 3] < 0.5) continue;  // a hidden label's quads collapse
      const uv = a.aUvRect.array[4 * i] + "," + a.aUvRect.array[4 * i + 1];
      (glyphs[label] ??= []).push([a.aRect.array[4 * i], probe.glyphs.get(uv) ?? "?"]);
    }
    for (const g of Object.values(glyphs)) labels.push(g.sort((p, q) => p[0] - q[0]).map((p) => p[1]).join(""));
  });
  return { labels, page: document.body.innerText };
}"""
PHI = re.compile(r"φ(\d)(-?\d+\.\d)°")  # a finger's label: φ1 6.2° (spaces taken out)
MEAN = re.compile(r"½\(φ₁\+φ₂\)=(-?\d+\.\d)°sensed")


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


def _near(image: np.ndarray, rgb, tolerance: float = 60.0) -> np.ndarray:
    """Pixels within ``tolerance`` (RGB distance) of a colour."""
    return np.linalg.norm(image - np.array(rgb, dtype=float), axis=2) < tolerance


def _drawn(on: np.ndarray, off: np.ndarray, rgb) -> int:
    """Pixels that showing something turned toward its colour (seen through the translucent
    object the colour is tinted, so: nearer to it by a clear step, not equal to it)."""
    target = np.array(rgb, dtype=float)
    closer = np.linalg.norm(off - target, axis=2) - np.linalg.norm(on - target, axis=2)
    return int(np.sum(closer > 60))


def _hex(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i:i + 2], 16) for i in (1, 3, 5))


def _project(camera, points: np.ndarray, box: dict) -> np.ndarray:
    """World points to page pixels through a browser's perspective camera (+z up)."""
    pos, target = np.array(camera.position), np.array(camera.look_at)
    f = (target - pos) / np.linalg.norm(target - pos)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = points - pos
    depth = d @ f
    t = math.tan(camera.fov / 2)
    x = (d @ r) / (depth * t * box["width"] / box["height"])
    y = (d @ u) / (depth * t)
    return np.stack([box["x"] + (x + 1) / 2 * box["width"], box["y"] + (1 - y) / 2 * box["height"]], axis=1)


# Resolves once the page has drawn ``n`` more animation frames (a page drawing in software takes
# up to seconds a frame: a wait on its frames, not on the clock).
FRAMES = """(n) => new Promise((done) => { let k = 0;
  const next = () => (++k >= n ? done(k) : requestAnimationFrame(next)); requestAnimationFrame(next); })"""


def frames(page, n: int = 3) -> None:
    """Until the page has drawn ``n`` more frames (what the server sent before is on screen by then)."""
    page.evaluate(FRAMES, n)


def until_image(shoot, differs, timeout: float = 30.0):
    """Screenshots (``shoot()``, one per drawn frame or two) until ``differs(image)``, or the last one
    at ``timeout``."""
    end = time.monotonic() + timeout
    while True:
        image = _image(shoot())
        if differs(image) or time.monotonic() > end:
            return image


def click_reset(app, page) -> None:
    """The page's Reset, clicked until the session's journal shows a reset applied after it (a
    click on a page busy drawing in software can be lost)."""
    session = app.session
    before = max((a.seq for a in session.journal), default=0)
    Page(app, page).click("Reset", until=lambda: any(a.seq > before and a.what == "reset" for a in session.journal)
                          and session.frame.phase is Phase.IDLE)


def reset(session) -> None:
    """Set-up: the robot home, the object back, the clock restarted — by the session's own request,
    waited for in its journal (the page's Reset button is tested on its own: a click on a page busy
    drawing in software can take seconds to land, and a wait for "idle at t < 1 s" then missed
    the one second in which it held)."""
    session.set_paused(False)  # a test that failed while paused must not hold the next one's reset
    seq = session.reset()
    assert wait(lambda: any(a.seq == seq for a in session.journal) and session.frame.phase is Phase.IDLE, 30)


@pytest.fixture(scope="module")
def pw():
    with playwright.sync_playwright() as p:  # one per module: the sync API allows only one at a time
        yield p


@pytest.fixture(scope="module")
def live(pw, tmp_path_factory):
    # A rotated box: the fingers touch off-antipodal and adjust, so the angles have a life.
    session = Session.simulated(record_dir=tmp_path_factory.mktemp("logs"), yaw=math.radians(25))
    app = App(session, port=free_port(), presets_dir=tmp_path_factory.mktemp("out") / "presets")
    app.start()
    ctx = pw.chromium.launch_persistent_context(
        str(tmp_path_factory.mktemp("chromium")), executable_path=CHROMIUM, args=FLAGS, headless=True,
        viewport={"width": WIDTH, "height": HEIGHT})
    page = ctx.new_page()
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.add_init_script(LABEL_PROBE)
    page.goto(app.url)
    Page(app, page).wait_until_connected()
    _scene_canvas(page)
    frames(page, 5)  # the software renderer's first frames (shaders, meshes) keep the page busy
    session.start()
    yield app, session, page, errors
    ctx.close()
    app.close()
    session.close()


def test_the_scene_renders_the_robot(live):
    app, session, page, _ = live
    canvas = _scene_canvas(page)
    with_robot = _image(canvas.screenshot())
    assert with_robot.std() > 10, "the 3D view is blank"
    model = session.frame.model
    robot_root = model.body("base_link").id
    robot = [f for b, f in app.view.bodies.items() if model.body_rootid[b] == robot_root]
    assert len(robot) >= 10
    for f in robot:
        f.visible = False
    try:
        without = until_image(canvas.screenshot, lambda im: (np.abs(with_robot - im).max(axis=2) > 30).mean() > 0.01)
    finally:
        for f in robot:
            f.visible = True
    changed = np.abs(with_robot - without).max(axis=2) > 30
    assert changed.mean() > 0.01, "hiding the robot changed nothing on screen: it was not rendered"


def test_method_and_a_field_set_in_the_page_reach_the_session(live):
    app, session, page, _ = live
    page.get_by_label("Method").first.click()
    page.get_by_role("option", name="pgd").click()
    assert wait(lambda: session.controller.params.method == "pgd"), "method did not reach the controller"
    page.get_by_role("tab", name="Tune").click()
    field = page.get_by_label("V_c closing (m/s)")
    field.fill("0.05")
    field.press("Enter")
    assert wait(lambda: session.controller.params.closing_speed == 0.05), "V_c did not reach the controller"
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_label("Method").first.click()
    page.get_by_role("option", name="cfgd").click()
    assert wait(lambda: session.controller.params.method == "cfgd")


def test_a_refused_value_shows_a_message_in_the_viewport(live):
    app, session, page, _ = live
    page.get_by_role("tab", name="Tune").click()
    try:
        field = page.get_by_label("Grip force (N)")
        field.fill("1000")
        field.press("Enter")
        toast = page.locator(".mantine-Notification-root", has_text="Grip force")
        toast.first.wait_for(state="visible", timeout=10_000)
        text = toast.first.inner_text()
        assert "1000" in text and "[0.5, 30.0] N" in text, text  # the field's label, the value and the range

        def inside() -> bool:  # once it has slid in (it enters from the left edge)
            box = toast.first.evaluate("e => e.getBoundingClientRect().toJSON()")
            return box["x"] >= 0 and box["y"] >= 0 and box["right"] <= WIDTH and box["bottom"] <= HEIGHT

        assert wait(inside, timeout=5.0), "the refusal is not inside the viewport"
        assert wait(lambda: field.input_value() == "4"), "the field does not show the value in force again"
        assert session.params.grip_force == 4.0
    finally:
        page.get_by_role("tab", name="Grasp").click()  # the next tests start where a user starts


def test_the_grasp_button_changes_the_mode_and_the_banner(live):
    app, session, page, _ = live
    assert page.inner_text("#reflexviz-mode").strip() == "IDLE"
    t0 = time.monotonic()
    page.get_by_role("button", name="Reflexive grasp").click()
    assert wait(lambda: session.frame.phase is Phase.CLOSING), "the session did not start closing"
    page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'closing'", timeout=10_000)
    assert time.monotonic() - t0 < 10
    click_reset(app, page)
    Page(app, page).wait_for_banner("idle")


def test_a_close_on_nothing_is_told_in_the_banner_inside_the_viewport(live):
    """From home the fingers close on air: the banner comes back to IDLE saying so (it used to
    stay CLOSING with no message), and the next motion clears it."""
    app, session, page, _ = live
    reset(session)
    page.get_by_role("button", name="Reflexive grasp").click()
    told = ("(() => { const b = document.querySelector('#reflexviz-mode');"
            " return b.dataset.mode === 'idle' && b.innerText.includes('closed on nothing'); })()")
    page.wait_for_function(told, timeout=60_000)
    banner = page.locator("#reflexviz-mode")
    text = banner.inner_text()
    assert text.startswith("IDLE") and "no contact on fingers 1 and 2" in text and "left_tip–right_tip" in text, text
    box = banner.bounding_box()
    assert box and box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= WIDTH and \
        box["y"] + box["height"] <= HEIGHT, box
    page.get_by_role("button", name="Home", exact=True).click()
    page.wait_for_function("!document.querySelector('#reflexviz-mode').innerText.includes('closed on nothing')",
                           timeout=30_000)
    assert wait(lambda: session.frame.phase is Phase.IDLE, 30)


def test_the_grasp_hotkey_and_a_second_viewer_leaving(live, pw, tmp_path):
    app, session, page, _ = live
    page.mouse.click(300, 300)  # focus the 3D view, not a field
    page.keyboard.press("g")
    assert wait(lambda: session.frame.phase is Phase.CLOSING), "the G hotkey did not start a grasp"
    click_reset(app, page)
    ctx = pw.chromium.launch_persistent_context(str(tmp_path / "second"), executable_path=CHROMIUM, args=FLAGS,
                                                headless=True)
    second = ctx.new_page()
    second.goto(app.url)
    second.wait_for_selector("#reflexviz-mode", timeout=60_000)
    assert wait(lambda: len(app.server.get_clients()) == 2)
    ctx.close()  # one viewer leaves
    assert wait(lambda: len(app.server.get_clients()) == 1)
    page.bring_to_front()  # the first browser's page, in front again (a page behind another is throttled)
    tick = session.frame.tick
    assert wait(lambda: session.frame.tick > tick + 20), "the session stopped when a viewer left"
    page.get_by_role("button", name="Reflexive grasp").click()
    page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'closing'", timeout=10_000)
    click_reset(app, page)


def test_a_grasp_draws_its_plots_and_overlays_with_no_console_error(live):
    app, session, page, errors = live
    click_reset(app, page)
    errors.clear()
    page.get_by_role("button", name="Reach + grasp").click()

    def both_touching() -> bool:  # stop with the fingers on the object, adjusting
        s = session.history.series()
        return s.t.size > 0 and np.sum(np.isfinite(s.mean_angle_deg)) > 100 and bool(
            session.frame.info is not None and session.frame.info.in_contact.all())
    assert wait(both_touching, 30), f"no two-finger contact (mode {session.frame.phase})"
    page.get_by_label("Pause").check()
    assert wait(lambda: session.frame.paused and session.frame.info.in_contact.all(), 5)
    page.locator("strong", has_text="paused").first.wait_for(state="visible", timeout=5_000)  # the readout says so

    # The plots tab at 1280×720: the three plots whole, the angle plot drawn in its colour.
    page.get_by_role("tab", name="Plots").click()
    charts = page.locator(".uplot")
    charts.nth(2).wait_for(state="visible", timeout=30_000)
    frames(page)
    assert charts.count() == 3
    for k in range(3):
        box = charts.nth(k).bounding_box()
        assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= HEIGHT, f"plot {k} not whole: {box}"
        assert box["x"] >= 0 and box["x"] + box["width"] <= WIDTH
    angle = until_image(charts.nth(0).locator("canvas").screenshot, lambda im: _near(im, _hex(ANGLE_COLOUR), 50).sum() > 40)
    drawn = _near(angle, _hex(ANGLE_COLOUR), 50).sum()
    assert drawn > 40, f"the angle plot shows {drawn} pixels of its series colour"

    # The default camera: around the fingertips, each overlay shows in its colour.
    page.get_by_role("tab", name="Grasp").click()
    canvas = _scene_canvas(page)
    box = canvas.bounding_box()
    camera = next(iter(app.server.get_clients().values())).camera
    info = session.frame.info
    tips = _project(camera, np.vstack([session.frame.tip_x, info.contacts]), box)
    corner, size = np.array([box["x"], box["y"]]), np.array([box["width"], box["height"]])
    assert np.all(tips > corner) and np.all(tips < corner + size), "the fingertips are out of the default view"
    lo, hi = np.maximum(tips.min(axis=0) - 70, corner), np.minimum(tips.max(axis=0) + 70, corner + size)
    clip = {"x": lo[0], "y": lo[1], "width": hi[0] - lo[0], "height": hi[1] - lo[1]}
    toggles = app.overlay_toggles
    # Pixels each must turn toward its colour: an arc is a thin line φ_i × its radius long, so a
    # grasp paused near antipodal draws a short one; a normal is a 3 cm arrow, shaded, short where
    # it points toward the camera (18 to 63 pixels seen); 0 is what an overlay not drawn gives.
    # An arc under 15° (the averaged decision adjusts nearer antipodal before the pause) is a few
    # pixels of a colour near the table's: then its handles must be shown, with their points.
    wide = float(np.max(info.angles)) >= math.radians(15.0)
    # The normals' arrows as the camera sees them: pointing toward it they are short.
    ends = _project(camera, np.vstack([info.contacts, info.contacts + NORMAL_LENGTH * info.normals]), box)
    seen = float(np.sum(np.linalg.norm(ends[2:] - ends[:2], axis=1)))  # px, both arrows
    # Paused where the force term of V_n leaves the tips, the contacts drew 25–26 pixels and the
    # normals 3–11 (seen through the translucent object, blended with what lies behind): the bars
    # below tell drawn from not drawn (0).
    least = {"contacts": 15, "normals": min(2.0, seen / 6), "angle arcs": 10 if wide else -1}
    assert all(a.visible for a in app.overlays.arcs) and all(np.ptp(np.asarray(a.points), axis=(0, 1)).max() > 0
                                                              for a in app.overlays.arcs)
    shown = {"contacts": CONTACT, "normals": NORMAL,
             "angle arcs": angle_colour(float(info.angles[0]), math.radians(session.params.stable_threshold_deg))}
    try:
        for t in toggles.values():
            t.value = False
        frames(page)
        off = _image(page.screenshot(clip=clip))
        for name in shown:
            toggles[name].value = True
        end = time.monotonic() + 20.0  # until the page has drawn them (a paused page redraws at the still rate)
        while True:
            on = _image(page.screenshot(clip=clip))
            gained = {name: _drawn(on, off, colour) for name, colour in shown.items()}
            if all(g > least[name] for name, g in gained.items()) or time.monotonic() > end:
                break
            frames(page, 1)
    finally:
        for t in toggles.values():
            t.value = True
    for name, g in gained.items():
        assert g > least[name], f"{name}: {g} pixels of its colour around the fingertips (at least {least[name]:.0f})"
    page.get_by_label("Pause").uncheck()
    assert wait(lambda: session.frame.phase in (Phase.LIFTING, Phase.HOLDING), 30)
    assert errors == [], errors


def test_the_finger_labels_and_the_mean_angle_tell_one_tick_while_a_grasp_runs(live):
    """What a person compares: the fingers' labels (φ1, φ2) at the tips and ½(φ₁+φ₂) sensed,
    wherever the page shows it, read from the page at one instant, many times while a grasp
    adjusts, lifts and holds (not paused): the labels' mean is the shown mean, to its printed
    rounding. With a noisy sensor φ moves by degrees from tick to tick, so two ticks apart show."""
    app, session, page, errors = live
    reset(session)
    errors.clear()
    page.get_by_role("button", name="Reach + grasp").click()
    assert wait(lambda: session.frame.info is not None and session.frame.info.in_contact.all(), 30), session.frame.phase
    compared, means, ticks, worst = 0, set(), [], []
    end = time.monotonic() + 60
    while time.monotonic() < end and compared < 25:
        shown = page.evaluate(LABELS_SHOWN)
        ticks.append(session.frame.tick)
        phis = {m.group(1): float(m.group(2)) for text in shown["labels"] for m in PHI.finditer(text)}
        everywhere = "\n".join(shown["labels"]) + "\n" + re.sub(r"[ \t]", "", shown["page"])
        mean = [float(m.group(1)) for m in MEAN.finditer(everywhere)]
        if len(phis) != 2 or not mean:
            continue
        compared += 1
        means.update(mean)
        worst.append((max(abs(np.mean(list(phis.values())) - m) for m in mean), shown["labels"], mean))
        tick = session.frame.tick
        assert wait(lambda: session.frame.tick >= tick + 20, 10)  # the next sample 20 ticks (0.1 s simulated) on
    assert not session.frame.paused and ticks[-1] > ticks[0] + 200  # running all along
    assert compared >= 10 and len(means) >= 5, (compared, means)  # many samples, and the angle moved
    far = max(worst, key=lambda w: w[0])
    assert far[0] <= 0.15, f"labels {far[1]} beside ½(φ₁+φ₂) {far[2]}: {far[0]:.2f}° apart; " + \
        f"{sum(w[0] > 0.15 for w in worst)} of {compared} samples disagree"
    assert errors == [], errors


def test_pages_opened_during_a_grasp_draw_it_with_no_console_error(live):
    """Tabs opened while the fingers touch, slide and lift: each gets the scene as it is at that
    moment, overlays and all, with a clean console (an overlay batch whose count of arrows had
    just changed reached a new page as points without their colours: "Invalid batched_colors
    length", and drew nothing)."""
    app, session, page, errors = live
    reset(session)
    page.get_by_role("button", name="Reach + grasp").click()
    assert wait(lambda: session.frame.info is not None and session.frame.info.in_contact.any(), 30), session.frame.phase
    phases = []
    for _ in range(3):
        tab, seen = page.context.new_page(), []
        tab.on("console", lambda m, seen=seen: seen.append(m.text) if m.type == "error" else None)
        phases.append(session.frame.phase.value)
        tab.goto(app.url)
        tab.wait_for_selector("#reflexviz-mode", timeout=60_000)
        frames(tab, 3)  # the scene and a few overlay updates arrive
        shown = tab.locator("#reflexviz-mode").inner_text()
        tab.close()
        assert seen == [], (phases[-1], seen)
        assert shown.strip(), "the new page shows no mode banner"
    assert errors == [], errors


def test_compare_ghosts_appear_beside_the_robot_and_clear(live):
    app, session, page, errors = live
    page.get_by_role("tab", name="Replay").click()
    page.get_by_role("button", name="Compare methods").click()
    page.locator(".mantine-Notification-root", has_text="simulating").first.wait_for(state="visible", timeout=10_000)
    assert wait(lambda: len(app.timeline.live_ghosts) == 2, 120), app.message.content
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Overview").click()
    canvas = _scene_canvas(page)
    frames(page, 5)  # the ghosts' meshes and the overview camera are drawn
    with_ghosts = _image(canvas.screenshot())
    page.get_by_role("tab", name="Replay").click()
    page.get_by_role("button", name="Clear ghosts").click()
    assert wait(lambda: app.timeline.live_ghosts == [])
    cleared = until_image(canvas.screenshot, lambda im: (np.abs(with_ghosts - im).max(axis=2) > 40).mean() > 0.02)
    changed = np.abs(with_ghosts - cleared).max(axis=2) > 40
    assert changed.mean() > 0.02, "clearing the ghosts changed nothing on screen"
    page.get_by_role("button", name="Back to live").click()
    assert errors == [], errors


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
    frames(page, 5)  # the static client builds its canvases, then draws the scene
    # The page's pixels in the canvas's box (an element's screenshot waits for it to hold still
    # across frames, which a page drawing in software at seconds a frame takes long to show).
    shot = until_image(lambda: page.screenshot(clip=_scene_canvas(page).bounding_box()), lambda im: im.std() > 10 and
                       (np.abs(im - np.array([191, 191, 199])).max(axis=2) < 40).mean() > 0.003)
    ctx.close()
    assert shot.std() > 10, "the exported replay shows a blank scene"
    # The robot (light grey links) is in the picture, not only the table.
    grey = (np.abs(shot - np.array([191, 191, 199])).max(axis=2) < 40).mean()
    assert grey > 0.003


def test_the_three_finger_robot_shows_three_finger_labels_and_the_mean_of_their_angles(pw, tmp_path):
    """The second built-in robot (scenes/arm6.toml) in the page: a grasp on it shows a label at
    each of its three tips, φ1 φ2 φ3, and the mean of φᵢ under them."""
    session = Session.simulated(scene="arm6", record_dir=None)
    app = App(session, port=8460, presets_dir=tmp_path / "presets")
    app.start()
    ctx = pw.chromium.launch_persistent_context(str(tmp_path / "chromium"), executable_path=CHROMIUM, args=FLAGS,
                                                headless=True, viewport={"width": WIDTH, "height": HEIGHT})
    try:
        page = ctx.new_page()
        page.add_init_script(LABEL_PROBE)
        page.goto(app.url)
        page.wait_for_selector("#reflexviz-mode", timeout=60_000)
        _scene_canvas(page)
        session.start()
        page.get_by_role("button", name="Reach + grasp").click()
        assert wait(lambda: session.frame.info is not None and session.frame.info.in_contact.all(), 30), \
            session.frame.phase
        seen: set[str] = set()
        means = 0
        end = time.monotonic() + 45
        while time.monotonic() < end and (len(seen) < 3 or not means):
            shown = page.evaluate(LABELS_SHOWN)
            seen |= {m.group(1) for text in shown["labels"] for m in PHI.finditer(text)}
            means += sum("meanofφ" in text.replace(" ", "") for text in shown["labels"])
            time.sleep(0.2)
        assert seen == {"1", "2", "3"} and means, (seen, means)
    finally:
        ctx.close()
        app.close()
        session.close()
