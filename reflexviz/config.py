"""The one typed configuration: controller, sensor and bridge parameters with their valid ranges.

The CLI (tyro, nested flags such as ``--controller.stable-threshold-deg``), the GUI (fields
built from the metadata) and preset files (TOML) all read and write these dataclasses;
``validated`` refuses a value out of range, naming the field by its label.

Each number's metadata holds its ``label`` (the paper's symbol), ``unit``, ``range``, ``doc``
and whether the GUI shows it as a ``slider``; ``help`` is the text tyro shows for its flag.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Literal, get_args

Method = Literal["vanilla", "pgd", "cfgd"]
METHODS: tuple[Method, ...] = get_args(Method)
StabilityEstimate = Literal["mean", "debiased"]
STABILITY_ESTIMATES: tuple[StabilityEstimate, ...] = get_args(StabilityEstimate)


def _p(default: float, lo: float, hi: float, unit: str, label: str, doc: str, slider: bool = False):
    """A number in [lo, hi] with its label, unit and doc (and whether the GUI gives it a field)."""
    return field(default=default, metadata={"label": label, "unit": unit, "range": (lo, hi), "doc": doc,
                                            "slider": slider, "help": f"{label}: {doc}; in [{lo}, {hi}] {unit}".rstrip()})


def _choice(default: str, choices: tuple[str, ...], label: str, doc: str):
    return field(default=default, metadata={"label": label, "choices": choices, "doc": doc,
                                            "help": f"{label}: {doc}"})


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the reflexive controller (labels are the paper's symbols)."""

    method: Method = _choice("cfgd", METHODS, "Method",
                             "the grasp adjustment, cfgd (eq. 11) or pgd (eq. 4), or vanilla (no reflex: lift on two contacts)")
    stable_threshold_deg: float = _p(10.0, 0.5, 90.0, "deg", "Stable threshold",
                                     "lift once the mean angle ½f is below this", slider=True)
    delta_deg: float = _p(45.0, 0.0, 180.0, "deg", "δ sensing cap", "valid sensing cap half-angle δ", slider=True)
    closing_speed: float = _p(0.03, 0.001, 0.2, "m/s", "V_c closing", "gripper-closing speed V_c", slider=True)
    adjust_speed: float = _p(0.0015, 0.0, 0.02, "m²/(s·rad)", "V_a adjusting", "grasp-adjustment gain V_a", slider=True)
    rotation_speed: float = _p(1.0, 0.0, 5.0, "rad/s", "W rotation", "fingertip rotation speed W", slider=True)
    normal_speed: float = _p(0.002, -0.05, 0.05, "m/s", "V_n normal",
                             "normal term V_n of eq. 14 while adjusting (> 0 eases off the object, < 0 presses in)",
                             slider=True)
    normal_force_gain: float = _p(0.01, 0.0, 0.02, "m/(s·N)", "V_n force gain",
                                  "while adjusting, each tip also eases off by this times its sensed normal force "
                                  "above the adjusting force (0: eq. 14's V_n alone)", slider=True)
    adjust_force: float = _p(2.0, 0.0, 30.0, "N", "Adjusting force",
                             "the normal force above which a tip eases off faster while adjusting (V_n force gain)",
                             slider=True)
    stable_dwell_ms: float = _p(0.0, 0.0, 500.0, "ms", "Stable dwell",
                                "lift once every finger has touched with ½f below the threshold this long "
                                "(0: the paper's rule, on the first such sample)", slider=True)
    stability_window_ms: float = _p(50.0, 0.0, 1000.0, "ms", "Stability window τ",
                                    "judge stability on the angles φ_j (eq. 10) averaged over this time constant, "
                                    "lifting once f̄ + t·σ_f̄ is below the threshold (0: the paper's rule, "
                                    "on one sample's f)", slider=True)
    stability_confidence: float = _p(0.95, 0.5, 0.999, "", "Stability confidence",
                                     "how sure the averaged f must be to lie below the threshold (t = Student's "
                                     "quantile of it)", slider=True)
    stability_estimate: StabilityEstimate = _choice(
        "mean", STABILITY_ESTIMATES, "Stability estimate",
        "what the window estimates: mean, the average of each φ_j (the noise reads it high: lifts late, and from "
        "2.5 mm of noise never), or debiased, √(mean φ_j² − B_j) with B_j the noise's share of φ_j² read off "
        "consecutive samples (grasp.estimate)")
    contact_debounce_ms: float = _p(50.0, 0.0, 500.0, "ms", "Contact debounce",
                                    "while adjusting, ride out a contact loss shorter than this on the last contact "
                                    "points (0: the paper's rule, back to closing at once)", slider=True)
    closing_budget_s: float = _p(4.0, 0.5, 60.0, "s", "Closing budget",
                                 "closing this long without sensed contact on every finger ends the grasp: "
                                 "closed on nothing (the fingers open, then idle)")
    stall_s: float = _p(1.0, 0.1, 10.0, "s", "Stall time",
                        "a reach, a close, a release or a home that gains under 1 mm (0.01 rad) in this long "
                        "has stopped: reach blocked, closed on nothing, named by what binds")
    horizon: float = _p(0.1, 0.005, 2.0, "s", "H horizon", "limit horizon H", slider=True)
    safety_margin: float = _p(0.005, 0.0, 0.05, "m", "ε_Γ margin", "minimum collision distance ε_Γ", slider=True)
    collision_activation: float = _p(0.05, 0.01, 0.3, "m", "Collision rows within",
                                     "collision pairs closer than this get a QP row", slider=True)
    velocity_scale: float = _p(1.0, 0.05, 1.0, "", "q̇ limit scale", "fraction of the joint speed limits used", slider=True)
    reach_gain: float = _p(2.0, 0.1, 10.0, "1/s", "Reach gain", "gain of the reaching / pose task")
    damping: float = _p(1e-4, 1e-8, 1.0, "", "λ damping", "joint-velocity damping λ of the QP")
    contact_probability: float = _p(0.5, 0.01, 0.99, "", "Contact probability",
                                    "a tip is in contact above this probability")
    grip_force: float = _p(4.0, 0.5, 30.0, "N", "Grip force",
                           "mean normal force of the fingertips while lifting and holding (one squeeze for all)",
                           slider=True)


