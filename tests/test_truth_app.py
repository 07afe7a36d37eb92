"""The truth overlay in the app: hollow markers and thin normals where the tips really touch,
true and sensed angles side by side, the true curve in the angle plot; in replays and exports too;
nothing where there is no truth (a robot, a log without it)."""

from pathlib import Path

import numpy as np
import pytest

from reflexviz.app.app import App
from reflexviz.app.export import summary
from reflexviz.app.replay import ReplayScene
from reflexviz.control.controller import Phase
from reflexviz.recording import Recording
from reflexviz.runtime.session import Session

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def grasped(tmp_path_factory):
    """An app on a session that has reached, closed, adjusted, lifted and holds a yawed box (its log recorded)."""
    out = tmp_path_factory.mktemp("truth-app")
    session = Session.simulated(record_dir=out, yaw=np.radians(20))
    app = App(session, port=8850, presets_dir=out / "presets")
    session.reach()
    assert session.run_until(lambda f: f.phase is Phase.HOLDING, 14), session.frame.phase
    yield app, session
    app.close()
    session.close()


def test_the_live_app_draws_the_true_contacts_and_both_angles(grasped):
    app, session = grasped
    frame = session.frame
    assert frame.truth is not None and frame.truth.touching.all()
    app.render()
    overlay = app.truth_overlay
    assert overlay.toggle.visible and all(m.visible for m in overlay.markers) and all(n.visible for n in overlay.normals)
    np.testing.assert_allclose(overlay.markers[0].position, frame.truth.contacts[0], atol=1e-6)
    mean = app.overlays.mean_label
    assert mean.visible and " sensed · " in mean.text and mean.text.count("°") == 2
    true = np.asarray(app.plots.angle.data[2], dtype=float)  # (t, sensed, true, averaged, threshold, lift below, …)
    assert np.isfinite(true).sum() > 100 and np.nanmax(true) > 10.0  # the true mean angle's curve
    averaged, threshold, lift = (np.asarray(app.plots.angle.data[k], dtype=float) for k in (3, 4, 5))
    judged = np.isfinite(averaged) & np.isfinite(lift)
    assert judged.sum() > 20  # the stability decision's averaged angle while adjusting, and its line
    assert np.all(lift[judged] < threshold[judged]) and np.all(lift[judged] > threshold[judged] - 5.0)
    assert app.plots.last_labels[:6] == ("t_s", "mean_angle_deg_sensed", "mean_angle_deg_true",
                                         "mean_angle_deg_averaged", "threshold_deg", "lift_below_deg")
    overlay.toggle.value = False
    app.render()
    assert not any(m.visible for m in overlay.markers) and not any(n.visible for n in overlay.normals)
    overlay.toggle.value = True


def test_replay_and_export_show_the_truth_and_a_log_without_it_shows_none(grasped, tmp_path):
    app, session = grasped
    session.reset()
    session.tick()  # the reset closes the episode's log
    assert session.flush_logs()
    rec = Recording.load(session.logs[-1])
    assert rec.has_truth
    lift = rec.phase.index("lifting")
    frame = ReplayScene(rec).frame(lift + 5)
    np.testing.assert_array_equal(frame.truth.contacts, rec.true_contacts[lift + 5])
    app.timeline.open(rec.path)
    app.timeline.time.value = float(rec.t[lift + 5] - rec.t[0])
    app.render()
    assert app.truth_overlay.toggle.visible and all(m.visible for m in app.truth_overlay.markers)
    assert app.overlays.mean_label.visible and " true" in app.overlays.mean_label.text
    assert "true" in summary(rec)
    old = Recording.load(DATA / "episode-v1.jsonl")  # written before the truth was logged
    assert not old.has_truth and ReplayScene(old).frame(0).truth is None and "true" not in summary(old)
    app.timeline.open(old.path)
    app.render()
    assert not app.truth_overlay.toggle.visible and not any(m.visible for m in app.truth_overlay.markers)
    mean = app.overlays.mean_label
    assert not mean.visible or " true" not in mean.text  # no true angle shown
    app.timeline.back_to_live()
