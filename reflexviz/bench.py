"""``reflexviz bench``: timings for the project's speed targets, printed as figures."""

from __future__ import annotations

import contextlib
import gc
import json
import math
import sys
import time
from collections.abc import Callable

import numpy as np


def _table1() -> dict[str, float]:
    from reflexviz.studies.table1 import convergence_table

    runs = [convergence_table(100, seed)["seconds"] for seed in range(3)]
    return {"median_s": float(np.median(runs)), "max_s": float(np.max(runs)), "target_s": 5.0}


def _grasp_trajectory() -> tuple[list, object]:
    """Observations of a recorded CFGD episode on a rotated box (reach, close, adjust, lift, hold)."""
    import tempfile
    from pathlib import Path

    from reflexviz.control.signals import Observation
    from reflexviz.log import read_log, readings
    from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

    sim = Simulation.for_scene(None)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.jsonl"
        run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, log=path), sim)
        header, ticks, _ = read_log(path)
    obs = [Observation(t["t"], np.array(t["q"]), np.zeros(len(t["q"])), readings(t)) for t in ticks]
    return obs, (sim, header)


def _stats(x: list[float]) -> dict[str, float]:
    return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "n": len(x)}


def _timed_steps(sim, obs: list, start: np.ndarray, passes: int, grasp: bool = True,
                 params=None) -> dict[str, np.ndarray]:
    """Every control step over ``passes`` replays of ``obs``, a fresh controller sent Reach(start,
    then grasp) on the first tick of each: its µs, phase, OSQP iterations, QP status and time and
    OSQP's share of it as the step reports them (StepInfo.qp_osqp), in arrays allocated up front
    (keeping each StepInfo would itself set off the garbage collector), and the pauses of every
    collection that ran meanwhile. ``params``: the controller's (default: the defaults)."""
    from reflexviz.config import ControllerParams
    from reflexviz.control.controller import ReflexController
    from reflexviz.control.requests import Reach
    from reflexviz.grasp import Phase

    n = passes * len(obs)
    out = {"us": np.empty(n), "phase": np.empty(n, dtype=object), "iterations": np.empty(n, dtype=int),
           "solved": np.empty(n, dtype=bool), "qp_us": np.empty(n), "osqp_set_up": np.empty(n, dtype=bool),
           "osqp_prepare_us": np.empty(n), "osqp_solve_us": np.empty(n)}
    names = {p: p.value for p in Phase}
    began, pauses, stepping = [0.0], [], [False]

    def collector(event: str, _info: dict) -> None:  # the collections that run inside a step
        if event == "start":
            began[0] = time.perf_counter()
        elif stepping[0]:
            pauses.append((time.perf_counter() - began[0]) * 1e6)

    k = 0
    gc.callbacks.append(collector)
    try:
        for _ in range(passes):
            controller = ReflexController(sim.robot, sim.collision, params or ControllerParams())
            requests = [Reach(start, then_grasp=grasp)]
            for o in obs:
                stepping[0] = True
                t0 = time.perf_counter()
                _, info = controller.step(o, requests)
                out["us"][k] = (time.perf_counter() - t0) * 1e6
                stepping[0] = False
                out["phase"][k], out["iterations"][k] = names[info.phase], info.qp_iterations
                out["solved"][k], out["qp_us"][k] = info.qp_status == "solved", info.qp_time_s * 1e6
                set_up, prepare_s, solve_s = info.qp_osqp
                out["osqp_set_up"][k], out["osqp_prepare_us"][k], out["osqp_solve_us"][k] = set_up, prepare_s * 1e6, solve_s * 1e6
                requests = []
                k += 1
    finally:
        gc.callbacks.remove(collector)
    out["gc_pauses_us"] = np.array(pauses)
    return out


def _fixed_tick(sim, obs: list, start: np.ndarray, n: int) -> np.ndarray:
    """µs of ``n`` control steps on the recorded grasp's last observation (holding), each the
    same work: what the machine alone makes of one unchanging tick."""
    from reflexviz.control.controller import ReflexController
    from reflexviz.control.requests import Reach

    controller, requests = ReflexController(sim.robot, sim.collision), [Reach(start, then_grasp=True)]
    for o in obs:
        controller.step(o, requests)
        requests = []
    us, last = np.empty(n), obs[-1]
    for k in range(n):
        t0 = time.perf_counter()
        controller.step(last)
        us[k] = (time.perf_counter() - t0) * 1e6
    return us


def _pauses(seconds: float, at_least_us: float = 30.0, long_us: float = 80.0) -> str:
    """How often, and for how long, this process is stopped (the clock jumps by ``at_least_us``
    or more between two reads in a tight loop): the hypervisor's and the kernel's interruptions.
    And the long stops (``long_us`` or more): how many follow the one before by a whole number of
    10 ms, to 0.1 ms (at random about 2 % would): a 100 Hz tick below the guest stops it so."""
    clock, stops = time.perf_counter_ns, []
    last = clock()
    end = last + int(seconds * 1e9)
    while last < end:
        now = clock()
        if now - last >= at_least_us * 1000:
            stops.append((last, now - last))
        last = now
    if not stops:
        return f"none of {at_least_us:.0f} µs or more in {seconds:.0f} s"
    at, gaps_us = (np.array(x, dtype=float) for x in zip(*stops))
    gaps_us /= 1000
    spacing_ms = np.diff(at[gaps_us >= long_us]) / 1e6
    grid = f", {100 * np.mean(np.abs(spacing_ms - 10 * np.round(spacing_ms / 10)) < 0.1):.0f} % on a 10 ms grid" \
        if spacing_ms.size >= 5 else ""
    return (f"{gaps_us.size / seconds:.0f}/s of {at_least_us:.0f} µs or more, {np.median(gaps_us):.0f} / "
            f"{np.percentile(gaps_us, 99):.0f} µs median / p99, {gaps_us.sum() / (seconds * 1e4):.1f} % of the time; "
            f"{(gaps_us >= long_us).sum() / seconds:.0f}/s of {long_us:.0f} µs or more{grid}")


def _pressing_params():
    """The pressing run's controller: the stall time at its longest, so that its reach into the
    table presses on for the run's 7.5 s rather than ending blocked after a second."""
    from reflexviz.config import ControllerParams

    return ControllerParams(stall_s=10.0)


def _pressing_trajectory(sim, dt: float = 0.005, ticks: int = 1500) -> tuple[list, np.ndarray]:
    """Observations of the fingertips reaching for a point 3 cm under the table top, the joints
    integrated kinematically (q += q̇ dt, no contact): the table's collision rows bind once the
    hand is down (with the pressing run's parameters, :func:`_pressing_params`)."""
    from reflexviz.control.controller import ReflexController
    from reflexviz.control.requests import Reach
    from reflexviz.control.signals import Observation, TactileReading

    target = np.array([0.5, 0.0, -0.03])
    controller = ReflexController(sim.robot, sim.collision, _pressing_params())
    q = sim.robot.spec.home.astype(float).copy()
    none = tuple(TactileReading.none() for _ in range(sim.robot.num_fingers))
    obs, requests = [], [Reach(target)]
    for k in range(ticks):
        o = Observation(k * dt, q.copy(), np.zeros_like(q), none)
        obs.append(o)
        cmd, _ = controller.step(o, requests)
        requests = []
        q = q + cmd.qdot * dt
    return obs, target


