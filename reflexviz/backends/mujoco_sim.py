"""The MuJoCo backend: 1 kHz physics and low-level velocity tracking, tactile readings at
the sensor rate, all in simulated time and deterministic for a seed."""

from __future__ import annotations

import math
import time
from collections import deque

import mujoco
import numpy as np

from reflexviz.backends._servo import follow
from reflexviz.backends.base import Display, ObjectPose
from reflexviz.backends.objects import ObjectSpec
from reflexviz.backends.sensor import TactileEmulator, cap_frame, tip_contacts
from reflexviz.backends.truth import ContactTruth, contact_truth
from reflexviz.config import SensorParams
from reflexviz.control.signals import Command, Observation, TactileReading
from reflexviz.robot.model import RobotModel
from reflexviz.robot.scene import SceneError, SceneSpec

ARM_WINDUP = 0.05  # rad: how far a joint target may run ahead of the joint (arm)
FINGER_WINDUP = 0.25  # rad: for fingers, which press on the object through this offset
OBJECT_BODY = "object"
SPRING_STIFFNESS = 60.0  # N/m of the object drag spring, as in MuJoCo's simulate viewer
SPRING_DAMPING = 4.0  # N·s/m
SPRING_MAX_FORCE = 20.0  # N per axis
STATE = mujoco.mjtState.mjSTATE_INTEGRATION  # everything mj_step reads, warm start included


def build_model(scene: SceneSpec, obj: ObjectSpec | None) -> mujoco.MjModel:
    """The scene's MJCF plus the object as a free body (unknown to the controller)."""
    try:
        spec = mujoco.MjSpec.from_file(str(scene.mjcf))
    except ValueError as e:
        raise SceneError(f"{scene.mjcf}: MuJoCo could not read this scene: {e}") from e
    if obj is not None:
        body = spec.worldbody.add_body(name=OBJECT_BODY, pos=default_pose(scene, obj).position.tolist())
        body.add_freejoint(name="object_free")
        geom_kw = dict(name="object_geom", rgba=[0.2, 0.55, 0.85, 1], mass=obj.mass,
                       friction=[obj.friction, 0.02, 0.0001], condim=6, contype=3, conaffinity=3)
        if obj.kind == "mesh":
            import trimesh

            mesh = trimesh.load(obj.mesh, force="mesh")
            scale = obj.size[3]
            spec.add_mesh(name="object_mesh", uservert=(mesh.vertices * scale).ravel().tolist(),
                          userface=np.asarray(mesh.faces).ravel().tolist())
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="object_mesh", **geom_kw)
        else:
            kind = getattr(mujoco.mjtGeom, f"mjGEOM_{obj.kind.upper()}")
            body.add_geom(type=kind, size=obj.mujoco_size() + [0] * (3 - len(obj.mujoco_size())), **geom_kw)
        # MuJoCo gives a contact the larger sliding friction of its two geoms: lower the robot's
        # (the first top-level body) to the object's so that a slippery object grips as slippery.
        for geom in spec.worldbody.bodies[0].find_all("geom"):
            geom.friction = [min(geom.friction[0], obj.friction), *geom.friction[1:]]
    return spec.compile()


def _is_position_actuator(m: mujoco.MjModel, a: int) -> bool:
    """MuJoCo's ``<position>``: force = kp·(ctrl − q) − kv·q̇, a gain kp > 0 on the control and
    the bias −kp on the joint's position (a ``<general>`` written so counts as one)."""
    kp = m.actuator_gainprm[a, 0]
    return (m.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED and m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE
            and kp > 0 and m.actuator_biasprm[a, 0] == 0 and math.isclose(m.actuator_biasprm[a, 1], -kp)
            and m.actuator_biasprm[a, 2] <= 0)


def _kind(m: mujoco.MjModel, a: int) -> str:
    """An actuator's kind, in the MJCF's words, for a message."""
    if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
        return f"{mujoco.mjtTrn(m.actuator_trntype[a]).name.removeprefix('mjTRN_').lower()}-driven"
    if m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE:
        return "motor"
    if m.actuator_gainprm[a, 0] > 0 and m.actuator_biasprm[a, 1] == 0 and m.actuator_biasprm[a, 2] < 0:
        return "velocity"
    return "general"


