"""``reflexviz scene check FILE``: a scene read as every verb reads it, one line per finding —
what is right, and what to fix. A finding that would stop an episode (the scene refused, the
simulation and the controller's model disagreeing, a finger, an actuator or a collision pair
not found, a home pose closed or in collision) fails the check; the others are told."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from reflexviz.backends.mujoco_sim import build_model, joint_actuators, substeps
from reflexviz.backends.objects import DEFAULT_OBJECT, parse_object
from reflexviz.backends.sensor import cap_frame
from reflexviz.config import ControllerParams, SensorParams
from reflexviz.robot import CollisionModel, RobotModel, SceneError, load_scene
from reflexviz.robot.scene import SceneSpec

KINEMATICS_TOLERANCE = 1e-9  # m and rad: MuJoCo and Pinocchio on every named site
POSES = 20  # random poses, uniform within the joint limits (seed 0)


@dataclass(frozen=True)
class Finding:
    ok: bool
    what: str
    text: str
    stops: bool = True
    """A failed finding that would stop an episode (else it is told and the check still passes)."""

    def line(self) -> str:
        mark = "ok  " if self.ok else ("FIX " if self.stops else "note")
        return f"{mark} {self.what}: {self.text}"


def _sites(robot: RobotModel, spec: SceneSpec) -> list[str]:
    return [spec.palm_site] + [s for t in spec.fingertips for s in (t.centre_site, t.reference_site)]


def _kinematics(robot: RobotModel, m: mujoco.MjModel, spec: SceneSpec) -> Finding:
    """Every named site's pose from MuJoCo and from Pinocchio at random poses within the limits."""
    d = mujoco.MjData(m)
    data = robot.create_data()
    missing = [n for n in robot.joint_names if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) < 0]
    if missing:
        return Finding(False, "kinematics", f"the scene's MJCF has no joint {', '.join(missing)} of {spec.robot.name}")
    qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in robot.joint_names])
    names = _sites(robot, spec)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in names]
    if min(sites) < 0:
        return Finding(False, "kinematics", f"the scene's MJCF has no site {names[sites.index(-1)]}")
    frames = [robot.model.getFrameId(n) for n in names]
    rng = np.random.default_rng(0)
    worst_p, worst_r, where = 0.0, 0.0, ""
    lo, hi = robot.q_min, robot.q_max
    for _ in range(POSES):
        q = rng.uniform(np.maximum(lo, -math.pi), np.minimum(hi, math.pi))
        d.qpos[:] = m.qpos0
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        kin = robot.kinematics(q, data)
        for name, s, f in zip(names, sites, frames):
            pose = kin.data.oMf[f]
            dp = float(np.abs(d.site_xpos[s] - pose.translation).max())
            dr = float(np.abs(d.site_xmat[s].reshape(3, 3) - pose.rotation).max())
            if max(dp, dr) > max(worst_p, worst_r):
                where = name
            worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
    text = (f"MuJoCo and Pinocchio agree on {len(names)} sites at {POSES} random poses "
            f"(position {worst_p:.1g} m, orientation {worst_r:.1g})")
    if max(worst_p, worst_r) <= KINEMATICS_TOLERANCE:
        return Finding(True, "kinematics", text + f" ≤ {KINEMATICS_TOLERANCE:g}")
    return Finding(False, "kinematics", text.replace("agree", "disagree") + f" > {KINEMATICS_TOLERANCE:g}, worst at "
                   f"{where}: make the robot the first top-level body of the scene, with an identity pose, no "
                   f"<frame> elements and an explicit <inertial> on every body")


def _fingertips(robot: RobotModel, m: mujoco.MjModel, spec: SceneSpec) -> list[Finding]:
    out = []
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    obj = 3  # the simulation's object collides with contype and conaffinity 3
    for i, tip in enumerate(spec.fingertips):
        g, s = m.geom(tip.geom).id, m.site(tip.centre_site).id
        radius = robot.tip_radii[i]
        problems = []
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_SPHERE or not math.isclose(m.geom_size[g, 0], radius, rel_tol=1e-9):
            problems.append(f"MuJoCo's {tip.geom} is not the sphere of radius {radius * 1000:g} mm Pinocchio reads")
        off = float(np.linalg.norm(d.geom_xpos[g] - d.site_xpos[s]))
        if off > KINEMATICS_TOLERANCE:
            problems.append(f"{tip.centre_site} lies {off * 1000:.3g} mm from {tip.geom}'s centre: put it there")
        if not (m.geom_contype[g] & obj or m.geom_conaffinity[g] & obj):
            problems.append(f"{tip.geom} collides with nothing the simulation's object does (contype and conaffinity "
                            f"{m.geom_contype[g]}, {m.geom_conaffinity[g]}; the object's are 3)")
        a = robot.reference_directions[i]
        try:
            cap_frame(a)
        except ValueError as e:
            problems.append(str(e))
        joints = [robot.joint_names[j] for j in robot.finger_joints
                  if j in _moves(robot, robot.tip_frames[i])]
        if not joints:
            problems.append("no joint moves it without moving the palm: it is not on a finger")
        what = f"fingertip {tip.name}"
        if problems:
            out.append(Finding(False, what, "; ".join(problems)))
        else:
            out.append(Finding(True, what, f"sphere {tip.geom} of radius {radius * 1000:g} mm, sensing cap centred on "
                               f"{tip.reference_site} (a = {a[0]:.2f} {a[1]:.2f} {a[2]:.2f} in {tip.centre_site}'s "
                               f"axes), moved by {', '.join(joints)}"))
    return out