def _cluttered(extra_boxes: int, tmp) -> object:
    """The table scene with ``extra_boxes`` more environment boxes (13 robot geoms each) on the
    table, away from the grasp: more collision pairs to evaluate, none of them close."""
    import shutil
    from pathlib import Path

    from reflexviz._data import scenes_dir
    from reflexviz.studies.episode import Simulation

    tmp = Path(tmp)
    for f in scenes_dir().iterdir():
        if f.suffix in (".xml", ".toml") and not (tmp / f.name).exists():
            shutil.copy(f, tmp)
    names, geoms = ["table"], []
    for i in range(extra_boxes):
        side, row = (1 if i % 2 else -1), i // 2
        name = f"clutter_{i}"
        names.append(name)
        geoms.append(f'<geom name="{name}" type="box" size="0.02 0.02 0.02" '
                     f'pos="{0.25 + 0.07 * (row % 7):.3f} {side * (0.35 + 0.07 * (row // 7)):.3f} 0.02"/>')
    (tmp / f"clutter{extra_boxes}.xml").write_text(
        f'<mujoco model="clutter"><include file="table.xml"/><worldbody>{"".join(geoms)}</worldbody></mujoco>')
    (tmp / f"clutter{extra_boxes}.toml").write_text(
        f'extends = "table.toml"\nname = "clutter{extra_boxes}"\nmjcf = "clutter{extra_boxes}.xml"\n'
        f'[collision]\nenvironment = {names!r}\n'.replace("'", '"'))
    return Simulation.for_scene(tmp / f"clutter{extra_boxes}.toml")