def joint_actuators(m: mujoco.MjModel, joints: tuple[str, ...], file: object) -> np.ndarray:
    """Each joint's position actuator, found by what it drives (MuJoCo's transmission:
    ``actuator_trntype`` joint, ``actuator_trnid``), whatever it is named. A joint with none, or
    with only actuators of another kind, or with two, is a SceneError naming it and what to add."""
    out, problems = [], []
    for name in joints:
        j = m.joint(name).id
        driving = [a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == j]
        position = [a for a in driving if _is_position_actuator(m, a)]
        add = f'add <position joint="{name}" kp="…"/> to its <actuator>'
        if len(position) == 1:
            out.append(position[0])
        elif len(position) > 1:
            problems.append(f"joint '{name}' has {len(position)} position actuators "
                            f"({', '.join(repr(m.actuator(a).name) for a in position)}): keep one")
        elif driving:
            problems.append(f"joint '{name}' is driven by {', '.join(f'the {_kind(m, a)} actuator {m.actuator(a).name!r}' for a in driving)}, "
                            f"not a position actuator (reflexviz commands joint positions): {add}")
        else:
            problems.append(f"joint '{name}' has no actuator: {add}")
    if problems:
        raise SceneError(f"{file}: " + "; ".join(problems))
    return np.array(out, dtype=int)


def substeps(timestep: float, period: float) -> tuple[int, float]:
    """Physics steps per control period and the timestep that makes them add up to it exactly:
    the scene's timestep where it divides the period, else the period over the next whole number
    of steps (a shorter timestep, never a longer one: a 2 ms scene runs a 5 ms period as 3 steps
    of 1.667 ms, where rounding to 2 steps made the 200 Hz loop run every 4 ms)."""
    k = max(1, math.ceil(period / timestep - 1e-9))
    return k, (timestep if abs(k * timestep - period) <= 1e-9 * period else period / k)


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A run of consecutive addresses as a slice (a view, several times cheaper to read and write)."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


def _reading(r: TactileReading) -> list:
    return [r.stamp, r.probability, *np.asarray(r.point_tip, dtype=float).tolist(), r.force]


def _unreading(v: list) -> TactileReading:
    nan = lambda x: np.nan if x is None else float(x)  # noqa: E731 (JSON writes NaN as null)
    return TactileReading(nan(v[0]), nan(v[1]), np.array([nan(x) for x in v[2:5]]), nan(v[5]))


def default_pose(scene: SceneSpec, obj: ObjectSpec | None, yaw: float = 0.0) -> ObjectPose:
    """Upright on the scene's table top at its object place."""
    return ObjectPose(np.array([*scene.object_place, scene.table_height + (obj.half_height() if obj is not None else 0.0)]),
                      yaw)


