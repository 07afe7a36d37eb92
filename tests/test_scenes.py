"""Bring your own robot: scenes found by name or path, logs that name their scene and its hash,
replay and export against the scene found or given."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from reflexviz._data import scenes_dir
from reflexviz.cli import main
from reflexviz.log import read_log, scene_mismatch
from reflexviz.robot import SceneError, find_scene, installed_scenes, load_scene, scene_hash

DATA = Path(__file__).parent / "data"


def test_a_scene_is_found_by_name_by_its_checkout_path_and_in_the_working_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # outside the checkout, as after pip install
    rack = scenes_dir() / "rack.toml"
    assert {"table", "rack"} <= set(installed_scenes())
    for name in ("rack", "rack.toml", "scenes/rack.toml"):
        assert find_scene(name) == rack, name
    assert load_scene("rack").name == "rack" and load_scene(Path("rack")).path == rack
    mine = tmp_path / "rack.toml"  # a file of that name in the working folder comes first
    mine.write_text((scenes_dir() / "table.toml").read_text().replace('mjcf = "table.xml"',
                                                                       f'mjcf = "{scenes_dir() / "table.xml"}"')
                    .replace('robot = "gen3_two_finger_hand.xml"', f'robot = "{scenes_dir() / "gen3_two_finger_hand.xml"}"'))
    assert find_scene("rack.toml") == Path("rack.toml") and load_scene("rack.toml").name == "table"
    assert find_scene("rack") == rack  # a bare name is never a file without its .toml
    with pytest.raises(SceneError, match=r"nowhere: scene file not found, in the working folder or among the "
                                         r"installed scenes \(.*rack.*table.*\)"):
        find_scene("nowhere")


def test_scenes_lists_the_installed_ones(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in out]
    assert names == sorted(installed_scenes()) and {"table", "rack"} <= set(names)
    table = next(line for line in out if line.startswith("table "))
    assert "2 fingertips (left, right)" in table and "gen3_two_finger_hand.xml" in table


def _copied_scene(tmp_path: Path) -> Path:
    for f in ("table.toml", "table.xml", "gen3_two_finger_hand.xml"):
        shutil.copy(scenes_dir() / f, tmp_path / f)
    return tmp_path / "table.toml"


def test_a_scenes_hash_covers_its_toml_and_every_mjcf_file_it_includes(tmp_path):
    copy = _copied_scene(tmp_path)
    assert scene_hash(copy) == scene_hash("table") != scene_hash("rack")
    hand = tmp_path / "gen3_two_finger_hand.xml"  # included by table.xml, not named by the TOML's mjcf
    hand.write_text(hand.read_text().replace("</mujoco>", "<!-- changed -->\n</mujoco>"))
    assert scene_hash(copy) != scene_hash("table")


@pytest.fixture(scope="module")
def rack_log(tmp_path_factory):
    """An episode on the rack scene, named by its name on the command line."""
    log = tmp_path_factory.mktemp("scenes") / "e.jsonl"
    assert main(["episode", "--scene", "rack", "--log", str(log), "--json"]) == 0
    return log


def _log_with(tmp_path: Path, log: Path, **head_changes) -> Path:
    lines = log.read_text().splitlines()
    head = {**json.loads(lines[0]), **head_changes}
    path = tmp_path / "log.jsonl"
    path.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    return path


def test_logs_name_their_scene_and_its_hash_and_a_changed_scene_is_told(rack_log, tmp_path, capsys):
    log = rack_log
    head = json.loads(log.read_text().splitlines()[0])
    assert (head["scene"], head["scene_name"], head["scene_hash"]) == (str(scenes_dir() / "rack.toml"), "rack",
                                                                      scene_hash("rack"))
    assert scene_mismatch(read_log(log)[0]) == ""
    changed = _log_with(tmp_path, log, scene=str(scenes_dir() / "table.toml"), scene_hash="0" * 64)
    assert "is not the one the log was written with" in scene_mismatch(read_log(changed)[0])
    out = tmp_path / "export"
    assert main(["export", str(changed), "-o", str(out)]) == 0
    assert "warning:" in capsys.readouterr().err and (out / "index.html").is_file()


def test_replay_and_export_find_the_logs_scene_by_name_or_take_scene(rack_log, tmp_path, capsys):
    # Written elsewhere with a scene of an installed name: this installation's scene of that name.
    elsewhere = _log_with(tmp_path, rack_log, scene="/elsewhere/robots/my_rack.toml", scene_name="rack")
    assert read_log(elsewhere)[0]["scene"] == str(scenes_dir() / "rack.toml")
    # A scene that is nowhere here: export says so, and --scene reads the log against the one given.
    lost = _log_with(tmp_path, rack_log, scene="/elsewhere/robots/mine.toml", scene_name="mine")
    assert main(["export", str(lost), "-o", str(tmp_path / "x")]) == 2
    assert "the log's scene cannot be loaded" in capsys.readouterr().err
    assert main(["export", str(lost), "--scene", "table", "-o", str(tmp_path / "x")]) == 0
    assert (tmp_path / "x" / "index.html").is_file()
    assert main(["export", str(lost), "--scene", "nowhere", "-o", str(tmp_path / "x")]) == 2
    assert "--scene nowhere: scene file not found" in capsys.readouterr().err
    assert read_log(lost, "rack")[0]["scene"] == str(scenes_dir() / "rack.toml")
    same, report = __import__("reflexviz.studies.replay_check", fromlist=["verify_replay"]).verify_replay(lost, "rack")
    assert same, report


def _edited_scene(tmp_path: Path, hand: dict[str, str] = {}, table: dict[str, str] = {}) -> Path:
    """A copy of the built-in table scene with text replaced in its hand's and its table's MJCF."""
    toml = _copied_scene(tmp_path)
    for name, edits in (("gen3_two_finger_hand.xml", hand), ("table.xml", table)):
        f = tmp_path / name
        text = f.read_text()
        for old, new in edits.items():
            assert old in text, old
            text = text.replace(old, new)
        f.write_text(text)
    return toml


def _sim(path: Path, sensor=None):
    from reflexviz.backends.mujoco_sim import MujocoSim
    from reflexviz.backends.objects import parse_object
    from reflexviz.config import SensorParams
    from reflexviz.robot import RobotModel

    spec = load_scene(path)
    return MujocoSim(spec, RobotModel(spec), parse_object("box:0.05x0.07x0.10"), sensor or SensorParams())


def test_each_joints_actuator_is_found_by_what_it_drives_whatever_its_name(tmp_path):
    from reflexviz.control.signals import Command

    renamed = {f'<position name="{j}" joint="{j}"': f'<position name="servo_{k}" joint="{j}"'
               for k, j in enumerate(("joint_1", "joint_2", "left_mcr", "right_dip"))}
    # Listed out of the joints' order too: the second actuator first.
    renamed['<position name="servo_0" joint="joint_1" class="large_joint"/>'] = ""
    renamed['<position name="servo_1" joint="joint_2" class="large_joint"/>'] = (
        '<position name="servo_1" joint="joint_2" class="large_joint"/>\n'
        '    <position name="servo_0" joint="joint_1" class="large_joint"/>')
    sim = _sim(_edited_scene(tmp_path, renamed))
    m = sim.model
    for k, name in enumerate(sim.robot.joint_names):
        a = np.arange(m.nu)[sim.act][k]
        assert m.actuator_trnid[a, 0] == m.joint(name).id, name
    assert m.actuator(int(np.arange(m.nu)[sim.act][0])).name == "servo_0"
    sim.apply(Command(0.0, np.r_[0.2, np.zeros(sim.robot.nv - 1)]))
    q0 = sim.observe().q.copy()
    for _ in range(20):
        sim.advance()
    moved = sim.observe().q - q0
    assert moved[0] > 0.01 and np.abs(moved[1:7]).max() < 1e-3  # joint_1 follows its own actuator


@pytest.mark.parametrize("edit, message", [
    ({'<position name="left_pip" joint="left_pip" class="finger_joint"/>': ""},
     r"joint 'left_pip' has no actuator: add <position joint=\"left_pip\""),
    ({'<position name="joint_3" joint="joint_3" class="large_joint"/>': '<motor name="torque_3" joint="joint_3"/>'},
     r"joint 'joint_3' is driven by the motor actuator 'torque_3', not a position actuator .*add <position joint=\"joint_3\""),
    ({'<position name="joint_3" joint="joint_3" class="large_joint"/>': '<velocity name="v3" joint="joint_3" kv="5"/>'},
     r"joint 'joint_3' is driven by the velocity actuator 'v3'"),
    ({'<position name="joint_3" joint="joint_3" class="large_joint"/>':
      '<position name="a" joint="joint_3" kp="10"/><position name="b" joint="joint_3" kp="10"/>'},
     r"joint 'joint_3' has 2 position actuators \('a', 'b'\): keep one"),
])
def test_a_joint_without_a_position_actuator_is_refused_naming_it_and_what_to_add(tmp_path, edit, message):
    with pytest.raises(SceneError, match=rf"table.xml: .*{message}"):
        _sim(_edited_scene(tmp_path, edit))


def test_a_timestep_that_does_not_divide_the_control_period_is_shortened_until_it_does(tmp_path):
    from reflexviz.backends.mujoco_sim import substeps
    from reflexviz.config import SensorParams

    assert substeps(0.001, 0.005) == (5, 0.001) and substeps(0.0025, 0.005) == (2, 0.0025)
    assert substeps(0.002, 0.005) == (3, 0.005 / 3) and substeps(0.01, 0.005) == (1, 0.005)
    sim = _sim(_edited_scene(tmp_path, table={'timestep="0.001"': 'timestep="0.002"'}))  # MuJoCo's default
    assert sim.scene_timestep == 0.002 and sim.substeps == 3
    for _ in range(200):
        sim.advance()
    assert sim.time == pytest.approx(1.0, abs=1e-12)  # 200 periods of 5 ms: 200 Hz (rounding ran them every 4 ms)
    sim = _sim(_edited_scene(tmp_path), SensorParams(rate_hz=300.0))  # a rate the scene's 1 ms does not divide
    assert sim.substeps == 4
    for _ in range(300):
        sim.advance()
    assert sim.time == pytest.approx(1.0, abs=1e-12)


def test_the_sensing_cap_is_centred_on_the_reference_site():
    from reflexviz.backends.sensor import CAP_FRAME, cap_frame, in_sensing_cap

    def at(azimuth_deg, elevation_deg=0.0, about=0.0):
        a, e = np.radians(azimuth_deg + about), np.radians(elevation_deg)
        return np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])

    # The built-in hand's: -135°..45° of azimuth from the site's x axis, ±45° of elevation.
    for az, el, inside in ((-45, 0, True), (44, 0, True), (46, 0, False), (-134, 0, True), (-136, 0, False),
                           (-45, 44, True), (-45, -46, False), (135, 0, False)):
        assert in_sensing_cap(at(az, el), CAP_FRAME) is inside, (az, el)
    turned = cap_frame(at(60.0))  # a hand whose reference site lies at 60°: the cap turns with it
    for az, inside in ((60, True), (149, True), (151, False), (-29, True), (-31, False)):
        assert in_sensing_cap(at(az), turned) is inside, az
    with pytest.raises(ValueError, match="reference site lies on the centre site's z axis"):
        cap_frame(np.array([0.0, 0.0, 1.0]))


@pytest.mark.parametrize("name", ["table", "rack"])
def test_scene_check_passes_the_built_in_scenes(name, capsys):
    assert main(["scene", "check", name]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == f"{name}: passed" and all(line.startswith("ok   ") for line in lines[:-1])
    found = {line.split(":")[0][5:] for line in lines[:-1]}
    assert found == {"scene", "kinematics", "fingertip left", "fingertip right", "actuators", "timestep", "collision",
                     "home open", "home clear"}
    assert "agree on 5 sites at 20 random poses" in lines[1]


HOME = "home = [-0.505, 0.674, 0.878, 1.3, -0.51, 1.394, 0.348, 0.0, -0.3, 0.25, 0.25, 0.0, -0.3, 0.25, 0.25]"


def _broken(tmp_path: Path, kind: str) -> Path:
    """The table scene with one thing wrong, as a robot's author might write it."""
    toml = _copied_scene(tmp_path)
    if kind == "kinematics":  # the world includes another copy of the arm than the one the TOML names
        hand = (tmp_path / "gen3_two_finger_hand.xml").read_text()
        (tmp_path / "other_arm.xml").write_text(hand.replace('pos="0 0 0.15643"', 'pos="0 0 0.16"', 1))
        _edited_scene(tmp_path, table={'<include file="gen3_two_finger_hand.xml"/>': '<include file="other_arm.xml"/>'})
    elif kind == "actuator":
        _edited_scene(tmp_path, {'<position name="left_dip" joint="left_dip" class="finger_joint"/>': ""})
    elif kind == "timestep":
        _edited_scene(tmp_path, table={'timestep="0.001"': 'timestep="0.002"'})
    elif kind == "tip":
        _edited_scene(tmp_path, {'<site name="right_tip_centre" pos="0.0325 0 0"/>': '<site name="right_tip_centre" pos="0.03 0 0"/>'})
    elif kind == "collision":
        toml.write_text(toml.read_text().replace('b = ["palm_collision"]', 'b = ["palm_colision"]'))
    elif kind == "home":
        toml.write_text(toml.read_text().replace(HOME, HOME.replace("0.0, -0.3, 0.25, 0.25", "0.0, 0.9, 0.25, 0.25")))
    elif kind == "toml":
        toml.write_text(toml.read_text().replace('palm_site = "palm_site"', "palm_site = 3"))
    return toml


