import csv
import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import trimesh

from reflexviz.config import SensorParams
from reflexviz.robot import CollisionModel, RobotModel, load_scene
from reflexviz.robot.scene import SceneError, default_scene_path
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode
from reflexviz.studies.engines import FuturesEngine
from reflexviz.studies.study import SIZES, format_table, run_study, sensor_label, summarise, trials, write_results


def test_trials_cover_every_cell_and_share_perturbations_across_methods():
    todo = trials(2, seed=3)
    assert len(todo) == 3 * 5 * 2 * 3
    assert all(len(SIZES[s]) == 5 for s in SIZES)
    by_trial: dict = {}
    for t in todo:
        by_trial.setdefault((t.shape, t.size_index, t.trial), set()).add((t.offset, t.yaw_deg, t.seed))
    assert all(len(v) == 1 for v in by_trial.values())  # vanilla, PGD and CFGD meet one initial state
    for t in todo:
        if t.shape == "box":
            assert t.offset == (0.0, 0.0, 0.0) and 15 <= abs(t.yaw_deg) <= 35
        elif t.shape == "cylinder":
            assert t.yaw_deg == 0 and t.offset[0] != 0 and t.offset[1:] == (0.0, 0.0)
        else:
            assert t.yaw_deg == 0 and t.offset[:2] == (0.0, 0.0) and t.offset[2] > 0
    assert trials(2, seed=3) == todo
    assert trials(2, seed=4) != todo
    with pytest.raises(ValueError, match="at least 1"):
        trials(0)
    with pytest.raises(ValueError, match="unknown shape"):
        trials(1, shapes=("torus",))


def test_a_small_study_runs_on_any_executor_and_writes_json_csv_and_figure(tmp_path):
    todo = [t for t in trials(1, seed=0, shapes=("ellipsoid",), methods=("vanilla", "cfgd")) if t.size_index == 1]
    with ThreadPoolExecutor(max_workers=1) as ex:
        results = run_study(todo, FuturesEngine(ex))
    assert [r["method"] for r in results] == ["vanilla", "cfgd"]
    cfgd = results[1]
    assert cfgd["stable"] and cfgd["held"] and cfgd["estimated_angle_at_lift_deg"] < 10.0  # the decision's (averaged) angle
    assert results[0]["mean_angle_at_lift_deg"] > cfgd["mean_angle_at_lift_deg"]
    rows = summarise(results)
    assert {r["method"]: r["lift_hold_rate"] for r in rows}["cfgd"] == 1.0
    by_method = {r["method"]: r for r in rows}
    assert by_method["cfgd"]["median_true_angle_at_lift_deg"] == cfgd["true_angle_at_lift_deg"] is not None
    assert by_method["cfgd"]["median_adjust_time_s"] == cfgd["adjust_time_s"] > 0
    assert by_method["vanilla"]["median_adjust_time_s"] is None  # vanilla never decides stable
    assert by_method["cfgd"]["median_mode_switches"] == cfgd["mode_switches"]
    table = format_table(rows)
    assert "sensed" in table and "true" in table and f"{cfgd['true_angle_at_lift_deg']:.1f}°" in table
    paths = write_results(tmp_path, {"trials": 1, "sensor": asdict(SensorParams())}, results)
    data = json.loads(paths["json"].read_text())
    assert len(data["trials"]) == 2 and data["shapes"][0]["object"] == "ellipsoid"
    with paths["csv"].open() as f:
        assert len(list(csv.DictReader(f))) == 2
    assert paths["figure"].stat().st_size > 10_000
    assert sensor_label(asdict(SensorParams())).startswith("sensor: noise 0.5 mm, force floor 1 N")
    assert sensor_label(asdict(SensorParams.ideal())) == "ideal sensor"


@pytest.fixture(scope="module")
def sim():
    return Simulation.for_scene(None)


def test_cfgd_on_a_raised_target_ellipsoid_becomes_stable_and_lifts(sim):
    r = run_episode(EpisodeConfig(object="ellipsoid:0.03x0.04x0.03", method="cfgd", offset=(0, 0, 0.015)), sim)
    assert r.outcome == "lifted" and r.stable and r.estimated_angle_at_lift_deg < 10.0  # the decision's (averaged) angle


def test_a_mesh_object_is_grasped_and_lifted(sim, tmp_path):
    path = tmp_path / "block.stl"
    trimesh.creation.box(extents=(0.05, 0.07, 0.10)).export(path)
    r = run_episode(EpisodeConfig(object=f"mesh:{path}", method="cfgd", yaw_deg=20), sim)
    assert r.outcome == "lifted" and r.stable


def test_rack_scene_extends_the_table_and_its_rails_are_obstacles():
    spec = load_scene(default_scene_path().parent / "rack.toml")
    table = load_scene()
    assert spec.name == "rack" and spec.mjcf.name == "rack.xml" and spec.robot == table.robot
    assert spec.fingertips == table.fingertips and spec.environment_links == table.environment_links
    names = {b for _, b in CollisionModel(RobotModel(spec)).pair_names} | {a for a, _ in CollisionModel(RobotModel(spec)).pair_names}
    assert {"rack_left", "rack_right", "rack_back"} <= names


def test_rack_keeps_a_cylinder_in_place_for_cfgd():
    rack = Simulation.for_scene(default_scene_path().parent / "rack.toml")
    r = run_episode(EpisodeConfig(object="cylinder:0.03x0.12", method="cfgd", offset=(0.015, 0, 0)), rack)
    assert r.outcome == "lifted" and r.estimated_angle_at_lift_deg < 10.0  # the decision's (averaged) angle


def test_extends_errors_name_the_files(tmp_path: Path):
    (tmp_path / "a.toml").write_text('extends = "missing.toml"\nname = "a"\n')
    with pytest.raises(SceneError, match=r"missing.toml: scene file not found \(extended by .*a.toml\)"):
        load_scene(tmp_path / "a.toml")
    (tmp_path / "b.toml").write_text('extends = "c.toml"\n')
    (tmp_path / "c.toml").write_text('extends = "b.toml"\n')
    with pytest.raises(SceneError, match="cycle"):
        load_scene(tmp_path / "b.toml")
    np.testing.assert_array_equal(load_scene().home, load_scene(default_scene_path().parent / "rack.toml").home)