def _control_step() -> dict:
    """The full control step (tactile, mode machine, fields, FK/J, distances, QP) per phase on
    the recorded grasp; on a trajectory pressing toward the table, its ticks where a collision
    row binds and OSQP runs, and OSQP's update + solve alone replayed on those very problems;
    and the step on the recorded grasp with 50, 102 and 206 collision pairs."""
    import tempfile

    obs, (sim, header) = _grasp_trajectory()
    start = np.array(header["object_start"])
    out: dict = {"ticks": len(obs)}
    passes = 4
    steps = _timed_steps(sim, obs, start, passes=passes)
    out["step_us"] = _stats(steps["us"])
    # The tail, three ways: each replay's; each tick at its fastest over the replays (the step's
    # own spread, without the pauses the machine adds); one unchanging tick, stepped as often
    # (the spread the machine alone adds to this code), and the machine's pauses themselves.
    replays = steps["us"].reshape(passes, -1)
    out["step_p99_over_median"] = " ".join(f"{np.percentile(r, 99) / np.median(r):.2f}" for r in replays)
    fastest = replays.min(axis=0)
    out["step_fastest_p99_over_median"] = round(float(np.percentile(fastest, 99) / np.median(fastest)), 2)
    # The slowest 1 % of each replay against the same ticks at their fastest: what the tail adds.
    top = [np.argsort(r)[-max(1, r.size // 100):] for r in replays]
    excess = np.concatenate([r[t] - fastest[t] for r, t in zip(replays, top)])
    out["step_slowest_1pct_excess_us"] = {"median": round(float(np.median(excess)), 1),
                                          "at_least_30us_pct": round(float(100 * (excess >= 30).mean()), 1)}
    fixed = _fixed_tick(sim, obs, start, steps["us"].size)
    out["fixed_tick_us"] = _stats(fixed)
    out["fixed_tick_p99_over_median"] = round(float(np.percentile(fixed, 99) / np.median(fixed)), 2)
    out["machine_pauses"] = _pauses(2.0)
    for name in ("reaching", "closing", "adjusting", "lifting", "holding"):
        if (steps["phase"] == name).any():
            out[f"step_{name}_us"] = _stats(steps["us"][steps["phase"] == name])
    out["qp_us"] = _stats(steps["qp_us"])
    pauses = steps["gc_pauses_us"]
    out["gc"] = (f"{pauses.size} collections inside {steps['us'].size} steps"
                 + (f", {np.median(pauses):.0f} / {pauses.max():.0f} µs median / max" if pauses.size else ""))
    data, geometry = sim.robot.create_data(), sim.collision.create_data()
    kin_us = []
    for o in obs:
        t0 = time.perf_counter()
        kin = sim.robot.kinematics(o.q, data)
        sim.collision.distances(kin, geometry, within=0.05)
        kin_us.append((time.perf_counter() - t0) * 1e6)
    out["kinematics_distances_us"] = _stats(kin_us)

    press, target = _pressing_trajectory(sim)
    steps = _timed_steps(sim, press, target, passes=2, params=_pressing_params())
    binding = steps["iterations"] > 0
    out["pressing_ticks"] = f"{binding.sum() // 2} of {len(press)} bind"
    out["step_binding_us"] = _stats(steps["us"][binding])
    out["step_free_us"] = _stats(steps["us"][~binding & steps["solved"]])
    out["qp_binding_us"] = _stats(steps["qp_us"][binding])
    out["osqp_iterations"] = _stats(steps["iterations"][binding])
    # OSQP inside those steps, as the QP times it: set up on a new set of rows in force, else
    # updated, then solved (warm-started on a switch).
    new = binding & steps["osqp_set_up"]
    out["osqp_setup_us"] = _stats(steps["osqp_prepare_us"][new])
    out["osqp_update_us"] = _stats(steps["osqp_prepare_us"][binding & ~new])
    out["osqp_solve_us"] = _stats(steps["osqp_solve_us"][binding])

    with tempfile.TemporaryDirectory() as tmp:
        for extra in (4, 12):  # 50 pairs + 13 per extra environment box: 102 and 206 pairs
            clutter = _cluttered(extra, tmp)
            pairs = clutter.collision.num_pairs
            out[f"step_{pairs}_pairs_us"] = _stats(_timed_steps(clutter, obs, start, passes=1)["us"])
    return out


class _MinkIK:
    """mink + DAQP on the QP the controller solves at one tick (eq. 12, in mink's terms): a
    FrameTask per fingertip centre at x + ẋ_des dt (position only) or, while reaching, the palm's
    at its twist times dt with a PostureTask holding the finger joints; a DampingTask carrying
    the controller's damping λ·w; ConfigurationLimit and CollisionAvoidanceLimit with gain dt/H
    (the horizon rows), VelocityLimit with the scene's limits, over the same collision pairs."""

    def __init__(self, sim, params, dt: float):
        import mink
        import mujoco

        self.mink, self.dt = mink, dt
        robot, spec = sim.robot, sim.robot.spec
        model = mujoco.MjModel.from_xml_path(str(spec.mjcf))
        self.configuration = mink.Configuration(model)
        self.tips = [mink.FrameTask(t.centre_site, "site", position_cost=1.0, orientation_cost=0.0) for t in spec.fingertips]
        self.palm = mink.FrameTask(spec.palm_site, "site", position_cost=1.0, orientation_cost=1.0)
        fingers = np.zeros(robot.nv)
        fingers[robot.finger_joints] = 1.0
        self.fingers = mink.PostureTask(model, cost=fingers)
        self.damping = mink.DampingTask(model, cost=np.sqrt(params.damping * spec.damping_weights))
        gain = dt / params.horizon
        self.limits = [
            mink.ConfigurationLimit(model, gain=gain),
            mink.VelocityLimit(model, dict(zip(robot.joint_names, params.velocity_scale * spec.velocity_limits))),
            mink.CollisionAvoidanceLimit(model, [([a], [b]) for a, b in sim.collision.pair_names], gain=gain,
                                         minimum_distance_from_collisions=params.safety_margin,
                                         collision_detection_distance=params.collision_activation),
        ]

    def tasks(self, controller, info) -> list | None:
        """This tick's mink tasks from what the controller asked (None where it held still)."""
        from reflexviz.grasp import Phase

        mink, kin = self.mink, controller.data.current
        if info.phase in (Phase.CLOSING, Phase.ADJUSTING, Phase.LIFTING, Phase.HOLDING) and not info.angular.any():
            for task, x, R, v in zip(self.tips, kin.x, kin.R, info.linear):
                task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(R), x + v * self.dt))
            return [*self.tips, self.damping]
        if info.phase is Phase.REACHING:
            twist = info.palm_twist  # world-aligned (v, ω) at the palm, as the controller reports it
            palm = kin.palm_pose()
            R = mink.SO3.exp(twist[3:] * self.dt) @ mink.SO3.from_matrix(palm.rotation)
            self.palm.set_target(mink.SE3.from_rotation_and_translation(R, palm.translation + twist[:3] * self.dt))
            return [self.palm, self.fingers, self.damping]
        return None

    def solve(self, q: np.ndarray, tasks: list) -> np.ndarray:
        """FK and Jacobians at q, the limits' rows (MuJoCo's distances), and DAQP: mink's IK alone."""
        self.configuration.update(q)
        self.fingers.set_target(q)
        return self.mink.solve_ik(self.configuration, tasks, self.dt, solver="daqp", limits=self.limits)


def _mink() -> dict:
    """Side by side in one run: reflexviz's full control step and mink + DAQP's IK alone on the
    tasks that step asked for, on the recorded grasp and on the pressing trajectory's binding
    ticks; timed in alternating blocks (a whole replay each, twice) and, to show what sharing
    the caches costs, interleaved tick by tick; with how far their joint velocities agree."""
    import importlib.util

    if importlib.util.find_spec("mink") is None or importlib.util.find_spec("daqp") is None:
        return {"skipped": "mink and daqp are not installed (pip install '.[bench]')"}
    from reflexviz.control.controller import ReflexController
    from reflexviz.control.requests import Reach

    obs, (sim, header) = _grasp_trajectory()
    press, target = _pressing_trajectory(sim)
    out: dict = {}
    for name, trajectory, goal, grasp in (("grasp", obs, np.array(header["object_start"]), True),
                                          ("pressing", press, target, False)):
        dt = trajectory[1].stamp - trajectory[0].stamp  # the tactile period
        # One pass: what the controller asked at each tick, mink's answer, both interleaved.
        controller = ReflexController(sim.robot, sim.collision, *([_pressing_params()] if name == "pressing" else []))
        ik = _MinkIK(sim, controller.params, dt)
        requests, asked, inter_ours, inter_mink, gap, binding = [Reach(goal, then_grasp=grasp)], [], [], [], [], []
        for k, o in enumerate(trajectory):
            t0 = time.perf_counter()
            cmd, info = controller.step(o, requests)
            t1 = time.perf_counter()
            requests = []
            tasks = ik.tasks(controller, info)
            if tasks is None or info.qp_status != "solved":
                continue
            targets = [t.transform_target_to_world.copy() if hasattr(t, "transform_target_to_world") else None for t in tasks]
            t2 = time.perf_counter()
            v = ik.solve(o.q, tasks)
            t3 = time.perf_counter()
            asked.append((k, tasks, targets))
            inter_ours.append((t1 - t0) * 1e6)
            inter_mink.append((t3 - t2) * 1e6)
            binding.append(info.qp_iterations > 0)
            gap.append(float(np.abs(v - cmd.qdot).max()))
        pick = np.array(binding) if name == "pressing" else np.ones(len(asked), dtype=bool)
        ticks = np.array([k for k, _, _ in asked])[pick]
        # Alternating blocks: the controller's whole replay, then mink's on the same ticks.
        ours, theirs = [], []
        for _ in range(2):
            steps = _timed_steps(sim, trajectory, goal, passes=1, grasp=grasp, params=controller.params)
            ours.append(steps["us"][ticks])
            for (k, tasks, targets), chosen in zip(asked, pick):
                for task, target_ in zip(tasks, targets):
                    if target_ is not None:
                        task.set_target(target_)
                t0 = time.perf_counter()
                ik.solve(trajectory[k].q, tasks)
                if chosen:
                    theirs.append((time.perf_counter() - t0) * 1e6)
        ours, theirs = np.concatenate(ours), np.array(theirs)
        out[f"{name}_ticks"] = int(ticks.size)
        out[f"{name}_reflexviz_step_us"] = _stats(ours)
        out[f"{name}_mink_daqp_ik_us"] = _stats(theirs)
        out[f"{name}_ratio"] = float(np.median(ours) / np.median(theirs))
        out[f"{name}_p99_over_median"] = (f"{np.percentile(ours, 99) / np.median(ours):.2f} / "
                                          f"{np.percentile(theirs, 99) / np.median(theirs):.2f}")
        out[f"{name}_interleaved_us"] = f"{np.median(np.array(inter_ours)[pick]):.1f} / {np.median(np.array(inter_mink)[pick]):.1f}"
        out[f"{name}_qdot_gap_rad_s"] = _stats(np.array(gap)[pick])
    return out


def _episode_speed() -> dict:
    """One CFGD episode per shape in this process: sim time over wall time, and where the wall time
    went, measured in the same run (the loop's and the backend's own timers): MuJoCo's mj_step,
    the rest of the physics period (position targets), the tactile emulation and encoders, the
    controller's step, the observers (truth, measures) and the rest (the episode's own loop)."""
    from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

    sim = Simulation.for_scene(None)
    run_episode(EpisodeConfig(object="sphere:0.02", offset=(0.0, 0.25, 0.1)), sim, trajectory=False)  # warm up
    sim_s = wall_s = 0.0
    parts = dict.fromkeys(("mujoco_step", "advance", "observe", "control", "observers"), 0.0)
    for cfg in (EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20),
                EpisodeConfig(object="cylinder:0.03x0.12", offset=(0.015, 0.0, 0.0)),
                EpisodeConfig(object="ellipsoid:0.03x0.04x0.03", offset=(0.0, 0.0, 0.015))):
        r = run_episode(cfg, sim, trajectory=False)
        sim_s += r.sim_time_s
        wall_s += r.wall_time_s
        for k in parts:
            parts[k] += r.tick_times_s[k]
    parts["advance"] -= parts["mujoco_step"]  # the period's own work beside mj_step
    shares = {k: v / wall_s for k, v in parts.items()}
    shares["rest"] = 1.0 - sum(shares.values())
    return {"realtime_factor": sim_s / wall_s, "sim_time_s": sim_s, "wall_time_s": wall_s,
            "wall_over_mujoco_step": wall_s / parts["mujoco_step"], "shares": shares, "load": _load(),
            "target": "wall ≤ 1.5 × mj_step"}


