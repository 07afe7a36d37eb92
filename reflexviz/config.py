"""The one typed configuration: controller and sensor parameters with their valid ranges.

The CLI (tyro), the GUI (sliders built from the ranges) and preset files (TOML) all
read and write these dataclasses; ``validated`` refuses a value out of range.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

Method = Literal["vanilla", "pgd", "cfgd"]


def _p(default: float, lo: float, hi: float, unit: str, doc: str):
    return field(default=default, metadata={"range": (lo, hi), "unit": unit, "doc": doc})


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of the reflexive controller (paper symbols in brackets)."""

    method: Method = "cfgd"
    """Grasp adjustment: "cfgd" (eq. 11), "pgd" (eq. 4), or "vanilla" (no reflex: lift on two contacts)."""
    stable_threshold_deg: float = _p(10.0, 0.5, 90.0, "deg", "lift once the mean angle ½f is below this")
    delta_deg: float = _p(45.0, 0.0, 180.0, "deg", "valid sensing cap half-angle δ")
    closing_speed: float = _p(0.03, 0.001, 0.2, "m/s", "gripper-closing speed V_c")
    adjust_speed: float = _p(0.0015, 0.0, 0.02, "m²/(s·rad)", "grasp-adjustment gain V_a")
    rotation_speed: float = _p(1.0, 0.0, 5.0, "rad/s", "fingertip rotation speed W")
    normal_speed: float = _p(0.0, -0.05, 0.05, "m/s", "sticky-skin normal term V_n")
    horizon: float = _p(0.1, 0.005, 2.0, "s", "limit horizon H")
    safety_margin: float = _p(0.005, 0.0, 0.05, "m", "minimum collision distance ε_Γ")
    collision_activation: float = _p(0.05, 0.01, 0.3, "m", "collision pairs closer than this get a QP row")
    velocity_scale: float = _p(1.0, 0.05, 1.0, "", "fraction of the joint speed limits used")
    reach_gain: float = _p(2.0, 0.1, 10.0, "1/s", "gain of the reaching / pose task")
    damping: float = _p(1e-4, 1e-8, 1.0, "", "joint-velocity damping λ of the QP")
    contact_probability: float = _p(0.5, 0.01, 0.99, "", "a tip is in contact above this probability")
    grip_force: float = _p(4.0, 0.5, 30.0, "N", "normal force each fingertip holds while lifting")


@dataclass(frozen=True)
class SensorParams:
    """The emulated fingertip sensor (simulation only)."""

    rate_hz: float = _p(200.0, 10.0, 1000.0, "Hz", "tactile sampling rate")
    noise_m: float = _p(0.0005, 0.0, 0.005, "m", "Gaussian noise on the contact location")
    latency_ms: float = _p(5.0, 0.0, 100.0, "ms", "reading delay")
    dropout: float = _p(0.0, 0.0, 0.9, "", "probability that a reading is lost")
    min_force: float = _p(1.0, 0.0, 10.0, "N", "normal force below which no contact is reported")
    cap_enabled: bool = True
    """No reading outside the tip's valid sensing cap (±45° by -135°..+45° around its forward axis)."""

    @staticmethod
    def ideal() -> "SensorParams":
        return SensorParams(noise_m=0.0, latency_ms=0.0, dropout=0.0, min_force=0.05, cap_enabled=False)


@dataclass(frozen=True)
class BridgeSettings:
    """The hardware bridge over LCM (see static/lcm-protocol.md)."""

    url: str = "udpm://239.255.76.67:7667?ttl=0"
    """LCM URL; ttl=0 keeps the traffic on this host."""
    channel_prefix: str = "REFLEXVIZ_"
    """Channels are <prefix>JOINT_STATE, <prefix>JOINT_COMMAND, <prefix>TACTILE, <prefix>STATUS."""
    watchdog_periods: float = _p(3.0, 1.0, 50.0, "periods", "state or tactile older than this ⇒ fault")
    motion_max_age_periods: float = _p(2.0, 1.0, 50.0, "periods", "no motion command from a state older than this")
    joint_margin: float = _p(0.05, 0.0, 0.5, "rad", "accepted overshoot of measured joints past their limits")
    check_latency: bool = True
    """Also judge age by the sender's utime (wall clock, µs); needs clocks synchronised (same host, PTP, chrony)."""
    kp: float = _p(0.0, 0.0, 1000.0, "N·m/rad", "advisory position gain sent with each command")
    kd: float = _p(0.0, 0.0, 100.0, "N·m·s/rad", "advisory velocity gain sent with each command")

    def channel(self, name: str) -> str:
        return f"{self.channel_prefix}{name}"


def parameter_range(cls: type, name: str) -> tuple[float, float] | None:
    for f in fields(cls):
        if f.name == name:
            return f.metadata.get("range")
    raise KeyError(f"{cls.__name__} has no parameter {name!r}")


def validated(params):
    """Return ``params`` unchanged if every value is finite and inside its range, else raise ValueError."""
    for f in fields(params):
        value = getattr(params, f.name)
        rng = f.metadata.get("range")
        if rng is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{f.name} must be a finite number, got {value!r}")
        if not rng[0] <= value <= rng[1]:
            raise ValueError(f"{f.name} = {value} is outside its range [{rng[0]}, {rng[1]}] {f.metadata['unit']}")
    if getattr(params, "method", "cfgd") not in ("vanilla", "pgd", "cfgd"):
        raise ValueError(f"method must be vanilla, pgd or cfgd, got {params.method!r}")
    return params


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
