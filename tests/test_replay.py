"""Replay, export and compare: logs replay to what they recorded, bad logs say what is wrong."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reflexviz.app.app import App
from reflexviz.app.compare import compare
from reflexviz.app.replay import Recording, ReplayScene, verify_replay
from reflexviz.runtime.session import Session
from reflexviz.control.controller import Phase
from reflexviz.log import LogError
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode


@pytest.fixture(scope="module")
def episode_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("replay") / "box.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, log=path), Simulation.for_scene(None))
    return path


def test_a_simulated_episode_replays_bit_for_bit(episode_log, tmp_path):
    same, report = verify_replay(episode_log)
    assert same, report
    # A log whose states differ from what the simulation does is caught, at the right tick.
    lines = episode_log.read_text().splitlines()
    tick = json.loads(lines[300])
    tick["q"][2] += 1e-12
    lines[300] = json.dumps(tick)
    tampered = tmp_path / "tampered.jsonl"
    tampered.write_text("\n".join(lines) + "\n")
    same, report = verify_replay(tampered)
    assert not same and "first difference at tick 299" in report


def test_replay_frames_show_exactly_the_recorded_states(episode_log):
    rec = Recording.load(episode_log)
    ticks = [json.loads(line) for line in episode_log.read_text().splitlines()[1:] if '"tick"' in line]
    scene = ReplayScene(rec)
    for i in (0, len(ticks) // 2, len(ticks) - 1):
        f = scene.frame(i)
        assert np.array_equal(f.q, np.array(ticks[i]["q"]))
        assert f.phase.value == ticks[i]["phase"]
        obj = scene.model.body("object").id
        np.testing.assert_allclose(f.body_xpos[obj], ticks[i]["object"], atol=1e-12)
    assert rec.index_at(0.0) == 0 and rec.index_at(rec.duration + 1) == len(ticks) - 1
    assert rec.method == "cfgd" and np.nanmin(rec.mean_angle_deg()) < 10


def test_bad_logs_are_rejected_with_the_file_and_the_reason(episode_log, tmp_path):
    cut = tmp_path / "cut.jsonl"
    text = episode_log.read_text()
    cut.write_text(text[: len(text) // 2])  # a crash mid-write: readable up to the last complete tick
    rec = Recording.load(cut)
    assert 0 < len(rec.t) < len(Recording.load(episode_log).t)
    broken = tmp_path / "broken.jsonl"
    lines = text.splitlines()
    tick = json.loads(lines[5])
    del tick["q"]
    broken.write_text("\n".join([lines[0], json.dumps(tick), *lines[6:]]) + "\n")
    with pytest.raises(LogError, match=r"broken.jsonl: a tick record is malformed"):
        Recording.load(broken)
    garbage = tmp_path / "garbage.jsonl"
    garbage.write_text("this is not json\nnor this\n")
    with pytest.raises(LogError, match=r"garbage.jsonl: line 1 is not valid JSON"):
        Recording.load(garbage)
    empty = tmp_path / "header-only.jsonl"
    empty.write_text(lines[0] + "\n")
    with pytest.raises(LogError, match="no complete control tick"):
        Recording.load(empty)
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "replay", str(broken)], capture_output=True, text=True)
    assert run.returncode == 2 and "broken.jsonl: a tick record is malformed" in run.stderr


def test_study_logs_open_like_episode_logs(tmp_path):
    from reflexviz.studies.study import run_trial, trials

    t = trials(1, shapes=("box",), methods=("cfgd",), log_dir=str(tmp_path))[0]
    r = run_trial(t)
    rec = Recording.load(Path(r["log"]))
    assert rec.method == "cfgd" and Path(r["log"]).name == "box-0-000-cfgd.jsonl"
    assert verify_replay(Path(r["log"]))[0]


def test_compare_runs_three_methods_from_one_initial_state(tmp_path):
    result = compare(EpisodeConfig(object="cylinder:0.03x0.12", offset=(0.015, 0.0, 0.0), seed=3), tmp_path)
    assert set(result["results"]) == {"vanilla", "pgd", "cfgd"}
    headers = {m: Recording.load(tmp_path / f"{m}.jsonl").header for m in ("vanilla", "pgd", "cfgd")}
    configs = [{k: v for k, v in h["config"].items() if k not in ("method", "log")} for h in headers.values()]
    assert configs[0] == configs[1] == configs[2]
    assert headers["vanilla"]["object_start"] == headers["cfgd"]["object_start"]
    first_q = {m: Recording.load(tmp_path / f"{m}.jsonl").q[0] for m in headers}
    assert np.array_equal(first_q["vanilla"], first_q["cfgd"])
    assert Path(result["replay"]).stat().st_size > 100_000 and Path(result["angles_png"]).stat().st_size > 10_000
    assert result["results"]["cfgd"]["mean_angle_at_lift_deg"] < result["results"]["vanilla"]["mean_angle_at_lift_deg"]


def test_the_app_timeline_replays_a_tuning_session_and_restores_its_settings(tmp_path):
    session = Session.simulated(record_dir=tmp_path)
    app = App(session, port=8800, presets_dir=tmp_path / "presets")
    try:
        session.reach()
        session.run_until(lambda f: f.phase is Phase.CLOSING, 6)
        session.set_param("adjust_speed", 0.0018)
        session.run_until(lambda f: f.phase is Phase.LIFTING, 8)
        session.reset()
        session.tick()  # the reset closes the episode log
        assert session.params.adjust_speed == 0.0018
        session.set_param("adjust_speed", 0.001)
        session.tick()
        app.timeline.poll_new_logs()
        log = session.logs[-1]
        entry = app.timeline.episode.options[-1]  # method · object · outcome · angle at lift · length
        assert entry.startswith("cfgd · box:0.05x0.07x0.1 · reset · ") and "° at lift" in entry, entry
        app.timeline.episode.value = entry  # pick it in the dropdown
        assert app.timeline.replay is not None and app.timeline.replay.rec.path == log
        app.timeline.time.value = 2.0
        app.render()
        assert "data-replay='true'" in app.banner.content
        assert "**replay** · t = 2.000 s of" in app.readout.content  # the readout follows the scrubber
        rec = app.timeline.replay.rec
        assert app.timeline.replay.rec.index_at(2.0) > 0
        # The plots show the replayed episode, with the cursor at the time shown.
        t, mean = app.plots.last[0], app.plots.last[1]
        assert t[-1] == pytest.approx(rec.duration, abs=0.01) and np.nanmin(mean) < 10
        assert "adjust_speed=0.0018" in app.timeline.history.content
        app.timeline.mark.value = app.timeline.mark.options[0]
        app.timeline.btn_restore.value = True
        assert session.params.adjust_speed == 0.0018 and app.sliders["adjust_speed"].value == 0.0018
        app.timeline.btn_export.value = True
        assert (tmp_path / "exports" / log.stem / "index.html").exists()
        app.timeline.btn_live.value = True
        app.render()
        assert "data-replay='false'" in app.banner.content
        app.timeline.path.value = str(tmp_path / "nope.jsonl")
        app.timeline.btn_open.value = True
        assert "nope.jsonl" in app.message.content and "cannot read" in app.message.content
    finally:
        app.close()
        session.close()


def test_live_compare_shows_the_other_methods_as_ghosts(tmp_path):
    session = Session.simulated(record_dir=tmp_path)
    app = App(session, port=8810, presets_dir=tmp_path / "presets")
    try:
        thread = app.timeline.start_compare(np.zeros(3))
        thread.join(timeout=60)
        assert [g.rec.method for g in app.timeline.live_ghosts] == ["vanilla", "pgd"], app.message.content
        for _ in range(60):
            session.tick()
        assert session.frame.phase is Phase.REACHING
        app.render()
        # their curves overlaid in the angle plot, on the live run's time axis
        assert app.plots.last_labels[-2:] == ("vanilla_mean_angle_deg", "pgd_mean_angle_deg")
        app.btn_reset.value = True  # a reset leaves the state they started from: they go
        assert app.timeline.live_ghosts == [] and app.timeline.ghost_curves() == ()
    finally:
        app.close()
        session.close()