def _hold() -> dict[str, dict[str, float]]:
    """Each shape's creep in the palm frame over a minute of holding (the slow test holds ten), and
    the hold's speed (sim time over wall time, noslip included)."""
    from reflexviz.studies.episode import Simulation
    from reflexviz.studies.hold import hold_creep

    sim = Simulation.for_scene(None)
    shapes = ("box:0.05x0.07x0.10", "cylinder:0.03x0.12", "ellipsoid:0.035x0.04x0.03")
    runs = [hold_creep(spec, 60.0, sim=sim) for spec in shapes]
    return {"creep_mm": {r.object.partition(":")[0]: r.creep_m * 1e3 for r in runs},
            "realtime_factor": {r.object.partition(":")[0]: r.hold_s / r.hold_wall_s for r in runs}}


def _study() -> dict[str, float]:
    """The default ``reflexviz study`` (10 trials × 5 sizes × 3 shapes × 3 methods) on all cores."""
    from reflexviz.studies.study import progress_bar, run_study, trials

    todo = trials(10, seed=0)
    t0 = time.perf_counter()
    results = run_study(todo, progress=progress_bar(len(todo)))
    wall = time.perf_counter() - t0
    return {"wall_time_s": wall, "episodes": len(results), "target_s": 600.0}


def _engines() -> dict:
    """Episodes per second through the study's engines on the same 12 trials (3 shapes × 2 sizes ×
    vanilla and CFGD): 1 and 2 local workers, a LocalCluster of 2 single-threaded Dask workers.
    Timed from the engine's start to the last result; ``startup_s`` is the start alone."""
    from reflexviz.studies.engines import LocalPool, open_engine, run_all
    from reflexviz.studies.study import run_trial, trials

    todo = trials(1, seed=0, methods=("vanilla", "cfgd"), sizes=(0, 2))
    makers = {"local_1": lambda: LocalPool(1), "local_2": lambda: LocalPool(2), "dask_2": lambda: open_engine("dask", 2)}
    out: dict = {}
    for name, make in makers.items():
        t0 = time.perf_counter()
        try:
            engine = make()
        except ValueError as e:  # dask not installed
            out[name] = str(e)
            continue
        startup = time.perf_counter() - t0
        with engine:
            done = sum(1 for _ in run_all(engine, run_trial, todo))
        out[name] = {"episodes_per_s": done / (time.perf_counter() - t0), "startup_s": startup}
    return out


# In the page: frames in which WebGL drew (the 3D view rendered), and, once armed with
# __watch(attr, value), when #reflexviz-mode first had data-<attr> = value and when the frame that
# shows it was painted (the task after the next animation frame's rendering). Wall clock
# (Date.now), which the server's time.time() shares on one host.
PAGE_PROBE = """(() => {
  if (window.__probe) return; window.__probe = true;
  window.__drawn = 0; let drew = false;
  for (const C of [WebGL2RenderingContext, WebGLRenderingContext])
    for (const f of ['drawElements', 'drawArrays', 'drawElementsInstanced', 'drawArraysInstanced']) {
      const g = C.prototype[f];
      if (g) C.prototype[f] = function (...a) { drew = true; return g.apply(this, a); };
    }
  const loop = () => { if (drew) { window.__drawn++; drew = false; } requestAnimationFrame(loop); };
  requestAnimationFrame(loop);
  window.__seen = null;
  window.__watch = (attr, value) => {
    window.__seen = null;
    const check = () => {
      const e = document.querySelector('#reflexviz-mode');
      if (window.__seen || !e || e.dataset[attr] !== value) return;
      const shown = [Date.now()];
      window.__seen = shown;
      requestAnimationFrame(() => { const c = new MessageChannel(); c.port1.onmessage = () => shown.push(Date.now()); c.port2.postMessage(0); });
    };
    new MutationObserver(check).observe(document.body, {subtree: true, childList: true, attributes: true});
    check();
  };
})()"""


def _page_frames_hz(page, seconds: float) -> float:
    """The frames per second in which the page's 3D view rendered, over ``seconds``."""
    n0, t0 = page.evaluate("window.__drawn"), time.perf_counter()
    time.sleep(seconds)
    return (page.evaluate("window.__drawn") - n0) / (time.perf_counter() - t0)


