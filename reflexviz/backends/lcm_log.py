"""A session recorded with LCM's own ``lcm-logger`` as an episode, so that ``reflexviz replay``
and ``reflexviz export`` open it like an episode log.

An LCM log holds every message on the channels it recorded, stamped when the logger received
it. One tick is made per ``<prefix>STATUS`` message (reflexviz publishes one per control period,
after its command), or per joint state when only the robot's channels were recorded. A status
names the joint state and tactile message its period's step read (by their utime): the tick
takes those, and the command received before it; a tick without them (a held period, a robot-only
log, a message the logger missed) takes the newest received before it. The controller's
contacts, normals, φᵢ (eq. 10) and θᵢ are read again from the tactile readings at the measured
pose, as the controller reads them (a contact lost while adjusting held at its last direction, as
the step held it). What is not on the wire stays unknown: the controller's
parameters (the header carries the defaults), its desired fingertip velocities and the object.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import lcm
import numpy as np

from reflexviz.backends.lcm_bridge import COMMAND, STATE, STATUS, TACTILE, MessageError, decode_state, \
    decode_tactile, observation
from reflexviz.backends.reflexviz_lcm import controller_status_t, joint_command_t
from reflexviz.config import BridgeSettings, ControllerParams, SensorParams
from reflexviz.control.controller import ReflexController
from reflexviz.grasp import Phase
from reflexviz.log import LogError, header, tactile_record
from reflexviz.robot import CollisionModel, RobotModel, load_scene

SYNC = b"\xed\xa1\xda\x01"  # the first bytes of every event in an LCM log
RECENT = 400  # joint states and tactile messages kept by utime for the statuses that name them (2 s at 200 Hz)


def is_lcm_log(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(4) == SYNC
    except OSError:
        return False


def _prefix(channels: set[str], path: Path) -> str:
    prefixes = sorted(c[: -len(STATE)] for c in channels if c.endswith(STATE))
    if not prefixes:
        raise LogError(f"{path}: an LCM log without a …{STATE} channel: no robot was recorded "
                       f"(channels: {', '.join(sorted(channels)) or 'none'})")
    if len(prefixes) > 1:
        raise LogError(f"{path}: an LCM log of {len(prefixes)} robots (prefixes {', '.join(prefixes)}): "
                       "record one per log (lcm-logger -c 'PREFIX.*')")
    return prefixes[0]


def read_lcm_log(path: Path, scene: Path | str | None = None) -> tuple[dict, list[dict], list[dict]]:
    """Header, ticks and events in the episode log's shape (:mod:`reflexviz.log`), on ``scene``
    (default: the built-in one; its joint and fingertip counts must match the recording)."""
    path = Path(path)
    try:
        events = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(path), "r")]
    except (OSError, ValueError) as e:
        raise LogError(f"{path}: cannot read the LCM log: {e}") from None
    prefix = _prefix({c for _, c, _ in events}, path)
    robot = RobotModel(load_scene(scene))
    controller = ReflexController(robot, CollisionModel(robot))
    data = robot.create_data()
    clock = prefix + (STATUS if any(c == prefix + STATUS for _, c, _ in events) else STATE)
    state = tactile = command = status = None
    states: OrderedDict[int, object] = OrderedDict()  # the recent ones, by utime
    tactiles: OrderedDict[int, object] = OrderedDict()
    malformed: list[str] = []
    ticks: list[dict] = []
    for utime, channel, raw in events:
        name = channel[len(prefix):] if channel.startswith(prefix) else None
        try:
            if name == STATE:
                state = _recent(states, decode_state(raw, robot.nv, robot.q_min, robot.q_max,
                                                     BridgeSettings().joint_margin))
            elif name == TACTILE:
                tactile = _recent(tactiles, decode_tactile(raw, robot.num_fingers))
            elif name == COMMAND:
                command = joint_command_t.decode(raw)
            elif name == STATUS:
                status = controller_status_t.decode(raw)
        except (MessageError, ValueError) as e:  # lcm's decode raises ValueError on a wrong type
            malformed.append(str(e))
            continue
        if channel == clock and state is not None:
            read_state, read_tactile = state, tactile
            if name == STATUS and status.state_utime in states and status.tactile_utime in tactiles:
                read_state, read_tactile = states[status.state_utime], tactiles[status.tactile_utime]
            ticks.append(_tick(utime * 1e-6, read_state, read_tactile, command, status, robot, controller, data))
    if not ticks:
        why = f" (the first malformed message: {malformed[0]})" if malformed else ""
        raise LogError(f"{path}: no {prefix}{STATE} message to make a tick of{why}: nothing to replay")
    params = ControllerParams()
    head = header(source="lcm-logger", backend="lcm", scene=robot.spec, object_spec="", obj=None,
                  method=params.method, seed=0, yaw_deg=0.0, offset=None, params=params, sensor=SensorParams(),
                  object_start=np.full(3, np.nan), q_start=np.array(ticks[0]["q"]), request=None)
    return head, ticks, []


def _recent(recent: OrderedDict, msg):
    """Keep ``msg`` by its utime among the last RECENT; return it."""
    recent[msg.utime] = msg
    if len(recent) > RECENT:
        recent.popitem(last=False)
    return msg


def _tick(t: float, state, tactile, command, status, robot: RobotModel, controller: ReflexController, data) -> dict:
    obs = observation(state, tactile, t, robot.num_fingers)
    m = robot.num_fingers
    phase = status.mode if status is not None else Phase.IDLE.value  # (an unknown mode is refused as in any log)
    try:
        read_in = Phase(phase)
    except ValueError:  # the log's checks refuse it, with the file and the tick
        read_in = Phase.IDLE
    sensed = controller.reread(obs, robot.kinematics(obs.q, data), read_in)
    qdot = np.asarray(command.qdot_des, dtype=float) if command is not None else np.full(robot.nv, np.nan)
    return {"t": t, "q": obs.q, "qdot_cmd": qdot, "phase": phase, "tactile": [tactile_record(r) for r in obs.tactile],
            "contacts": sensed.c, "normals": sensed.n, "angles": sensed.angles, "theta": sensed.theta,
            "linear": np.full((m, 3), np.nan), "qp": "", "object": np.full(3, np.nan),
            "object_quat": np.full(4, np.nan), "truth": None}
