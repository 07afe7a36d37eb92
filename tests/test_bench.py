"""``reflexviz bench``'s control rows measure what they name (their figures are timings and
are not asserted here; the counts behind them are)."""

import gc

import numpy as np
import pytest

from reflexviz.bench import _control_step, _grasp_trajectory
from reflexviz.control.controller import ReflexController
from reflexviz.control.requests import Reach


def test_the_control_rows_time_every_phase_the_binding_ticks_and_osqp_on_those_problems():
    out = _control_step()
    ticks = out["ticks"]
    assert out["step_us"]["n"] == 4 * ticks  # four replays of the recorded grasp
    phases = [f"step_{p}_us" for p in ("reaching", "closing", "adjusting", "lifting", "holding")]
    assert all(out[p]["n"] > 50 for p in phases) and sum(out[p]["n"] for p in phases) == 4 * ticks
    # The tail beside the machine's: one ratio per replay, the fastest of each tick's four, the
    # slowest 1 % against those, and one unchanging tick stepped as often as the replays' ticks.
    assert len(out["step_p99_over_median"].split()) == 4
    assert 1.0 <= out["step_fastest_p99_over_median"] and 1.0 <= out["fixed_tick_p99_over_median"]
    assert out["fixed_tick_us"]["n"] == 4 * ticks
    assert 0.0 <= out["step_slowest_1pct_excess_us"]["at_least_30us_pct"] <= 100.0  # the tail's ticks against their fastest
    assert "/s of 30 µs or more" in out["machine_pauses"] or out["machine_pauses"].startswith("none")
    bind, of = (int(x) for x in out["pressing_ticks"].split(" bind")[0].split(" of "))
    assert bind > of / 2  # pressing toward the table: most ticks bind
    assert out["step_binding_us"]["n"] == out["qp_binding_us"]["n"] == out["osqp_iterations"]["n"] == 2 * bind
    assert out["osqp_iterations"]["median"] >= 1  # OSQP ran on every one of them
    # OSQP inside each binding step, as the QP times it: set up on a new set of rows in force, else updated.
    assert out["osqp_setup_us"]["n"] + out["osqp_update_us"]["n"] == out["osqp_solve_us"]["n"] == 2 * bind
    assert out["osqp_setup_us"]["n"] >= 2  # each pass's fresh controller sets OSQP up at least once
    for pairs in (102, 206):
        assert out[f"step_{pairs}_pairs_us"]["n"] == ticks
    assert all(np.isfinite(v["median"]) and v["median"] > 0 for v in out.values() if isinstance(v, dict))


def test_a_grasp_of_control_steps_leaves_nothing_for_the_garbage_collector():
    """The tail: a step that kept one container object alive would set off a collection (~100 µs,
    inside some step) every 700 steps. Over a whole recorded grasp (reach, close, adjust, lift,
    hold) the collector's count grows only by what the phase changes keep."""
    obs, (sim, header) = _grasp_trajectory()
    controller = ReflexController(sim.robot, sim.collision)
    controller.step(obs[0], [Reach(np.array(header["object_start"]), then_grasp=True)])
    gc.disable()
    try:
        gc.collect()
        before = gc.get_count()[0]
        for o in obs[1:]:
            controller.step(o)
        grown = gc.get_count()[0] - before
    finally:
        gc.enable()
    assert controller.state.phase.value == "holding"
    assert grown < 50, f"{grown} objects left for the collector over {len(obs) - 1} steps"


