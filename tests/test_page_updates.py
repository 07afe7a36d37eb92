"""What the app sends the page: nothing for a frame that shows nothing new, a pose only when it
moved by more than the page shows, the plots at most every PLOT_PERIOD_S, and a draw at once
when the shown state changes but only at the still rate while nothing moves (the browser layer
is test_browser.py and test_browser_safety.py)."""

from dataclasses import replace

import numpy as np
import pytest
import viser

from reflexviz.app.app import PLOT_EVERY, PLOT_PERIOD_S, App
from reflexviz.app.changes import POSITION_EPS_M, ViewRate, assign, moved
from reflexviz.config import ViewSettings
from reflexviz.runtime.session import Session

GUI_ONLY = (viser._messages.GuiUpdateMessage,)


class Sent:
    """The messages the app queues for every page (viser's broadcast queue), as they are queued."""

    def __init__(self, server: viser.ViserServer):
        self.messages: list = []
        ws = server._websock_server
        queue = ws.queue_message
        ws.queue_message = lambda m: (self.messages.append(m), queue(m))[1]

    def take(self) -> list:
        out, self.messages = self.messages, []
        return out


@pytest.fixture()
def touching(tmp_path):
    """An app on a session whose fingertips both touch the object (every overlay shown), and
    what it sends."""
    session = Session.simulated(record_dir=None)
    app = App(session, port=8960, presets_dir=tmp_path / "presets")
    session.reach()
    assert session.run_until(lambda f: f.info is not None and bool(f.info.in_contact.all()), 10), session.frame.phase
    app.render()
    yield app, session, Sent(app.server)
    app.close()
    session.close()


def scene_messages(messages: list) -> list:
    return [m for m in messages if not isinstance(m, GUI_ONLY)]


def test_an_unchanged_frame_sends_no_scene_update(touching):
    app, session, sent = touching
    frame = session.frame
    for _ in range(PLOT_EVERY):  # a refresh of the readouts, labels' text and plots among them
        app.render(frame)
    assert scene_messages(sent.take()) == []
    for _ in range(PLOT_EVERY):  # the same again: not even the panels change (but the render rate)
        app.render(frame)
    updated = {m.uuid for m in sent.take()}
    assert updated <= {app.readout._impl.uuid}, updated


def test_a_pose_is_sent_when_it_moved_by_more_than_the_page_shows(touching):
    app, session, sent = touching
    frame = session.frame
    app.render(frame)
    sent.take()
    app.render(replace(frame, body_xpos=frame.body_xpos + 0.2 * POSITION_EPS_M))
    assert scene_messages(sent.take()) == []
    app.render(replace(frame, body_xpos=frame.body_xpos + 1e-3))  # 1 mm: every body frame moves
    moved_bodies = {m.name for m in sent.take() if isinstance(m, viser._messages.SetPositionMessage)}
    assert {f.name for f in app.view.bodies.values()} <= moved_bodies


def test_the_live_plots_are_drawn_again_at_most_every_plot_period(touching):
    app, session, sent = touching
    plots = {h._impl.uuid for h in (app.plots.angle, app.plots.f, app.plots.qp)}

    def plotted() -> bool:
        for _ in range(PLOT_EVERY):
            app.render()
        return bool(plots & {m.uuid for m in sent.take() if isinstance(m, GUI_ONLY)})

    def later(seconds: float) -> None:  # the last plot drawn that long ago
        app._plotted_at -= seconds

    session.tick()
    later(PLOT_PERIOD_S)
    assert plotted()
    session.tick()
    later(0.4 * PLOT_PERIOD_S)
    assert not plotted()  # a new tick, but drawn a moment ago
    later(PLOT_PERIOD_S)
    assert plotted()
    later(2 * PLOT_PERIOD_S)
    assert not plotted()  # no tick recorded (paused, or a robot's held ticks): nothing new to draw


def test_the_view_rate_draws_a_change_at_once_and_a_still_scene_at_the_still_rate():
    rate = ViewRate(ViewSettings(moving_hz=30.0, still_hz=2.0))
    xpos, xquat = np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1))
    rate.drawn("idle", xpos, xquat, now=10.0)
    assert not rate.changed("idle", xpos + 0.5 * POSITION_EPS_M, xquat)  # moved less than the page shows
    assert not rate.still_due(now=10.4)
    assert rate.still_due(now=10.5)
    assert rate.changed("closing", xpos, xquat)  # the banner changed
    moving = xpos.copy()
    moving[1, 2] += 2 * POSITION_EPS_M
    assert rate.changed("idle", moving, xquat)
    turned = xquat.copy()
    turned[2] = [np.cos(0.001), np.sin(0.001), 0, 0]
    assert rate.changed("idle", xpos, turned)
    rate.poke()  # a GUI change the frame does not carry
    assert rate.changed("idle", xpos, xquat)
    rate.drawn("idle", xpos, xquat, now=11.0)
    assert not rate.changed("idle", xpos, xquat)


def test_moved_and_assign_compare_with_what_the_handle_holds():
    assert not moved(np.zeros(3), np.full(3, 0.5e-4), 1e-4)
    assert moved(np.zeros(3), np.array([0, 0, 2e-4]), 1e-4)
    assert moved(np.zeros((1, 2, 3)), np.zeros((2, 2, 3)), 1e-4)  # another count of segments
    assert moved(np.zeros(3), np.array([np.nan, 0, 0]), 1e-4)
    assert not moved(np.full(3, np.nan), np.full(3, np.nan), 1e-4)
    server = viser.ViserServer(port=8965, verbose=False)
    try:
        frame = server.scene.add_frame("/f", position=(0.0, 0.0, 0.0))
        assert not assign(frame, "position", (0.0, 0.0, 0.5e-4))
        assert assign(frame, "position", (0.0, 0.0, 2e-4))
        np.testing.assert_allclose(frame.position, (0.0, 0.0, 2e-4))
    finally:
        server.stop()
