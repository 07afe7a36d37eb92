"""A recorded episode as something to look at again: its frames rebuilt on the episode's own
MuJoCo model."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from reflexviz.runtime.session import Frame
from reflexviz.backends.mujoco_sim import OBJECT_BODY, build_model
from reflexviz.backends.objects import parse_object
from reflexviz.control.controller import Phase, StepInfo
from reflexviz.log import LogError
from reflexviz.recording import Recording
from reflexviz.robot import RobotModel, load_scene


class ReplayScene:
    """The episode's MuJoCo model (its scene and its object) posed at any tick."""

    def __init__(self, rec: Recording):
        self.rec = rec
        h = rec.header
        try:
            self.spec = load_scene(Path(h["scene"]))
        except ValueError as e:
            raise LogError(f"{rec.path}: the log's scene cannot be loaded: {e}") from None
        obj_spec = h["config"]["object"]
        obj = None
        if obj_spec and h["backend"] != "lcm":  # a real robot's object is not in the log
            try:
                obj = parse_object(obj_spec)
            except ValueError as e:
                raise LogError(f"{rec.path}: the log's object cannot be rebuilt: {e}") from None
        self.model = build_model(self.spec, obj)
        self.data = mujoco.MjData(self.model)
        self.robot = RobotModel(self.spec)
        self.robot_data = self.robot.create_data()
        m = self.model
        self.qpos_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.robot.joint_names])
        self.object_adr = m.jnt_qposadr[m.body_jntadr[m.body(OBJECT_BODY).id]] if obj is not None else None

    def frame(self, i: int) -> Frame:
        r, d = self.rec, self.data
        d.qpos[self.qpos_adr] = r.q[i]
        if self.object_adr is not None and np.all(np.isfinite(r.object_position[i])):
            d.qpos[self.object_adr:self.object_adr + 3] = r.object_position[i]
            quat = r.object_quat[i] if np.all(np.isfinite(r.object_quat[i])) else np.array([1.0, 0, 0, 0])
            d.qpos[self.object_adr + 3:self.object_adr + 7] = quat
        mujoco.mj_kinematics(self.model, d)
        kin = self.robot.kinematics(r.q[i], self.robot_data)
        m = self.robot.num_fingers
        touch = np.all(np.isfinite(r.contacts[i]), axis=1)
        phase = Phase(r.phase[i])
        info = StepInfo(phase, touch, r.contacts[i], r.normals[i], r.angles[i], r.theta[i],
                        np.nan_to_num(r.linear[i]), np.zeros((m, 3)))
        return Frame(
            tick=i, time=float(r.t[i]), phase=phase, info=info, q=r.q[i].copy(),
            body_xpos=d.xpos.copy(), body_xquat=d.xquat.copy(), palm=kin.palm_pose(), palm_target=None,
            tip_x=kin.x, tip_R=kin.R, object_position=r.object_position[i].copy(),
            probabilities=np.nan_to_num(r.probability[i]), forces=np.nan_to_num(r.force[i]), paused=True,
            control_rate_hz=0.0, realtime_factor=0.0, qp_time_us=0.0, episode=0, model=self.model,
            message=f"replay {r.path.name}: t = {r.t[i] - r.t[0]:.2f} s of {r.duration:.2f} s", truth=r.truth_at(i))
