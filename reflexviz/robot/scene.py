"""The typed scene description: which MJCF files, which fingertips, which collision pairs.

A scene is a TOML file beside its MJCF files. Sizes and poses live only in the MJCF;
the TOML names what the controller needs from it, so another robot is plugged in by
writing files, not code.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reflexviz._data import scenes_dir


class SceneError(ValueError):
    """A malformed scene or model file; the message names the file, the element and what was expected."""


@dataclass(frozen=True)
class FingertipSpec:
    name: str
    geom: str
    centre_site: str
    reference_site: str


@dataclass(frozen=True)
class PairGroup:
    a: tuple[str, ...]
    b: tuple[str, ...]


DEFAULT_OBJECT_PLACE = np.array([0.5, 0.0])  # a scene that names no object place: below the default pose
DEFAULT_OBJECT_PLACE.flags.writeable = False


@dataclass(frozen=True)
class SceneSpec:
    path: Path
    name: str
    mjcf: Path
    robot: Path
    palm_site: str
    home: np.ndarray
    velocity_limits: np.ndarray
    damping_weights: np.ndarray
    fingertips: tuple[FingertipSpec, ...]
    self_pairs: tuple[PairGroup, ...]
    environment: tuple[str, ...]
    environment_links: tuple[str, ...]
    object_place: np.ndarray
    """(x, y) in m where an object stands: the simulation's object, the robot's first reach target."""
    table_height: float
    """z in m of the table top the object stands on; no reach target lies below it."""


def default_scene_path() -> Path:
    """The built-in table scene, found in an installed package as in a checkout."""
    return scenes_dir() / "table.toml"


def _get(table: dict, key: str, kind: type | tuple[type, ...], where: str, file: Path):
    if key not in table:
        raise SceneError(f"{file}: {where} is missing the key '{key}'")
    value = table[key]
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise SceneError(f"{file}: {where}.{key} must be a {names}, got {type(value).__name__} {value!r}")
    return value


def _names(value: object, where: str, file: Path) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or not value:
        raise SceneError(f"{file}: {where} must be a non-empty list of names, got {value!r}")
    return tuple(value)


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _place(raw: dict, file: Path) -> tuple[np.ndarray, float]:
    """``object_place = [x, y]`` and ``table_height = z`` (m), both optional."""
    place = raw.get("object_place", DEFAULT_OBJECT_PLACE.tolist())
    if not isinstance(place, list) or len(place) != 2 or not all(_number(v) for v in place):
        raise SceneError(f"{file}: object_place must be [x, y], two finite numbers (m), got {place!r}")
    height = raw.get("table_height", 0.0)
    if not _number(height):
        raise SceneError(f"{file}: table_height must be a finite number (m), got {height!r}")
    where = np.array(place, dtype=float)
    where.flags.writeable = False
    return where, float(height)


def _read(file: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The file's table over the one it ``extends`` (keys replace the base's; [collision]
    merges key by key); mjcf and robot paths are resolved beside the file naming them."""
    if not file.is_file():
        raise SceneError(f"{file}: scene file not found" + (f" (extended by {seen[-1]})" if seen else ""))
    if file.resolve() in seen:
        raise SceneError(f"{file}: 'extends' forms a cycle")
    try:
        raw = tomllib.loads(file.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{file}: not valid TOML: {e}") from e
    for key in ("mjcf", "robot"):
        if key in raw:
            f = file.parent / _get(raw, key, str, "the scene", file)
            if not f.is_file():
                raise SceneError(f"{file}: '{key}' names {f}, which does not exist")
            raw[key] = f
    if "extends" not in raw:
        return raw
    base = _read(file.parent / _get(raw, "extends", str, "the scene", file), (*seen, file.resolve()))
    merged = {**base, **raw}
    if isinstance(base.get("collision"), dict) and isinstance(raw.get("collision"), dict):
        merged["collision"] = {**base["collision"], **raw["collision"]}
    return merged


def load_scene(path: str | Path | None = None) -> SceneSpec:
    """Read and check a scene TOML file (the built-in table scene by default).

    A scene may name another with ``extends = "table.toml"`` and change only what differs."""
    file = Path(path) if path is not None else default_scene_path()
    raw = _read(file)
    files = {}
    for key in ("mjcf", "robot"):
        files[key] = _get(raw, key, Path, "the scene", file)
    home = _get(raw, "home", list, "the scene", file)
    if not all(isinstance(v, (int, float)) for v in home):
        raise SceneError(f"{file}: home must be a list of joint angles (numbers), got {home!r}")
    vmax = _get(raw, "velocity_limits", list, "the scene", file)
    if len(vmax) != len(home) or not all(isinstance(v, (int, float)) and v > 0 for v in vmax):
        raise SceneError(f"{file}: velocity_limits must be {len(home)} positive numbers (rad/s), like home")
    weights = raw.get("damping_weights", [1.0] * len(home))
    if len(weights) != len(home) or not all(isinstance(v, (int, float)) and v > 0 for v in weights):
        raise SceneError(f"{file}: damping_weights must be {len(home)} positive numbers, like home")
    object_place, table_height = _place(raw, file)
    tips = []
    for k, tip in enumerate(_get(raw, "fingertips", list, "the scene", file)):
        where = f"fingertips[{k}]"
        if not isinstance(tip, dict):
            raise SceneError(f"{file}: {where} must be a table with name, geom, centre_site, reference_site")
        tips.append(FingertipSpec(*(_get(tip, key, str, where, file)
                                    for key in ("name", "geom", "centre_site", "reference_site"))))
    if len(tips) < 2:
        raise SceneError(f"{file}: fingertips must list at least two fingertips, got {len(tips)}")
    collision = _get(raw, "collision", dict, "the scene", file)
    groups = []
    for k, g in enumerate(_get(collision, "self", list, "[collision]", file)):
        if not isinstance(g, dict):
            raise SceneError(f"{file}: collision.self[{k}] must be a table {{ a = [...], b = [...] }}")
        groups.append(PairGroup(_names(g.get("a"), f"collision.self[{k}].a", file),
                                _names(g.get("b"), f"collision.self[{k}].b", file)))
    return SceneSpec(
        path=file,
        name=_get(raw, "name", str, "the scene", file),
        mjcf=files["mjcf"],
        robot=files["robot"],
        palm_site=_get(raw, "palm_site", str, "the scene", file),
        home=np.asarray(home, dtype=float),
        velocity_limits=np.asarray(vmax, dtype=float),
        damping_weights=np.asarray(weights, dtype=float),
        fingertips=tuple(tips),
        self_pairs=tuple(groups),
        environment=_names(collision.get("environment"), "collision.environment", file),
        environment_links=_names(collision.get("environment_links"), "collision.environment_links", file),
        object_place=object_place,
        table_height=table_height,
    )