@pytest.mark.parametrize("kind, line, code", [
    ("kinematics", r"FIX  kinematics: MuJoCo and Pinocchio disagree on 5 sites .* > 1e-09, worst at .*make the robot "
                   r"the first top-level body", 2),
    ("actuator", r"FIX  actuators: table.xml: joint 'left_dip' has no actuator: add <position joint=\"left_dip\"", 2),
    ("timestep", r"note timestep: 2 ms does not divide the 5 ms control period \(2.5 steps\): the simulation runs 3 "
                 r"steps of 1.667 ms instead; set <option timestep>", 0),
    ("tip", r"FIX  fingertip right: right_tip_centre lies 2.5 mm from right_tip's centre: put it there", 2),
    ("collision", r"FIX  collision: .*no collision geom named 'palm_colision'", 2),
    ("home", r"FIX  home clear: pairs within the 5 mm safety margin at home: left_pip_collision–right_pip_collision "
             r"-20.0 mm", 2),
    ("toml", r"FIX  scene: .*table.toml: the scene.palm_site must be a str", 2),
])
def test_scene_check_refuses_a_broken_scene_saying_what_to_fix(tmp_path, capsys, kind, line, code):
    import re

    assert main(["scene", "check", str(_broken(tmp_path, kind))]) == code
    out = capsys.readouterr().out
    assert re.search(line, out), out
    assert out.splitlines()[-1].endswith("passed" if code == 0 else "would stop an episode")