def _moves(robot: RobotModel, frame: int) -> set[int]:
    model = robot.model
    return {model.joints[j].idx_v for j in model.supports[model.frames[frame].parentJoint][1:]}


def _actuators(robot: RobotModel, m: mujoco.MjModel, spec: SceneSpec) -> Finding:
    try:
        act = joint_actuators(m, robot.joint_names, spec.mjcf.name)
    except SceneError as e:
        return Finding(False, "actuators", str(e))
    renamed = [f"{j} → {m.actuator(int(a)).name}" for j, a in zip(robot.joint_names, act) if m.actuator(int(a)).name != j]
    return Finding(True, "actuators", f"a position actuator drives each of the {robot.nv} joints"
                   + (f" ({len(renamed)} named otherwise, e.g. {renamed[0]})" if renamed else ""))


def _timestep(m: mujoco.MjModel) -> Finding:
    period = 1.0 / SensorParams().rate_hz
    dt = float(m.opt.timestep)
    k, used = substeps(dt, period)
    if used == dt:
        return Finding(True, "timestep", f"{dt * 1000:g} ms, {k} steps a {period * 1000:g} ms control period")
    return Finding(False, "timestep", f"{dt * 1000:g} ms does not divide the {period * 1000:g} ms control period "
                   f"({period / dt:.4g} steps): the simulation runs {k} steps of {used * 1000:.4g} ms instead; set "
                   f"<option timestep> to {period * 1000:g} ms over a whole number (e.g. {period * 1000 / k:.4g} or "
                   f"{period * 1000 / max(1, k - 1):.4g} ms) to run the physics as written", stops=False)


def _home(robot: RobotModel, collision: CollisionModel, spec: SceneSpec) -> list[Finding]:
    kin = robot.kinematics(spec.home, robot.create_data())
    x = kin.x
    # How far each tip stands off the grasp centre along the closing direction (turned to home).
    closing = robot.home_palm_rotation @ robot.approach_rotation.T @ robot.closing_direction
    opening = np.abs((x - kin.centre()) @ closing) - robot.tip_radii
    obj = parse_object(DEFAULT_OBJECT)
    half_width = max(obj.size[0], obj.size[1]) / 2
    narrow = [spec.fingertips[i].name for i in np.flatnonzero(opening < half_width)]
    lo, hi = (f"{v * 1000:.0f}" for v in (opening.min(), opening.max()))
    out = [Finding(not narrow, "home open",
                   f"the fingertips {lo if lo == hi else f'{lo}–{hi}'} mm from the grasp centre along the closing "
                   f"direction, the default box "
                   f"({DEFAULT_OBJECT}) {half_width * 1000:.0f} mm wide of its centre" +
                   (f": open {', '.join(narrow)} wider at home" if narrow else ": it fits between them"))]
    margin = ControllerParams().safety_margin
    d = collision.distances(kin, collision.create_data())
    near = sorted((v, a, b) for (a, b), v in zip(collision.pair_names, d.values.tolist()) if v < margin)
    close = [f"{a}–{b} {1000 * v:.1f} mm" for v, a, b in near[:3]] + ([f"{len(near) - 3} more"] if len(near) > 3 else [])
    lowest = float(np.min(x[:, 2] - robot.tip_radii)) - spec.table_height
    if close:
        out.append(Finding(False, "home clear", f"pairs within the {margin * 1000:g} mm safety margin at home: "
                           f"{'; '.join(close)}: move home apart"))
    elif lowest <= 0:
        out.append(Finding(False, "home clear", f"the fingertips reach {-lowest * 1000:.0f} mm below the table top"))
    else:
        out.append(Finding(True, "home clear", f"every pair beyond the {margin * 1000:g} mm safety margin "
                           f"(nearest {1000 * float(d.values.min()):.0f} mm), the fingertips {lowest * 1000:.0f} mm "
                           f"above the table top"))
    return out


def check_scene(path) -> list[Finding]:
    """Every finding on the scene at ``path`` (a file or an installed scene's name), in order;
    a scene that cannot be read stops at the finding that says why."""
    try:
        spec = load_scene(path)
    except SceneError as e:
        return [Finding(False, "scene", str(e))]
    out = [Finding(True, "scene", f"{spec.name} ({spec.path}): robot {spec.robot.name}, world {spec.mjcf.name}, "
                   f"{len(spec.fingertips)} fingertips")]
    try:
        robot = RobotModel(spec)
    except SceneError as e:
        return out + [Finding(False, "robot", str(e))]
    try:
        m = build_model(spec, None)
    except (SceneError, ValueError) as e:
        return out + [Finding(False, "world", str(e))]
    out += [_kinematics(robot, m, spec), *_fingertips(robot, m, spec), _actuators(robot, m, spec), _timestep(m)]
    try:
        collision = CollisionModel(robot)
    except SceneError as e:
        return out + [Finding(False, "collision", str(e))]
    env = sum(1 for a, b in collision.pair_names if a in spec.environment or b in spec.environment)
    out.append(Finding(True, "collision", f"{collision.num_pairs} pairs, every geom named found "
                       f"({collision.num_pairs - env} within the robot, {env} against {', '.join(spec.environment)})"))
    return out + _home(robot, collision, spec)


def passed(findings: list[Finding]) -> bool:
    """No finding that would stop an episode."""
    return all(f.ok or not f.stops for f in findings)