@dataclass(frozen=True)
class SensorParams:
    """The emulated fingertip sensor (simulation only)."""

    rate_hz: float = _p(200.0, 10.0, 1000.0, "Hz", "Rate", "tactile sampling rate")
    noise_m: float = _p(0.0005, 0.0, 0.02, "m", "Noise", "Gaussian noise on the contact location", slider=True)
    latency_ms: float = _p(5.0, 0.0, 1000.0, "ms", "Latency", "reading delay", slider=True)
    dropout: float = _p(0.0, 0.0, 0.999, "", "Dropout", "probability that a reading is lost", slider=True)
    min_force: float = _p(1.0, 0.0, 30.0, "N", "Min force", "normal force below which no contact is reported",
                          slider=True)
    cap_enabled: bool = True
    """No reading outside the tip's valid sensing cap (±45° by -135°..+45° around its forward axis)."""

    @staticmethod
    def ideal() -> "SensorParams":
        return SensorParams(noise_m=0.0, latency_ms=0.0, dropout=0.0, min_force=0.05, cap_enabled=False)


@dataclass(frozen=True)
class EpisodeParams:
    """The simulated episode's world in a study or sweep: the object and the perception error."""

    perception_scale: float = _p(1.0, 0.0, 4.0, "×", "Perception error scale",
                                 "multiplies the study's perception errors (box yaw, cylinder and ellipsoid offsets)")
    yaw_deg: float = _p(0.0, 0.0, 90.0, "deg", "Extra yaw",
                        "yaw of every object about the vertical, its sign drawn per trial (added to a box's own)")
    mass: float = _p(0.15, 0.01, 5.0, "kg", "Object mass", "mass of the grasped object")
    friction: float = _p(1.0, 0.05, 3.0, "", "Friction", "sliding friction coefficient of the object")


@dataclass(frozen=True)
class BridgeSettings:
    """The hardware bridge over LCM (see static/lcm-protocol.md)."""

    url: str = "udpm://239.255.76.67:7667?ttl=0"
    """LCM URL; ttl=0 keeps the traffic on this host."""
    channel_prefix: str = "REFLEXVIZ_"
    """Channels are <prefix>JOINT_STATE, <prefix>JOINT_COMMAND, <prefix>TACTILE, <prefix>STATUS."""
    hold_age_periods: float = _p(2.0, 1.0, 20.0, "periods", "Hold age",
                                 "state or tactile older than this holds the robot still for the tick (counted)")
    fault_age_ms: float = _p(100.0, 10.0, 2000.0, "ms", "Fault age",
                             "state or tactile older than this faults: zero velocity until a re-arm")
    joint_margin: float = _p(0.05, 0.0, 0.5, "rad", "Joint margin", "accepted overshoot of measured joints past their limits")
    check_latency: bool = False
    """Also judge age by the sender's utime (wall clock, µs); needs clocks synchronised (same host, PTP, chrony)."""
    priority: int = _p(20, 0, 99, "", "Real-time priority",
                       "SCHED_FIFO priority of the control thread (the receive thread runs one above it, "
                       "the sim-server two above), 0 for normal scheduling "
                       "(needs root or CAP_SYS_NICE; without it, a raised nice value if allowed)")
    kp: float = _p(0.0, 0.0, 1000.0, "N·m/rad", "K_p", "advisory position gain sent with each command")
    kd: float = _p(0.0, 0.0, 100.0, "N·m·s/rad", "K_d", "advisory velocity gain sent with each command")

    def channel(self, name: str) -> str:
        return f"{self.channel_prefix}{name}"