def test_the_worlds_fields_are_read_defaulted_and_checked(tmp_path):
    from reflexviz.robot import RobotModel

    table = load_scene("table")
    assert table.approach_rpy_deg is None and (table.lift_height, table.lift_speed) == (0.10, 0.05)
    np.testing.assert_array_equal(table.closing_direction, [0.0, 1.0, 0.0])
    toml = _copied_scene(tmp_path)
    text = toml.read_text()
    world = "closing_direction = [0.0, 1.0, 0.0]\n"
    bare = text.replace(world, "").replace("lift_height = 0.10\n", "").replace("lift_speed = 0.05\n", "")
    toml.write_text(bare)
    spec = load_scene(toml)  # a scene that names none of them: the built-in's values, the closing direction derived
    assert spec.closing_direction is None and (spec.lift_height, spec.lift_speed) == (0.10, 0.05)
    robot = RobotModel(spec)
    np.testing.assert_allclose(robot.closing_direction, [0.0, 1.0, 0.0], atol=1e-3)  # the line through the tips at home
    np.testing.assert_array_equal(robot.approach_rotation, robot.home_palm_rotation)
    for bad, message in (("closing_direction = [0.0, 1.0, 0.5]", "closing_direction must be horizontal"),
                         ("closing_direction = [0.0, 1.0]", r"closing_direction must be 3 finite numbers"),
                         ("approach_rpy_deg = [0.0, nan, 0.0]", r"approach_rpy_deg must be 3 finite numbers \(degrees\)"),
                         ("lift_height = 0.0", r"lift_height must be a number in \(0, 0.5\] m"),
                         ("lift_speed = -1", r"lift_speed must be a number in \(0, 0.5\] m/s")):
        toml.write_text(bad + "\n" + bare)
        with pytest.raises(SceneError, match=rf"table.toml: {message}"):
            load_scene(toml)