def _seen(page, timeout_s: float) -> tuple[float, float] | None:
    """(in the DOM, painted) wall-clock times of what ``__watch`` waits for, or None in time."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        seen = page.evaluate("window.__seen")
        if seen and len(seen) == 2:
            return seen[0] / 1e3, seen[1] / 1e3
        time.sleep(0.02)
    return None


def _load() -> float:
    import os

    return round(os.getloadavg()[0], 2)


def _app() -> dict:
    """The app with one headless Chromium attached: the server's draw rate while the hand moves and
    the real-time factor; the page's 3D frames per second while the hand moves and while nothing
    does, and the bytes it receives per second; click → the banner's new mode in the page's DOM and
    painted (median / max of 8)."""
    import shutil
    import tempfile

    from playwright.sync_api import sync_playwright

    from reflexviz.app.app import App
    from reflexviz.runtime.session import Session

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    session = Session.simulated(record_dir=None)
    app = App(session, port=8500)
    session.start()
    app.start()
    delays, painted, received = [], [], []
    try:
        with sync_playwright() as p, tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
            ctx = p.chromium.launch_persistent_context(profile, executable_path=chromium, args=CHROMIUM_FLAGS,
                                                       headless=True, viewport={"width": 1280, "height": 720})
            page = ctx.new_page()
            page.on("websocket", lambda ws: ws.on("framereceived", lambda payload: received.append(len(payload))))
            page.goto(app.url)
            page.wait_for_selector("#reflexviz-mode", timeout=60_000)
            page.evaluate(PAGE_PROBE)
            time.sleep(3.0)
            b0 = sum(received)
            still_hz = _page_frames_hz(page, 6.0)
            still_kib = (sum(received) - b0) / 6.0 / 1024
            session.reach()  # the hand moves for seconds: reach, close, adjust, lift
            time.sleep(0.5)
            n0, s0, w0, b0 = app.rendered, session.frame.time, time.perf_counter(), sum(received)
            moving_hz = _page_frames_hz(page, 6.0)
            render_hz = (app.rendered - n0) / (time.perf_counter() - w0)
            rtf = (session.frame.time - s0) / (time.perf_counter() - w0)
            moving_kib = (sum(received) - b0) / (time.perf_counter() - w0) / 1024
            session.reset()
            time.sleep(1.0)
            # Timed inside the page: from the click event to the banner's mode attribute changing
            # (a MutationObserver) and to the frame that shows it painted, so the browser
            # automation's own latency is not counted.
            page.evaluate("""() => { window.__clicks = [];
                document.addEventListener('click', () => window.__clicks.push(Date.now()), true); }""")
            for _ in range(8):
                page.evaluate("window.__watch('mode', 'closing')")
                page.get_by_role("button", name="Reflexive grasp").click()
                seen = _seen(page, 30.0)
                clicked = page.evaluate("window.__clicks[window.__clicks.length - 1]") / 1e3
                if seen is not None:
                    delays.append((seen[0] - clicked) * 1e3)
                    painted.append((seen[1] - clicked) * 1e3)
                page.get_by_role("button", name="Reset").click()
                page.wait_for_function("document.querySelector('#reflexviz-mode').dataset.mode === 'idle'", polling=5)
                time.sleep(0.3)
            ctx.close()
    finally:
        app.close()
        session.close()

    def ms(x: list[float]) -> dict[str, float]:
        return {"median": float(np.median(x)), "max": float(np.max(x))} if x else {"median": math.nan, "max": math.nan}

    return {"render_hz": render_hz, "realtime_factor": rtf,
            "page_frames_hz": {"moving": moving_hz, "still": still_hz},
            "page_received_kib_s": {"moving": moving_kib, "still": still_kib},
            "click_to_mode_ms": ms(delays), "click_to_painted_ms": ms(painted), "load": _load(),
            "targets": "≥ 30 Hz, ≥ 0.95, ≤ 100 ms"}


def _lcm() -> dict:
    """LCM round trip on loopback (command out → state back, a responder echoing at once) and the
    control-period jitter of a session driving ``reflexviz sim-server`` in another process."""
    import subprocess
    import sys
    import threading

    import lcm

    from reflexviz.runtime.session import Session
    from reflexviz.backends.lcm_bridge import COMMAND, STATE
    from reflexviz.backends.reflexviz_lcm import joint_command_t, joint_state_t
    from reflexviz.config import BridgeSettings

    s = BridgeSettings(channel_prefix="BENCH_")
    a, b = lcm.LCM(s.url), lcm.LCM(s.url)
    state = joint_state_t()
    state.num_joints, state.q, state.qdot, state.tau = 15, [0.0] * 15, [0.0] * 15, [0.0] * 15
    b.subscribe(s.channel(COMMAND), lambda _c, _d: b.publish(s.channel(STATE), state.encode()))
    got = threading.Event()
    a.subscribe(s.channel(STATE), lambda _c, _d: got.set())
    stop = threading.Event()
    responder = threading.Thread(target=lambda: [b.handle_timeout(5) for _ in iter(stop.is_set, True)], daemon=True)
    responder.start()
    cmd = joint_command_t()
    cmd.num_joints = 15
    cmd.q_des = cmd.qdot_des = cmd.tau_ff = cmd.kp = cmd.kd = [0.0] * 15
    data = cmd.encode()
    rtt = []
    for _ in range(2000):
        got.clear()
        t0 = time.perf_counter()
        a.publish(s.channel(COMMAND), data)
        while not got.is_set():
            a.handle_timeout(5)
        rtt.append((time.perf_counter() - t0) * 1e6)
    stop.set()
    responder.join()

    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.channel-prefix", "BENCHSIM_"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    stamps: list[float] = []
    try:
        session = Session.on_robot(record_dir=None, bridge=BridgeSettings(channel_prefix="BENCHSIM_"))
        session.on_frame(lambda f: stamps.append(time.perf_counter()))
        session.start()
        end = time.monotonic() + 30
        while not session.safety.status().link_ok and time.monotonic() < end:
            time.sleep(0.05)
        session.arm()
        session.reach(target=np.array([0.5, 0.0, 0.05]))
        stamps.clear()
        time.sleep(10.0)
        session.close()
    finally:
        server.terminate()
        server.wait(timeout=10)
    dt = np.diff(stamps) * 1e3
    return {"round_trip_us": {"median": float(np.median(rtt)), "p99": float(np.percentile(rtt, 99))},
            "control_period_ms": {"median": float(np.median(dt)), "p99": float(np.percentile(dt, 99)),
                                  "max": float(np.max(dt))},
            "period_jitter_ms_std": float(np.std(dt)), "ticks": len(stamps)}


CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
                  "--no-first-run", "--disable-background-networking", "--disable-sync"]
STAND_IN_TARGET = (0.5, 0.0, 0.05)  # the sim-server's object, where a user would put the reach target


def _until(predicate, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def repeated_grasps(session, seconds: float, target=STAND_IN_TARGET, told: list[str] | None = None) -> list[bool]:
    """On a stand-in robot (``reflexviz sim-server``): arm, Reach + grasp the target, then Reset
    (which disarms and puts the simulated robot and object back), for ``seconds``. Whether each
    grasp reached holding; a grasp cut short by a fault counts as not. For each that did not,
    ``told`` (if given) gets what the session said: where it stopped, the phase, the controller's
    outcome and reason, the message and the safety state."""
    from reflexviz.backends.base import SafetyState
    from reflexviz.grasp import Phase

    def tell(k: int, why: str) -> None:
        results.append(False)
        if told is not None:
            f = session.frame
            info = f.info
            said = "" if info is None else f", outcome {info.outcome or 'none'}, reason {info.reason!r}"
            told.append(f"grasp {k}: {why}; phase {f.phase.value}{said}, message {f.message!r}, "
                        f"safety {f.safety.state.value if f.safety else 'none'} {f.safety.reason if f.safety else ''}")

    home = session.robot.spec.home
    results: list[bool] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        k = len(results)
        if not _until(lambda: session.frame.safety.link_ok and np.allclose(session.frame.q, home, atol=1e-3), 10):
            tell(k, "the robot not back home with the link up within 10 s")
            continue
        try:
            session.arm()
            session.reach(target=np.array(target))
        except ValueError as e:  # the link went in between
            tell(k, f"refused: {e}")
            continue
        if _until(lambda: session.frame.phase is Phase.HOLDING, 30):
            results.append(True)
        else:
            tell(k, "not holding within 30 s")
        session.reset()
        _until(lambda: session.frame.safety.state is not SafetyState.ARMED, 2)
    return results


KILLS = 3  # times the hw row kills its sim-server to time the fault on the page


def _cdp_page(pw, profile):
    """The page of a Chromium started with --remote-debugging-port=0 on ``profile``, through CDP."""
    port_file = profile / "DevToolsActivePort"
    if not _until(port_file.exists, 30):
        raise RuntimeError("the browser never opened its debugging port")
    browser = pw.chromium.connect_over_cdp(f"http://127.0.0.1:{port_file.read_text().split()[0]}")
    return next(p for c in browser.contexts for p in c.pages if p.url.startswith("http"))


def _fault_seen(server, session, page, decided: list[float], kills: list[tuple[float, float, float]]):
    """Arm the still robot, kill its sim-server and time the fault: kill → the server's decision,
    decision → the banner's FAULT in the page's DOM and painted (appended to ``kills``); the
    sim-server started again (returned) and the session reset."""
    import signal
    import subprocess

    home = session.robot.spec.home
    _until(lambda: session.frame.safety.link_ok and np.allclose(session.frame.q, home, atol=1e-3), 20)
    session.arm()
    time.sleep(2.0)
    page.evaluate("window.__watch('safety', 'fault')")
    decided.clear()
    killed = time.time()
    server.send_signal(signal.SIGKILL)
    server.wait(timeout=10)
    seen = _seen(page, 30.0)
    if decided and seen is not None:
        kills.append((decided[0] - killed, seen[0] - decided[0], seen[1] - decided[0]))
    restarted = subprocess.Popen(server.args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _until(lambda: session.frame.safety.link_ok, 30)
    session.reset()
    return restarted


def _kill_figures(kills: list[tuple[float, float, float]], tries: int) -> dict:
    if not kills:
        return {"kills_timed": f"0/{tries}"}
    k = np.array(kills) * 1e3
    return {"kills_timed": f"{len(kills)}/{tries}", "kill_to_fault_decision_ms": {"median": float(np.median(k[:, 0])), "max": float(np.max(k[:, 0]))},
            "fault_decision_to_dom_ms": {"median": float(np.median(k[:, 1])), "max": float(np.max(k[:, 1]))},
            "fault_decision_to_painted_ms": {"median": float(np.median(k[:, 2])), "max": float(np.max(k[:, 2]))}}


def _hardware(seconds: float, in_process: bool = False) -> dict:
    """The app on the hardware path as ``reflexviz hw`` runs it — its loop in a control process of
    its own (``in_process``: in the app's process, as ``--in-process`` has it), ``reflexviz
    sim-server`` in its own process, one headless Chromium on the page (its own process, as a
    user's browser is) — doing repeated grasps for ``seconds``. As an independent LCM subscriber
    of the loop's status (published and stamped every tick) sees it: the period, the true input
    age (the status's stamp less the sim-server's stamp of the older input the tick read, one
    host's clock), the share of ticks that read a sample no tick had read, the faults; from the
    Safety counts, the samples no tick read and the ticks held; in the app's process only, the
    input age sensed at each tick (since arrival, on the receiving side's clock); the page's 3D
    frames per second; then, ``KILLS`` times, the sim-server killed while armed and still (those
    timed: a kill whose robot did not come home and arm is not): kill → the loop's fault decision
    (its status), and decision → the banner's FAULT in the page's DOM and painted (median / max)."""
    import os
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from playwright.sync_api import sync_playwright

    import threading

    from reflexviz._realtime import above
    from reflexviz.app.app import App
    from reflexviz.backends.lcm_bridge import STATUS, LcmLink, on_new_samples
    from reflexviz.backends.reflexviz_lcm import controller_status_t
    from reflexviz.config import BridgeSettings
    from reflexviz.runtime.control_process import ControlOptions, ControlProcess
    from reflexviz.runtime.session import Session

    bridge = BridgeSettings(channel_prefix=f"BENCHHW{os.getpid()}_")
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.channel-prefix",
                               bridge.channel_prefix], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    statuses: list[tuple[int, int, int, str]] = []  # each tick's stamp, the state and tactile stamps read, mode
    decided: list[float] = []  # when the loop decided a fault (wall clock, its status's stamp)

    def heard(data: bytes) -> None:
        m = controller_status_t.decode(data)
        statuses.append((m.utime, m.state_utime, m.tactile_utime, m.mode))
        if m.mode == "fault" and not decided and watching.is_set():
            decided.append(m.utime * 1e-6)

    watching = threading.Event()  # the kills are under way
    listener = LcmLink(bridge.url)
    listener.subscribe(bridge.channel(STATUS), heard)
    listener.start(above(bridge.priority, 2))  # as the robot side's
    sensed: list[float] = []  # in the app's process: the input age at each tick, since arrival
    if in_process:
        session = Session.on_robot(record_dir=None, bridge=bridge)
        hw = session.backend
        session.on_frame(lambda f: sensed.append(hw.input_age_s))
    else:
        session = ControlProcess(ControlOptions(bridge=bridge, record_dir=None))
    app = App(session, port=8520)
    kills: list[tuple[float, float, float]] = []
    session.start()
    app.start()
    try:
        # Chromium's helper processes may still write to the profile as it ends: a profile left
        # behind in the temporary folder must not throw away the run's figures.
        with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
            browser = subprocess.Popen([shutil.which("chromium") or "/usr/bin/chromium", *CHROMIUM_FLAGS,
                                        f"--user-data-dir={profile}", "--remote-debugging-port=0", app.url],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            pw = sync_playwright().start()
            try:
                if not _until(lambda: len(app.server.get_clients()) == 1, 60):
                    raise RuntimeError("the browser never opened the page")
                if not _until(lambda: session.frame.safety.link_ok, 30):
                    raise RuntimeError("the sim-server never answered")
                time.sleep(3.0)  # the page has the scene
                page = _cdp_page(pw, Path(profile))
                page.evaluate(PAGE_PROBE)
                holds0, skipped0 = session.frame.safety.holds, session.frame.safety.skipped
                statuses.clear()
                sensed.clear()
                drawn0, t0 = page.evaluate("window.__drawn"), time.perf_counter()
                grasps = repeated_grasps(session, seconds)
                page_hz = (page.evaluate("window.__drawn") - drawn0) / (time.perf_counter() - t0)
                safety = session.frame.safety
                holds, skipped = safety.holds - holds0, safety.skipped - skipped0
                grasp_ticks, grasp_sensed = list(statuses), list(sensed)
                watching.set()
                for _ in range(KILLS):
                    server = _fault_seen(server, session, page, decided, kills)
            finally:
                pw.stop()
                browser.terminate()
                browser.wait(timeout=10)
    finally:
        app.close()
        session.close()
        server.terminate()
        server.wait(timeout=10)
        listener.close()
    stamp, state, tactile = (np.array(x, dtype=np.int64) for x in list(zip(*grasp_ticks))[:3])
    modes = [m for *_, m in grasp_ticks]
    period = np.diff(stamp) * 1e-3
    read = tactile > 0  # a held tick read nothing
    true_age = (stamp[read] - np.minimum(state, tactile)[read]) * 1e-3
    new_sample = on_new_samples(tactile)
    faults = sum(b == "fault" and a != "fault" for a, b in zip(modes, modes[1:]))

    def stats(x: np.ndarray) -> dict[str, float]:
        x = x[np.isfinite(x)]
        if not x.size:
            return {"median": math.nan, "p99": math.nan, "max": math.nan}
        return {"median": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}

    return {"loop": "the app's process" if in_process else "a control process",
            "control_period_ms": stats(period), "input_age_ms_sensed": stats(np.array(grasp_sensed) * 1e3),
            "input_age_ms_true": stats(true_age), "ticks_on_a_new_sample_pct": float(100 * new_sample.mean()),
            "samples_skipped": skipped, "hold_ticks": holds, "faults": faults,
            "grasps_holding": f"{sum(grasps)}/{len(grasps)}", "seconds": seconds, "page_frames_hz": page_hz,
            **_kill_figures(kills, KILLS), "load": _load()}


def _cli_help(runs: int = 7) -> dict[str, float]:
    """Wall time of ``reflexviz --help`` and ``reflexviz episode --help`` in a fresh interpreter
    (what a shell waits for), the median of ``runs``, beside the load average when they ran."""
    import os
    import subprocess

    out: dict[str, float] = {}
    for name, args in (("help_s", ["--help"]), ("episode_help_s", ["episode", "--help"])):
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "reflexviz.cli", *args], capture_output=True, check=True)
            times.append(time.perf_counter() - t0)
        out[name] = float(np.median(times))
    out["load"] = os.getloadavg()[0]
    out["target_s"] = 0.5
    return out


STALL_APP = """
import sys, time
import numpy as np
from reflexviz.config import BridgeSettings
from reflexviz.grasp import Phase
bridge = BridgeSettings(channel_prefix=sys.argv[2])
if sys.argv[1] == "process":
    from reflexviz.runtime.control_process import ControlOptions, ControlProcess
    session = ControlProcess(ControlOptions(bridge=bridge, record_dir=None))
else:
    from reflexviz.runtime.session import Session
    session = Session.on_robot(bridge=bridge, record_dir=None)
session.start()
end = time.monotonic() + 60
while time.monotonic() < end:
    try:
        session.arm()
        session.reach(target=np.array([0.5, 0.0, 0.05]))
        break
    except ValueError:
        time.sleep(0.05)
while session.frame.phase is not Phase.HOLDING and time.monotonic() < end:
    time.sleep(0.02)
print(getattr(getattr(session, "process", None), "pid", 0), flush=True)
time.sleep(600)
"""
"""The app's process of the stall rows: the session in it, or its control process (``process``), grasping."""


def _app_stalled(where: str, stop_s: float = 2.0) -> dict:
    """A stand-in robot holding a grasp driven from an app process (``where``: ``process``, its loop
    in a control process; ``app``, in the app's own process), as an independent LCM subscriber
    sees it: the app process SIGSTOPped ``stop_s`` mid-hold (the longest gap between commands
    while it was stopped, the commands' median period, whether the status still said holding
    after), then killed mid-hold (kill → the first zero command after it, kill → the control
    process gone)."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from reflexviz._realtime import above
    from reflexviz.backends.lcm_bridge import COMMAND, STATUS, LcmLink
    from reflexviz.backends.reflexviz_lcm import controller_status_t, joint_command_t
    from reflexviz.config import BridgeSettings

    bridge = BridgeSettings(channel_prefix=f"BENCHSTALL{os.getpid()}{where}_")
    commands: list[tuple[float, bool]] = []  # arrival, zero velocity
    modes: list[tuple[float, str]] = []
    listener = LcmLink(bridge.url)
    listener.subscribe(bridge.channel(COMMAND), lambda d: commands.append(
        (time.monotonic(), not any(joint_command_t.decode(d).qdot_des))))
    listener.subscribe(bridge.channel(STATUS), lambda d: modes.append((time.monotonic(), controller_status_t.decode(d).mode)))
    listener.start(above(bridge.priority, 2))  # as the robot side's
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.channel-prefix",
                               bridge.channel_prefix, "--yaw", "20"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    app = subprocess.Popen([sys.executable, "-c", STALL_APP, where, bridge.channel_prefix], stdout=subprocess.PIPE,
                           text=True)
    try:
        child = int(app.stdout.readline() or 0)
        held = bool(modes) and modes[-1][1] == "holding"
        time.sleep(1.0)
        stopped = time.monotonic()
        app.send_signal(signal.SIGSTOP)
        time.sleep(stop_s)
        app.send_signal(signal.SIGCONT)
        resumed = time.monotonic()
        time.sleep(1.0)
        during = [t for t, _ in commands if stopped <= t <= resumed + 0.5]
        gaps = np.diff([stopped, *during]) * 1e3 if during else np.array([(resumed - stopped) * 1e3])
        period = np.diff([t for t, _ in commands if t >= stopped - 1.0]) * 1e3
        still_holding = held and bool(modes) and modes[-1][1] == "holding" and time.monotonic() - modes[-1][0] < 0.1
        killed = time.monotonic()
        app.send_signal(signal.SIGKILL)
        app.wait(timeout=10)
        gone = math.nan
        if child:
            end = killed + 5
            while time.monotonic() < end:
                try:
                    if Path(f"/proc/{child}/stat").read_text().split()[2] == "Z":
                        break
                except OSError:
                    break
                time.sleep(0.002)
            gone = (time.monotonic() - killed) * 1e3
        time.sleep(0.5)
        zero = next((t for t, z in commands if t > killed and z), math.nan)
    finally:
        for p in (app, server):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        listener.close()
    return {"held_before": held, "longest_gap_while_stopped_ms": float(np.max(gaps)),
            "period_ms_median": float(np.median(period)) if len(period) else math.nan,
            "still_holding_after": still_holding, "kill_to_zero_command_ms": (zero - killed) * 1e3,
            "kill_to_control_process_gone_ms": gone, "load": _load()}


SOAK_APP = """
import json, sys
from reflexviz.app.app import App
from reflexviz.bench import _until, repeated_grasps
from reflexviz.config import BridgeSettings
from reflexviz.runtime.control_process import ControlOptions, ControlProcess

if __name__ == "__main__":
    control = ControlProcess(ControlOptions(bridge=BridgeSettings(channel_prefix=sys.argv[1]), record_dir=None))
    app = App(control, port=int(sys.argv[3]))
    control.start()
    app.start()
    print("SOAK", app.url, flush=True)
    _until(lambda: control.frame.safety.link_ok, 60)  # the control process up, the robot heard (20 s at load 14)
    told = []
    grasps = repeated_grasps(control, float(sys.argv[2]), told=told)
    print("GRASPS", json.dumps({"held": grasps, "told": told}), flush=True)
    app.close()
    control.close()
"""
"""The app's process of the soak: ``reflexviz hw`` as a user runs it (viser, the control process), grasping."""


def _said(process, word: str) -> str:
    """What ``process`` printed after ``word`` on a line of its own ('' if it ended first)."""
    for line in process.stdout:
        if line.startswith(word + " "):
            return line[len(word) + 1:].strip()
    return ""


def _soak(seconds: float) -> dict:
    """``reflexviz hw`` (the app, its control process) against a stand-in robot at 10 ms jitter and
    5 % loss, a CPU hog and one headless Chromium on the page, grasps repeated for ``seconds``; a
    third of the way in the browser is stopped for 10 s (its websocket stops reading), at two thirds
    the app process for 2 s. As an independent LCM subscriber sees it: the period between
    status messages (the loop publishes one every tick and stamps it), the faults (entries into fault),
    the grasps holding; and, for the five longest periods, when they came and how late a probe
    thread above every other thread of the run woke then (late too: the machine stalled)."""
    import json
    import os
    import shutil
    import signal
    import subprocess
    import sys
    import tempfile
    import threading

    from reflexviz._realtime import above
    from reflexviz.backends.lcm_bridge import STATUS, LcmLink
    from reflexviz.backends.reflexviz_lcm import controller_status_t
    from reflexviz.config import BridgeSettings

    bridge = BridgeSettings(channel_prefix=f"BENCHSOAK{os.getpid()}_")
    statuses: list[controller_status_t] = []  # the loop publishes its status every tick, armed or not
    listener = LcmLink(bridge.url)
    listener.subscribe(bridge.channel(STATUS), lambda d: statuses.append(controller_status_t.decode(d)))
    listener.start(above(bridge.priority, 2))  # as the robot side's
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.channel-prefix",
                               bridge.channel_prefix, "--yaw", "20", "--jitter-ms", "10", "--loss", "0.05"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    app = subprocess.Popen([sys.executable, "-c", SOAK_APP, bridge.channel_prefix, str(seconds), "8530"],
                           stdout=subprocess.PIPE, text=True)
    loads = []  # the load average, every second of the run
    sampling = threading.Event()

    def sample_load() -> None:
        while not sampling.wait(1.0):
            loads.append(_load())
    threading.Thread(target=sample_load, daemon=True).start()
    stalls: list[tuple[float, float]] = []  # (wall time, s late) of the probe's wake-ups 2 ms late or more

    def probe() -> None:
        """A thread above every other of the run that sleeps 1 ms at a time: late when the machine
        (its kernel, the hypervisor below it) or this process (its GIL) held it up."""
        from reflexviz._realtime import prioritise

        prioritise(above(bridge.priority, 4))
        while not sampling.is_set():
            t0 = time.time()
            time.sleep(0.001)
            late = time.time() - t0 - 0.001
            if late >= 0.002:
                stalls.append((t0, late))
    threading.Thread(target=probe, daemon=True).start()
    try:
        url = _said(app, "SOAK")
        with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
            browser = subprocess.Popen([shutil.which("chromium") or "/usr/bin/chromium", *CHROMIUM_FLAGS,
                                        f"--user-data-dir={profile}", url],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                start = time.monotonic()
                stops = {}  # when each was stopped, in the listener's clock (s)
                for at, who, hold, name in ((seconds / 3, browser, 10.0, "browser"), (2 * seconds / 3, app, 2.0, "app")):
                    while time.monotonic() - start < at:
                        time.sleep(1.0)
                    stops[name] = time.time()
                    who.send_signal(signal.SIGSTOP)
                    time.sleep(hold)
                    who.send_signal(signal.SIGCONT)
                said = json.loads(_said(app, "GRASPS") or '{"held": [], "told": []}')
                grasps, told = said["held"], said["told"]
            finally:
                browser.terminate()
                browser.wait(timeout=10)
    finally:
        sampling.set()
        for p in (app, server, hog):
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
        listener.close()
    stamps = np.array([m.utime for m in statuses], dtype=float) * 1e-6  # stamped by the control loop as it published
    period = np.diff(stamps) * 1e3
    worst = np.argsort(period)[::-1][:5]
    modes = [m.mode for m in statuses]
    faults = sum(b == "fault" and a != "fault" for a, b in zip(modes, modes[1:]))
    return {"control_period_ms": {"median": float(np.median(period)), "p99": float(np.percentile(period, 99)),
                                  "max": float(np.max(period))},
            "faults": faults, "grasps_holding": f"{sum(grasps)}/{len(grasps)}",
            "not_held": "; ".join(told) or "none", "seconds": seconds,
            "worst_periods": [{"ms": float(period[i]), "at_s": float(stamps[i] - stamps[0]), "mode": modes[i + 1],
                               "probe_late_ms": 1e3 * max((late for at, late in stalls
                                                           if stamps[i] - 0.005 <= at <= stamps[i + 1]), default=0.0)}
                              for i in worst],
            "probe_late": {"over_10_ms": sum(late >= 0.010 for _, late in stalls),
                           "max_ms": 1e3 * max((late for _, late in stalls), default=0.0)},
            "stopped_at_s": {k: float(v - stamps[0]) for k, v in stops.items()},
            "load": float(np.mean(loads)) if loads else _load()}


def _app_stalls() -> dict:
    """Before and after, side by side in one run: the loop in the app's process, and in its own."""
    return {"in_app_process": _app_stalled("app"), "control_process": _app_stalled("process")}


ROWS: dict[str, tuple[str, Callable[[], dict]]] = {
    "cli_help": ("reflexviz --help, episode --help in a fresh interpreter (s, median of 7; load; target ≤ 0.5)", _cli_help),
    "table1_s": ("Table I, 3 shapes × 100 trials × 2 methods (3 runs)", _table1),
    "control": ("control step per phase, its tail beside the machine's, binding, OSQP inside it as the QP times it, 50/102/206 pairs (µs median / p99 / n)", _control_step),
    "mink": ("the full step beside mink + DAQP's IK alone, per tick, one run (µs; ratio; q̇ gap rad/s)", _mink),
    "episode": ("headless episode: × real time, wall time over MuJoCo's mj_step alone, and its shares in mj_step / physics period / sensing / control step / observers / the rest", _episode_speed),
    "app": ("web app with one browser (server draws Hz, real-time factor; page frames/s and KiB/s moving / still; "
            "click → mode in the DOM, painted ms)", _app),
    "lcm": ("LCM round trip (µs) and hardware-path control period (ms) against sim-server", _lcm),
    "hw": ("reflexviz hw (its control process) + Chromium, 60 s of grasps (period, input age true ms; new-sample "
           "ticks, skipped; holds, faults; page frames/s; sim-server killed: kill → fault decision → DOM, painted ms)",
           lambda: {**_hardware(60.0), "app_stalled": _app_stalls()}),
    "hw_in_process": ("the same with the loop in the app's process, as --in-process (also input age sensed)",
                      lambda: _hardware(60.0, in_process=True)),
    "hw_5min": ("the same as hw for 5 minutes (opt-in: --only hw_5min)", lambda: _hardware(300.0)),
    "hw_stall": ("the app process SIGSTOPped 2 s mid-hold, then killed: the loop in the app's process beside "
                 "its own control process (longest command gap ms, period ms, still holding; kill → zero "
                 "command, → control process gone ms)", _app_stalls),
    "hw_soak": ("reflexviz hw + Chromium at 10 ms jitter, 5 % loss, a CPU hog, 30 minutes of grasps (--soak-minutes); "
                "the page stopped 10 s, the app 2 s (control period ms, faults, grasps holding, how the others ended)",
                lambda: _soak(SOAK_S)),
    "hold": ("creep over a 60 s hold, box / cylinder / ellipsoid (mm; target ≤ 1 over 600 s), × real time", _hold),
    "study": ("default study, 450 episodes on all cores (s; target ≤ 600)", _study),
    "engines": ("episodes/s: 1 and 2 local workers, 2-worker Dask LocalCluster (and start-up s)", _engines),
}


OPT_IN = {"hw_in_process", "hw_5min", "hw_stall", "hw_soak"}  # long rows, run only when named
SOAK_S = 1800.0  # the hw_soak row's length (run_bench's soak_s)


def run_bench(only: list[str], as_json: bool, soak_s: float = 1800.0) -> int:
    global SOAK_S
    SOAK_S = soak_s
    unknown = sorted(set(only) - set(ROWS))
    if unknown:
        raise SystemExit(f"unknown bench rows {unknown}; known: {sorted(ROWS)}")
    results: dict[str, dict] = {}
    for name, (label, fn) in ROWS.items():
        if (only and name not in only) or (not only and name in OPT_IN):
            continue
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(sys.stderr) if as_json else contextlib.nullcontext():
            results[name] = fn()  # with --json, what a row prints (viser's banner) goes to stderr
        if not as_json:
            def show(v) -> str:
                if isinstance(v, dict):
                    return " / ".join(show(x) for x in v.values())
                return v if isinstance(v, str) else f"{v:.4g}"

            figures = ", ".join(f"{k} {show(v)}" for k, v in results[name].items())
            print(f"{label:60s} {figures}  ({time.perf_counter() - t0:.1f} s)", flush=True)
    if as_json:
        print(json.dumps(results))
    return 0