@dataclass(frozen=True)
class ViewSettings:
    """How the app's page is drawn: how often while something moves and while nothing does, and
    what a browser that renders on its CPU draws faster without. The environment map's light and
    the shadows are off by default: in a CPU-rendered page (SwiftShader) each frame took seconds
    with them beside other work, and a fault reached the screen seconds late."""

    moving_hz: float = _p(30.0, 1.0, 60.0, "Hz", "View rate, moving",
                          "scene and banner updates per second while a body moves or the shown state changes")
    still_hz: float = _p(2.0, 0.2, 30.0, "Hz", "View rate, still",
                         "updates per second while no body moves (readouts, the overlays' sensor noise)")
    shadows: bool = False
    """Shadows on the table (a browser on a GPU draws them at no cost)."""
    environment_light: bool = False
    """The environment map's light rather than an ambient one (a browser on a GPU draws it at no cost)."""
    fine_meshes: bool = True
    """Fine spheres, capsules and cylinders (coarse ones have a quarter of the triangles)."""


@dataclass(frozen=True)
class FoxgloveSettings:
    """The live stream to Foxglove's WebSocket protocol (``reflexviz app --foxglove``): where its
    server listens and how often it sends the latest frame."""

    host: str = "127.0.0.1"
    """Interface the stream serves on (it has no token: 0.0.0.0 shows the session to anyone who reaches the port)."""
    port: int = _p(8765, 0, 65535, "", "Foxglove port",
                   "port of the WebSocket server (Foxglove's default; 0: any free one)")
    rate_hz: float = _p(30.0, 1.0, 200.0, "Hz", "Foxglove rate",
                        "frames sent per second at most (each a new control tick)")


def metadata(cls: type, name: str):
    """The metadata (label, unit, range, doc, …) of the field ``name`` of ``cls``."""
    for f in fields(cls):
        if f.name == name:
            return f.metadata
    raise KeyError(f"{cls.__name__} has no parameter {name!r}")


def parameter_range(cls: type, name: str) -> tuple[float, float] | None:
    return metadata(cls, name).get("range")


def validated(params):
    """Return ``params`` unchanged if every value is a choice offered or a finite number inside its
    range, else raise ValueError naming the field by its label."""
    for f in fields(params):
        value, meta = getattr(params, f.name), f.metadata
        if "choices" in meta and value not in meta["choices"]:
            raise ValueError(f"{meta['label']} must be one of {', '.join(meta['choices'])}, got {value!r}")
        if "range" not in meta:
            continue
        (lo, hi), label = meta["range"], meta["label"]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{label} must be a finite number, got {value!r}")
        if not lo <= value <= hi:
            raise ValueError(f"{label} = {value} is outside its range [{lo}, {hi}] {meta['unit']}".rstrip())
    return params


PREDATED = {"contact_debounce_ms": 0.0, "stable_dwell_ms": 0.0, "closing_budget_s": 60.0, "stall_s": 10.0,
            "stability_window_ms": 0.0}
"""Controller parameters added since the first logs were written, at the value that a log which
does not name them ran with (the paper's rule; the closing budget and stall time at their
longest, the nearest to the none those logs ran with). (A log names every parameter it ran with, V_n
included, so a changed default does not change how an older log re-runs.)"""


def logged_params(values: dict) -> ControllerParams:
    """The controller parameters a log records, validated (those it predates as it ran them)."""
    return validated(ControllerParams(**{**PREDATED, **values}))


def with_value(params, name: str, value):
    """A copy of ``params`` with one value changed, validated."""
    return validated(replace(params, **{name: value}))


@dataclass(frozen=True)
class Preset:
    controller: ControllerParams = ControllerParams()
    sensor: SensorParams = SensorParams()

    def save(self, path: Path) -> None:
        lines = []
        for section, params in (("controller", self.controller), ("sensor", self.sensor)):
            lines.append(f"[{section}]")
            for key, value in asdict(params).items():
                lines.append(f"{key} = {str(value).lower() if isinstance(value, bool) else repr(value)}".replace("'", '"'))
            lines.append("")
        Path(path).write_text("\n".join(lines))

    @staticmethod
    def load(path: Path) -> "Preset":
        try:
            raw = tomllib.loads(Path(path).read_text())
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise ValueError(f"{path}: cannot read preset: {e}") from e
        out = {}
        for section, cls in (("controller", ControllerParams), ("sensor", SensorParams)):
            values = raw.get(section, {})
            known = {f.name for f in fields(cls)}
            unknown = set(values) - known
            if unknown:
                raise ValueError(f"{path}: unknown {section} parameters {sorted(unknown)}")
            try:
                out[section] = validated(cls(**values))
            except (TypeError, ValueError) as e:
                raise ValueError(f"{path}: [{section}] {e}") from e
        return Preset(**out)
