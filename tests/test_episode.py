import json

import numpy as np
import pytest

from reflexviz.log import LogError, read_log
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode


@pytest.fixture(scope="module")
def sim():
    return Simulation.for_scene(None)


def test_cfgd_on_a_rotated_box_becomes_stable_and_lifts(sim, tmp_path):
    r = run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", method="cfgd", yaw_deg=20, log=tmp_path / "e.jsonl"), sim)
    assert r.outcome == "lifted" and r.stable and r.lifted and r.held
    assert r.estimated_angle_at_lift_deg < 10.0  # the decision's (averaged) angle
    header, ticks, events = read_log(tmp_path / "e.jsonl")
    assert header["format"] == "reflexviz-episode/2" and header["source"] == "episode" and header["request"] == "reach"
    assert header["config"] == {"object": "box:0.05x0.07x0.10", "method": "cfgd", "offset": [0.0, 0.0, 0.0],
                                "yaw_deg": 20, "seed": 0}
    assert header["q_start"] == list(sim.robot.spec.home) and header["params"]["method"] == "cfgd"
    assert len(ticks) == r.steps and events[-1]["result"]["outcome"] == "lifted"
    touching = next(t for t in ticks if t["phase"] == "lifting")["tactile"]
    assert [set(reading) for reading in touching] == [{"stamp", "probability", "point_tip", "force"}] * 2
    assert all(reading["probability"] > 0.5 and len(reading["point_tip"]) == 3 for reading in touching)
    truths = [t["truth"] for t in ticks]
    assert all(set(t) == {"contacts", "normals", "angles"} for t in truths)
    # The tips bounce: a tip is off the object for a tick now and then while the (latent) sensor
    # still reports it, so the truth has both contacts on most lifting ticks, not on every one.
    lifting = [t["truth"] for t in ticks if t["phase"] == "lifting"]
    both = [t for t in lifting if all(v is not None for c in t["contacts"] for v in c)]
    assert len(both) > 0.8 * len(lifting) and all(len(t["angles"]) == 2 and None not in t["angles"] for t in both)
    assert truths[0]["contacts"] == [[None] * 3] * 2  # no tip on the object before the reach
    for key in ("true_angle_at_lift_deg", "true_angle_hold_deg", "adjust_time_s", "mode_switches", "max_theta_deg",
                "object_shift_m"):
        assert getattr(r, key) is not None, key
    assert 0 < r.adjust_time_s < r.time_to_stable_s


def test_vanilla_lifts_the_rotated_box_with_a_larger_angle(sim):
    vanilla = run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", method="vanilla", yaw_deg=20), sim)
    assert vanilla.lifted and not vanilla.stable
    assert vanilla.mean_angle_at_lift_deg > 15.0


def test_episodes_are_deterministic_and_the_same_with_a_log(sim, tmp_path):
    """A log reads the truth on every tick, an episode without one only in the phases its measures
    use: the results are the same (but the wall times)."""
    a = run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=10, seed=4), sim, trajectory=False)
    b = run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=10, seed=4, log=tmp_path / "b.jsonl"), sim)
    timed = ("wall_time_s", "tick_times_s", "log")
    assert {k: v for k, v in a.as_dict().items() if k not in timed} == \
        {k: v for k, v in b.as_dict().items() if k not in timed}
    assert a.true_angle_at_lift_deg is not None and a.tick_times_s["ticks"] == a.steps


def test_missing_object_is_a_close_on_nothing_told_by_the_controller(sim):
    r = run_episode(EpisodeConfig(object="sphere:0.02", offset=(0.0, 0.25, 0.1)), sim)
    assert r.outcome == "closed_on_nothing" and not r.lifted


def test_bad_object_spec_is_a_clear_error(sim):
    with pytest.raises(ValueError, match="cylinder takes radius x height"):
        run_episode(EpisodeConfig(object="cylinder:0.03"), sim)


def test_truncated_log_reads_to_the_last_complete_tick(sim, tmp_path):
    path = tmp_path / "e.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", log=path), sim)
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:50]) + "\n" + lines[50][:20])
    header, ticks, _ = read_log(path)
    assert len(ticks) == 49
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"format": "other"}) + "\n")
    with pytest.raises(LogError, match="bad.jsonl: not a reflexviz episode log"):
        read_log(bad)


def test_cfgd_on_an_offset_cylinder_lifts_where_pgd_stalls(sim):
    cfgd = run_episode(EpisodeConfig(object="cylinder:0.03x0.12", method="cfgd", offset=(0.015, 0.0, 0.0)), sim)
    assert cfgd.outcome == "lifted" and cfgd.estimated_angle_at_lift_deg < 10.0  # the decision's (averaged) angle
    pgd = run_episode(EpisodeConfig(object="cylinder:0.03x0.12", method="pgd", offset=(0.015, 0.0, 0.0)), sim)
    assert not pgd.stable


def test_no_robot_link_comes_closer_than_the_margin_during_a_grasp(sim, tmp_path):
    """The collision rows (active within collision_activation) keep every pair apart."""
    from reflexviz.config import ControllerParams

    path = tmp_path / "e.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=30, log=path), sim)
    _, ticks, _ = read_log(path)
    closest = np.inf
    data, geometry = sim.robot.create_data(), sim.collision.create_data()
    for t in ticks[::5]:
        kin = sim.robot.kinematics(np.array(t["q"]), data)
        closest = min(closest, float(sim.collision.distances(kin, geometry, within=0.0).values.min()))
    assert closest > 0.5 * ControllerParams().safety_margin, closest


def test_an_unlogged_episode_reads_the_truth_only_on_the_ticks_its_measures_use():
    """The modes, the first lifting tick (the angle at the lift) and the hold; not the reach, not
    the rest of the lift (a study's episodes spent a tenth of their time reading it there)."""
    import numpy as np

    from reflexviz.control.controller import StepInfo
    from reflexviz.grasp import Phase
    from reflexviz.runtime.loop import Tick
    from reflexviz.runtime.truth import TruthObserver
    from reflexviz.studies.measures import Measures

    measures = Measures(TruthObserver(None), lambda: np.zeros(3), 0.005)
    phases = [Phase.REACHING, Phase.CLOSING, Phase.ADJUSTING, Phase.LIFTING, Phase.LIFTING, Phase.HOLDING]
    wanted = []
    for i, phase in enumerate(phases):
        tick = Tick(i, None, None, StepInfo.empty(phase, 2))
        wanted.append(measures.wants_truth(tick))
        measures(tick)
    assert wanted == [False, True, True, True, False, True]
    assert not measures.wants_truth(Tick(len(phases), None, None, None))