def test_mink_and_daqp_solve_the_controllers_qp_to_the_same_joint_velocities():
    """The side-by-side row compares like with like: on the recorded grasp mink + DAQP, given the
    tasks, damping and limits the controller used, returns the controller's q̇ (the closed form,
    exact); on the pressing trajectory's binding ticks both solve with rows in force (OSQP to
    eps 1e-4 there, and mink's collision rows are MuJoCo's distances, not coal's)."""
    pytest.importorskip("mink")
    pytest.importorskip("daqp")
    from reflexviz.bench import _mink

    out = _mink()
    assert out["grasp_ticks"] > 1000 and out["pressing_ticks"] > 1000
    gap = out["grasp_qdot_gap_rad_s"]
    assert gap["median"] < 1e-8 and gap["p99"] < 1e-3, gap
    assert out["pressing_qdot_gap_rad_s"]["median"] < 0.02
    assert out["grasp_reflexviz_step_us"]["n"] == out["grasp_mink_daqp_ik_us"]["n"] == 2 * out["grasp_ticks"]


def test_skipping_coal_on_ticks_where_every_pair_is_provably_far_changes_no_command():
    """The same controller twice on the recorded grasp and the pressing trajectory, one allowed
    to skip coal (the distance-rate bound), one made to evaluate every tick: the same command at
    every tick, bit for bit, and most free ticks skipped."""
    from reflexviz.bench import _pressing_trajectory

    obs, (sim, header) = _grasp_trajectory()
    press, target = _pressing_trajectory(sim)
    for trajectory, goal, grasp in ((obs, np.array(header["object_start"]), True), (press, target, False)):
        skipping, exact = ReflexController(sim.robot, sim.collision), ReflexController(sim.robot, sim.collision)
        requests, skipped = [Reach(goal, then_grasp=grasp)], 0
        for o in trajectory:
            had = skipping.collision_data.evaluated
            a, _ = skipping.step(o, requests)
            skipped += had is not None and skipping.collision_data.evaluated is had
            exact.collision_data.evaluated = None
            b, _ = exact.step(o, requests)
            requests = []
            np.testing.assert_array_equal(a.qdot, b.qdot)
        assert skipped > 100  # of the 1452 and 1500 ticks (the pressing ones mostly bind)


def test_the_pause_counter_sees_the_pauses_another_thread_forces_on_it():
    """Another busy Python thread takes the GIL for the interpreter's switch interval (5 ms by
    default; 0.5 ms once a robot session has run in this process) at a time: the spinning clock
    reader is stopped that long, at least tens of times a second."""
    import sys
    import threading

    from reflexviz.bench import _pauses

    stop = threading.Event()

    def busy() -> None:
        while not stop.is_set():
            pass

    thread = threading.Thread(target=busy)
    thread.start()
    try:
        seen = _pauses(0.5, at_least_us=0.2 * sys.getswitchinterval() * 1e6)
    finally:
        stop.set()
        thread.join()
    rate, median = float(seen.split("/s")[0]), float(seen.split(", ")[1].split(" /")[0])
    assert rate >= 20 and median >= 0.5 * sys.getswitchinterval() * 1e6, seen


def test_json_is_all_that_goes_to_stdout(capsys, monkeypatch):
    """``--json`` output is for scripts: what a row prints on its way (viser prints its banner
    for the ``app`` and ``hw`` rows' servers) goes to stderr, the figures alone to stdout."""
    import json

    from reflexviz import bench

    def noisy() -> dict:
        from reflexviz.app.app import App
        from reflexviz.runtime.session import Session

        session = Session.simulated(record_dir=None)
        app = App(session, port=8531)  # a real viser server: its banner
        app.close()
        session.close()
        return {"x": 1.0}

    monkeypatch.setitem(bench.ROWS, "noisy", ("a row that prints", noisy))
    assert bench.run_bench(["noisy"], as_json=True) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == {"noisy": {"x": 1.0}}
    assert "8531" in err


def test_the_bench_reads_only_public_surfaces():
    """``bench`` times what the QP, the controller and the app report about themselves: no
    attribute of another object's whose name starts with an underscore (a private internal that
    would move under it)."""
    import ast

    import reflexviz.bench

    tree = ast.parse(open(reflexviz.bench.__file__).read())
    private = [f"line {n.lineno}: {ast.unparse(n)}" for n in ast.walk(tree)
               if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__")
               and not (isinstance(n.value, ast.Name) and n.value.id == "self")]
    assert private == []