def test_the_study_lays_its_perception_errors_along_the_scenes_closing_direction():
    from reflexviz.studies.study import perturbation

    along_x = np.array([1.0, 0.0, 0.0])
    for shape, spec in (("box", "box:0.05x0.04x0.10"), ("cylinder", "cylinder:0.02x0.10"),
                        ("ellipsoid", "ellipsoid:0.03x0.035x0.025")):
        offset_y, yaw_y = perturbation(shape, spec, np.random.default_rng(3))
        offset_x, yaw_x = perturbation(shape, spec, np.random.default_rng(3), closing=along_x)
        if shape == "cylinder":  # across the closing direction: x for the built-in hand, y for one closing along x
            assert offset_y[0] != 0 and offset_y[1:] == (0.0, 0.0) and yaw_x == yaw_y
            assert offset_x == (0.0, -offset_y[0], 0.0)
        else:  # the box's and the ellipsoid's y sides turned onto the closing direction
            assert offset_x == offset_y and yaw_x == pytest.approx(yaw_y - 90.0)


def test_an_episode_reaches_with_the_scenes_approach_and_lifts_its_height(tmp_path):
    import pinocchio as pin

    from reflexviz.robot import RobotModel
    from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

    home = RobotModel(load_scene("table")).home_palm_rotation
    turn = pin.rpy.rpyToMatrix(0.0, 0.0, np.radians(15.0))  # the palm turned 15° about the vertical at the reach
    rpy = np.degrees(pin.rpy.matrixToRpy(turn @ home))
    toml = _copied_scene(tmp_path)
    toml.write_text(toml.read_text().replace("closing_direction = [0.0, 1.0, 0.0]\n", "")
                    .replace("lift_height = 0.10", "lift_height = 0.05\napproach_rpy_deg = [" +
                             ", ".join(repr(float(v)) for v in rpy) + "]"))
    sim = Simulation.for_scene(toml)
    robot = sim.robot
    np.testing.assert_allclose(robot.approach_rotation, turn @ home, atol=1e-12)
    closing = robot.closing_direction  # derived: the home tips' line, turned with the palm
    assert math.degrees(math.atan2(-closing[0], closing[1])) == pytest.approx(15.0, abs=0.1)
    result = run_episode(EpisodeConfig(object="cylinder:0.03x0.12", log=tmp_path / "e.jsonl", scene=toml), sim)
    assert result["outcome"] == "lifted" and 0.04 < result["object_rise_m"] < 0.06, result
    _, ticks, _ = read_log(tmp_path / "e.jsonl")
    arrived = next(t for t in ticks if t["phase"] == "closing")
    kin = robot.kinematics(np.array(arrived["q"]), robot.create_data())
    assert np.linalg.norm(pin.log3(kin.palm_rotation().T @ robot.approach_rotation)) < 0.01