class MujocoSim:
    """A simulated robot behind the backend interface; it owns its physics (``simulation``)."""

    realtime = False  # simulated time: it advances only when asked
    safety = None  # nothing to arm: a simulation is always safe to move

    def __init__(self, scene: SceneSpec, robot: RobotModel, obj: ObjectSpec | None, sensor: SensorParams = SensorParams(),
                 seed: int = 0, start_pose: ObjectPose | None = None):
        self.scene, self.robot, self.seed = scene, robot, seed
        self.sensor = TactileEmulator(sensor, robot.num_fingers, seed)
        self._load(obj, start_pose or default_pose(scene, obj))

    @property
    def simulation(self) -> "MujocoSim":
        return self

    def _load(self, obj: ObjectSpec | None, start_pose: ObjectPose) -> None:
        scene, robot = self.scene, self.robot
        self.object, self.start_pose = obj, start_pose
        self.model = build_model(scene, obj)
        self.scene_timestep = float(self.model.opt.timestep)  # the MJCF's; a period it does not divide shortens it
        self.data = mujoco.MjData(self.model)
        m = self.model
        names = robot.joint_names
        self.qpos_adr = _as_slice(np.array([m.jnt_qposadr[m.joint(n).id] for n in names]))
        self.dof_adr = _as_slice(np.array([m.jnt_dofadr[m.joint(n).id] for n in names]))
        self.act = _as_slice(joint_actuators(m, names, scene.mjcf))
        try:
            self.caps = [cap_frame(a) for a in robot.reference_directions]
        except ValueError as e:
            raise SceneError(f"{scene.robot}: {e}") from None
        self.tip_geoms = [m.geom(t.geom).id for t in scene.fingertips]
        self.tip_sites = [m.site(t.centre_site).id for t in scene.fingertips]
        root = m.body_rootid[m.site_bodyid[self.tip_sites[0]]]
        self.robot_geoms = m.body_rootid[m.geom_bodyid] == root  # (ngeom,) bool
        self.object_body = m.body(OBJECT_BODY).id if obj is not None else -1
        self.object_geoms = (m.geom_bodyid == self.object_body) & (self.object_body >= 0)  # (ngeom,) bool
        self.windup = np.where(np.isin(np.arange(robot.nv), robot.finger_joints), FINGER_WINDUP, ARM_WINDUP)
        self.reset()

    # State -----------------------------------------------------------------------------------
    def reset(self, q: np.ndarray | None = None) -> None:
        """Robot at ``q`` (default: the scene's home), object at its start pose, a fresh sensor."""
        q = self.scene.home if q is None else q
        params = self.sensor.params
        self.control_period = 1.0 / params.rate_hz
        self.substeps, self.model.opt.timestep = substeps(self.scene_timestep, self.control_period)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_adr] = q
        self.target = np.array(q, dtype=float)
        self.qdot_des = np.zeros(self.robot.nv)
        self._pull: np.ndarray | None = None
        self._before_last_step = np.empty(mujoco.mj_stateSize(self.model, STATE))
        self.stepping_s = 0.0
        """Wall time spent in MuJoCo's own mj_step, summed (a bench figure: the episode's floor)."""
        self._stepped = False  # derived data (contacts, site poses) are those of the last mj_step, not of a forward pass
        if self.object is not None:
            self._teleport(self.start_pose)
        self.data.ctrl[self.act] = self.target
        mujoco.mj_forward(self.model, self.data)
        self.sensor = TactileEmulator(params, self.robot.num_fingers, self.seed)

    def _teleport(self, pose: ObjectPose) -> None:
        adr = self.model.jnt_qposadr[self.model.body_jntadr[self.object_body]]
        dadr = self.model.jnt_dofadr[self.model.body_jntadr[self.object_body]]
        self.data.qpos[adr : adr + 3] = pose.position
        self.data.qpos[adr + 3 : adr + 7] = [np.cos(pose.yaw / 2), 0, 0, np.sin(pose.yaw / 2)]
        self.data.qvel[dadr : dadr + 6] = 0
        mujoco.mj_forward(self.model, self.data)

    # Simulation capability -------------------------------------------------------------------
    def place_object(self, pose: ObjectPose) -> None:
        if self.object is None:
            raise ValueError("this scene has no object")
        self.start_pose = ObjectPose(np.array(pose.position, dtype=float), float(pose.yaw))
        self._pull = None
        self._teleport(self.start_pose)

    def pull_object(self, target: np.ndarray | None) -> None:
        self._pull = None if target is None else np.array(target, dtype=float)

    def set_object(self, obj: ObjectSpec, pose: ObjectPose) -> None:
        self._load(obj, pose)

    def set_sensor(self, params: SensorParams) -> None:
        self.sensor.params = params

    def object_position(self) -> np.ndarray:
        return self.data.xpos[self.object_body].copy() if self.object_body >= 0 else np.full(3, np.nan)

    def object_quat(self) -> np.ndarray:
        return self.data.xquat[self.object_body].copy() if self.object_body >= 0 else np.full(4, np.nan)

    def truth(self) -> ContactTruth:
        d = self.data
        return contact_truth(self.model, d, self.tip_geoms, d.site_xpos[self.tip_sites], self.object_geoms,
                             self.robot.opposition)

    # Snapshots: an episode begun mid-session can be run again exactly ----------------------------
    def snapshot(self) -> dict:
        """Everything the next period depends on, as plain numbers: the physics state (and the
        one before the last physics step, whose derived data the sensors read), the position
        targets, the commanded velocity, the drag, and the sensor's random state and queue."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE))
        mujoco.mj_getState(self.model, self.data, state, STATE)
        sensor = self.sensor
        return {"state": state.tolist(), "before_last_step": self._before_last_step.tolist() if self._stepped else None,
                "target": self.target.tolist(), "qdot_des": self.qdot_des.tolist(),
                "pull": None if self._pull is None else self._pull.tolist(),
                "sensor_rng": sensor.rng.bit_generator.state,
                "sensor_queue": [[t, [_reading(r) for r in rs]] for t, rs in sensor._queue],
                "sensor_delivered": [_reading(r) for r in sensor._delivered]}

    def restore(self, snap: dict) -> None:
        """Back to a :meth:`snapshot` of this model (raises ValueError if it is not one)."""
        m, d = self.model, self.data
        state = np.asarray(snap["state"], dtype=float)
        if state.shape != (mujoco.mj_stateSize(m, STATE),):
            raise ValueError(f"a snapshot of {state.size} numbers does not fit this model's state")
        if snap["before_last_step"] is not None:
            mujoco.mj_setState(m, d, np.asarray(snap["before_last_step"], dtype=float), STATE)
            mujoco.mj_step(m, d)  # the same step again: state and derived data as they were
            now = np.empty_like(state)
            mujoco.mj_getState(m, d, now, STATE)
            if not np.array_equal(now, state):
                raise ValueError("the snapshot's last physics step does not lead to its state")
        else:
            mujoco.mj_setState(m, d, state, STATE)
            mujoco.mj_forward(m, d)
        self.target = np.array(snap["target"], dtype=float)
        self.qdot_des = np.array(snap["qdot_des"], dtype=float)
        self._pull = None if snap["pull"] is None else np.array(snap["pull"], dtype=float)
        sensor = self.sensor
        sensor.rng.bit_generator.state = snap["sensor_rng"]
        sensor._queue = deque((t, tuple(_unreading(r) for r in rs)) for t, rs in snap["sensor_queue"])
        sensor._delivered = tuple(_unreading(r) for r in snap["sensor_delivered"])

    def display(self) -> Display:
        d = self.data
        return Display(self.model, d.qpos[self.qpos_adr].copy(), d.xpos.copy(), d.xquat.copy())

    @property
    def time(self) -> float:
        return float(self.data.time)

    def close(self) -> None:
        """Nothing to release."""

    # Backend interface ---------------------------------------------------------------------
    def observe(self) -> Observation:
        d = self.data
        q = d.qpos[self.qpos_adr].copy()
        readings = []
        contacts = tip_contacts(self.model, d, self.tip_geoms, self.robot_geoms)
        for i, (s, (force, point)) in enumerate(zip(self.tip_sites, contacts)):
            R = d.site_xmat[s].reshape(3, 3)
            readings.append(self.sensor.reading(self.time, force, point, d.site_xpos[s], R, self.robot.tip_radii[i],
                                                self.caps[i]))
        tactile = self.sensor.sample(self.time, tuple(readings))
        return Observation(self.time, q, d.qvel[self.dof_adr].copy(), tactile)

    def apply(self, command: Command) -> None:
        qdot = np.asarray(command.qdot, dtype=float)
        if qdot.shape != (self.robot.nv,) or not np.all(np.isfinite(qdot)):
            qdot = np.zeros(self.robot.nv)  # a bad command is a stop, never a motion
        self.qdot_des = qdot

    def _apply_pull(self) -> None:
        body = self.object_body
        if body < 0:
            return
        if self._pull is None:
            self.data.xfrc_applied[body, :3] = 0.0
            return
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        force = SPRING_STIFFNESS * (self._pull - self.data.xpos[body]) - SPRING_DAMPING * vel[3:]
        self.data.xfrc_applied[body, :3] = np.clip(force, -SPRING_MAX_FORCE, SPRING_MAX_FORCE)

    def advance(self) -> None:
        """One control period of 1 kHz steps: integrate q̇_des into the position targets."""
        self._apply_pull()
        m, d = self.model, self.data
        step = self.qdot_des * m.opt.timestep
        q_min, q_max, windup = self.robot.q_min, self.robot.q_max, self.windup
        target, qpos, adr, ctrl, act, clock = self.target, d.qpos, self.qpos_adr, d.ctrl, self.act, time.perf_counter
        for _ in range(self.substeps):
            follow(target, step, qpos[adr], windup, q_min, q_max)  # qpos[adr]: a view when the robot's joints are consecutive
            ctrl[act] = target
            if _ == self.substeps - 1:
                mujoco.mj_getState(m, d, self._before_last_step, STATE)
            t0 = clock()
            mujoco.mj_step(m, d)
            self.stepping_s += clock() - t0
        self._stepped = True
