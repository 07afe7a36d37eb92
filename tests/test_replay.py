"""Replay, export and compare: logs replay to what they recorded, bad logs say what is wrong."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from reflexviz.app.app import App
from reflexviz.app.compare import compare
from reflexviz.app.export import export_replay
from reflexviz.app.replay import ReplayScene
from reflexviz.runtime.session import Session
from reflexviz.control.controller import Phase
from reflexviz.log import LogError, read_log
from reflexviz.recording import Recording
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode
from reflexviz.studies.replay_check import verify_replay

DATA = Path(__file__).parent / "data"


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
    empty.write_text(lines[0] + "\n" + json.dumps({"type": "event", "t": 0.0, "closed": True}) + "\n")
    with pytest.raises(LogError, match=r"header-only.jsonl: a header but no complete control tick"):
        read_log(empty)
    headless = tmp_path / "no-seed.jsonl"
    head = json.loads(lines[0])
    del head["config"]["seed"], head["q_start"]
    headless.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    with pytest.raises(LogError, match=r"no-seed.jsonl: the header has no q_start, config.seed"):
        Recording.load(headless)
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "replay", str(broken)], capture_output=True, text=True)
    assert run.returncode == 2 and "broken.jsonl: a tick record is malformed" in run.stderr
    run = subprocess.run([sys.executable, "-m", "reflexviz.cli", "replay", "--verify", str(empty)], capture_output=True, text=True)
    assert run.returncode == 2 and "header-only.jsonl: a header but no complete control tick" in run.stderr


def test_study_logs_open_like_episode_logs(tmp_path):
    from reflexviz.studies.study import run_trial, trials

    t = trials(1, shapes=("box",), methods=("cfgd",), log_dir=str(tmp_path))[0]
    r = run_trial(t)
    rec = Recording.load(Path(r["log"]))
    assert rec.method == "cfgd" and Path(r["log"]).name == "box-0-000-cfgd.jsonl"
    assert verify_replay(Path(r["log"]))[0]


@pytest.mark.slow
def test_compare_runs_three_methods_from_one_initial_state(tmp_path):
    # A yawed box: every method lifts (PGD stalls on a cylinder and runs its 12 s out).
    result = compare(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, seed=3), tmp_path)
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
        assert session.run_until(lambda f: f.phase is Phase.CLOSING, 6), session.frame.phase
        session.set_param("adjust_speed", 0.0018)
        assert session.run_until(lambda f: f.phase is Phase.LIFTING, 8), session.frame.phase
        session.reset()
        session.tick()  # the reset closes the episode log
        assert session.params.adjust_speed == 0.0018
        session.set_param("adjust_speed", 0.001)
        session.tick()
        assert session.flush_logs()  # the log is written on a thread of its own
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
        thread.join(timeout=900)  # two simulated episodes: minutes on a loaded 2-core machine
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


def test_v1_logs_open_with_named_readings_replay_and_export(tmp_path):
    """Logs written before format /2 (an episode's and the app's, committed in tests/data) still open."""
    for name in ("episode-v1.jsonl", "app-v1.jsonl"):
        raw = [json.loads(line) for line in (DATA / name).read_text().splitlines()]
        assert raw[0]["format"] == "reflexviz-episode/1"
        header, ticks, _ = read_log(DATA / name)
        assert header["format"] == "reflexviz-episode/2" and header["backend"] == "sim"
        old = [r for r in raw if r.get("type") == "tick"]
        for new_tick, old_tick in zip(ticks, old):
            for reading, (stamp, p, x, y, z, force) in zip(new_tick["tactile"], old_tick["tactile"]):
                assert reading == {"stamp": stamp, "probability": p, "point_tip": [x, y, z], "force": force}
        rec = Recording.load(DATA / name)
        assert len(rec.t) == 50 and rec.method == "cfgd"
        scene = ReplayScene(rec)
        f = scene.frame(len(rec.t) - 1)
        assert np.array_equal(f.q, np.array(old[-1]["q"]))
        assert export_replay(rec, tmp_path / name).stat().st_size > 10_000
    app = Recording.load(DATA / "app-v1.jsonl")
    assert app.header["source"] == "app" and app.header["request"] is None and len(app.header["q_start"]) == 15
    assert np.all(app.probability[-1] > 0.5) and np.all(app.force[-1] > 1.0)  # the fixture ends in contact
    episode = Recording.load(DATA / "episode-v1.jsonl")
    assert episode.header["source"] == "episode" and episode.header["request"] == "reach"
    assert episode.header["q_start"] is None and episode.header["sensor"]["rate_hz"] == 200.0


def test_a_v1_episode_log_re_runs_within_the_tolerance_across_mujoco_versions():
    """A v1 log names no version, so it is compared within the tolerance across versions, and the
    report says so (the fixture, first recorded with MuJoCo 4.0.1, re-ran bit for bit with 4.0.1
    and within 8.2e-20 rad with 4.1.0 and 4.2.0; it was re-recorded when the fingertip contacts'
    settings changed)."""
    same, report = verify_replay(DATA / "episode-v1.jsonl")
    assert same and report.startswith("50 ticks re-run with MuJoCo "), report
    assert "recorded with a MuJoCo the log does not name" in report and "within 1e-09" in report


def test_a_log_says_its_versions_and_a_re_run_at_the_same_version_is_bit_for_bit(tmp_path):
    from reflexviz.log import versions
    from reflexviz.studies.episode import EpisodeConfig, run_episode

    path = tmp_path / "e.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=10, log=path))
    rec = Recording.load(path)
    assert rec.header["versions"] == versions() and set(versions()) == {"reflexviz", "mujoco"}
    same, report = verify_replay(path)
    assert same and "bit for bit" in report and "MuJoCo" not in report, report
    lines = path.read_text().splitlines()  # the same log, said to come from another MuJoCo
    head = json.loads(lines[0])
    head["versions"]["mujoco"] = "0.0.0"
    (tmp_path / "other.jsonl").write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    same, report = verify_replay(tmp_path / "other.jsonl")
    assert same and "recorded with 0.0.0" in report and "max |Δq| = 0 rad" in report, report


def test_a_log_from_another_checkout_finds_its_built_in_scene(tmp_path):
    lines = (DATA / "episode-v1.jsonl").read_text().splitlines()
    head = json.loads(lines[0])
    head["scene"] = "/elsewhere/reflexviz/scenes/table.toml"
    moved = tmp_path / "moved.jsonl"
    moved.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    rec = Recording.load(moved)
    assert Path(rec.header["scene"]).is_file() and Path(rec.header["scene"]).name == "table.toml"
    head["scene"] = "/elsewhere/my_scene.toml"
    moved.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    with pytest.raises(LogError, match="moved.jsonl: the log's scene cannot be loaded"):
        ReplayScene(Recording.load(moved))


@pytest.mark.parametrize("start", ["grasp", "reach"])
def test_an_app_log_re_runs_bit_for_bit_as_a_simulated_episode(tmp_path, start):
    session = Session.simulated(record_dir=tmp_path)
    try:
        session.grasp() if start == "grasp" else session.reach()
        for _ in range(300):
            session.tick()
    finally:
        session.close()
    log = session.logs[-1]
    header, ticks, _ = read_log(log)
    assert header["source"] == "app" and header["backend"] == "sim" and len(ticks) == 300
    assert ticks[0]["phase"] == ("closing" if start == "grasp" else "reaching")
    same, report = verify_replay(log)
    assert same and report.startswith("300 ticks re-run"), report
    # Its header has the episode's shape, field for field.
    episode = tmp_path / "episode.jsonl"
    run_episode(EpisodeConfig(log=episode), Simulation.for_scene(None))
    assert set(read_log(episode)[0]) == set(header) and set(read_log(episode)[0]["config"]) == set(header["config"])
    # A robot's log has no simulation behind it to re-run.
    lines = log.read_text().splitlines()
    head = json.loads(lines[0])
    head["backend"] = "lcm"
    robot = tmp_path / "robot.jsonl"
    robot.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    with pytest.raises(LogError, match="robot.jsonl: recorded on a robot"):
        verify_replay(robot)


def test_an_app_episode_begun_mid_session_and_tuned_while_it_runs_re_runs_bit_for_bit(tmp_path):
    """The session runs, the user drags the hand and the object, then grasps and changes a gain
    and the sensor noise while it adjusts: the log holds the simulation's snapshot and the
    changes, and re-runs exactly."""
    session = Session.simulated(record_dir=tmp_path)
    try:
        palm = session.frame.palm
        for k in range(60):
            session.move_palm(pin.SE3(palm.rotation, palm.translation + np.array([0.0, 0.0005 * k, -0.0005 * k])))
            session.tick()
        session.set_object(np.array([0.505, 0.01, 0.05]), 0.2)
        for _ in range(40):
            session.tick()
        session.grasp()
        for _ in range(30):
            session.tick()
        session.set_param("closing_speed", 0.04)  # while it closes
        for _ in range(120):
            session.tick()
        session.set_sensor_param("noise_m", 0.001)  # while it touches
        for _ in range(300):
            session.tick()
    finally:
        session.close()
    log = session.logs[-1]
    header, ticks, events = read_log(log)
    assert header["sim_state"] is not None and ticks[0]["t"] == pytest.approx(0.5)
    assert sum("params" in e for e in events) == 1 and sum("sensor" in e for e in events) == 1
    same, report = verify_replay(log)
    assert same and report.startswith("450 ticks re-run"), report


def test_the_log_the_recording_the_re_run_check_and_compare_need_no_app():
    code = ("import sys, reflexviz.log, reflexviz.recording, reflexviz.studies.replay_check, reflexviz.studies.compare; "
            "print([m for m in sys.modules if m.startswith('reflexviz.app') or m == 'viser'])")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0 and run.stdout.strip() == "[]", run.stdout + run.stderr


def test_replay_opens_a_log_in_the_app_with_nothing_live_behind_it():
    """``reflexviz replay``'s source is the log alone: the app shows it, no simulation is built,
    and whatever would run the controller is refused, saying so."""
    from reflexviz.app.app import App
    from reflexviz.app.replay import RecordingSource

    rec = Recording.load(DATA / "app-v1.jsonl")
    source = RecordingSource(rec)
    app = App(source, port=8770)
    try:
        assert source.simulation is None and source.safety is None and not app.hardware
        app.timeline.open(rec.path, ())
        app.render()
        np.testing.assert_array_equal(source.frame.q, rec.q[0])
        app.btn_grasp.value = True
        assert "nothing runs here" in app.message.content
        with pytest.raises(ValueError, match="nothing runs here"):
            source.set_param("adjust_speed", 0.001)
    finally:
        app.close()
