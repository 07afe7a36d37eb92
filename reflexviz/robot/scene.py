"""The typed scene description: which MJCF files, which fingertips, which collision pairs.

A scene is a TOML file beside its MJCF files. Sizes and poses live only in the MJCF;
the TOML names what the controller needs from it, so another robot is plugged in by
writing files, not code.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
import xml.etree.ElementTree as ET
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
    group: int | None = None
    """Its side of the hand, 0 or 1 (the thumb's against the fingers'); None: from the home pose."""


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
    approach_rpy_deg: np.ndarray | None = None
    """The palm's orientation at the end of a reach, roll-pitch-yaw in degrees about the world's
    x, y, z (None: the palm's orientation at home, Sec. IV-C's reach from the default pose)."""
    closing_direction: np.ndarray | None = None
    """The horizontal world direction the fingers close along at the reach (unit; None: derived
    from the home pose, :attr:`RobotModel.closing_direction`); the study's perception errors and
    its boxes' sides are laid out along it."""
    lift_height: float = 0.10
    """m the palm rises once the grasp is stable."""
    lift_speed: float = 0.05
    """m/s it rises at."""
    hash: str = ""
    """:func:`scene_hash` of the files as they were read (an episode log's ``scene_hash``)."""


def default_scene_path() -> Path:
    """The built-in table scene, found in an installed package as in a checkout."""
    return scenes_dir() / "table.toml"


def installed_scenes() -> dict[str, Path]:
    """The scenes installed with reflexviz, by name (a TOML file's stem: ``table``, ``rack``, …)."""
    return {f.stem: f for f in sorted(scenes_dir().glob("*.toml"))}


def find_scene(scene: str | Path) -> Path:
    """The scene file named by ``scene``: a path as given (relative: to the working folder), else
    an installed scene — by name (``rack``), or by the path relative to the installed scenes'
    folder (``rack.toml``, ``scenes/rack.toml`` as a checkout names it). A SceneError lists the
    installed ones when none is found."""
    given = Path(scene)
    if given.is_file():
        return given
    installed = scenes_dir()
    if not given.is_absolute():
        tries = [installed / given, installed / f"{given}.toml"]
        if len(given.parts) > 1 and given.parts[0] == installed.name:
            tries.append(installed.joinpath(*given.parts[1:]))
        for f in tries:
            if f.is_file():
                return f
    names = ", ".join(installed_scenes()) or "none"
    raise SceneError(f"{scene}: scene file not found, in the working folder or among the installed scenes ({names})")


def _included(xml: Path, seen: set[Path]) -> None:
    """``xml`` and every file its ``<include>`` elements pull in, recursively, into ``seen``."""
    xml = xml.resolve()
    if xml in seen or not xml.is_file():
        return
    seen.add(xml)
    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError:
        return  # an unreadable MJCF is hashed as it is; MuJoCo says what is wrong with it when it is loaded
    for inc in root.iter("include"):
        if inc.get("file"):
            _included(xml.parent / inc.get("file"), seen)


def scene_files(path: str | Path) -> list[Path]:
    """Every file a scene is read from: its TOML (and those it extends), the MJCF files and
    what they include, in a fixed order."""
    file = find_scene(path)
    tomls, raw = [], {}
    while True:  # the extends chain; _read checks it
        tomls.append(file.resolve())
        text = tomllib.loads(file.read_text())
        for key in ("mjcf", "robot"):
            if key in text and key not in raw:
                raw[key] = file.parent / text[key]
        if "extends" not in text:
            break
        file = file.parent / text["extends"]
    xml: set[Path] = set()
    for f in raw.values():
        _included(f, xml)
    return tomls + sorted(xml, key=lambda f: f.name)


def scene_hash(path: str | Path) -> str:
    """SHA-256 of the scene's files (:func:`scene_files`), names and contents: the same scene
    reads to the same hash on any machine it is installed on."""
    h = hashlib.sha256()
    for f in scene_files(path):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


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


def _vector(raw: dict, key: str, size: int, file: Path, unit: str) -> np.ndarray | None:
    if key not in raw:
        return None
    value = raw[key]
    if not isinstance(value, list) or len(value) != size or not all(_number(v) for v in value):
        raise SceneError(f"{file}: {key} must be {size} finite numbers ({unit}), got {value!r}")
    out = np.array(value, dtype=float)
    out.flags.writeable = False
    return out


def _positive(raw: dict, key: str, default: float, file: Path, unit: str, most: float) -> float:
    value = raw.get(key, default)
    if not _number(value) or not 0 < value <= most:
        raise SceneError(f"{file}: {key} must be a number in (0, {most:g}] {unit}, got {value!r}")
    return float(value)


def _world(raw: dict, file: Path) -> dict:
    """The optional keys that place the world and the motions in it (defaults: the built-in's)."""
    closing = _vector(raw, "closing_direction", 3, file, "a horizontal direction")
    if closing is not None:
        if abs(closing[2]) > 1e-9 or np.linalg.norm(closing) < 1e-9:
            raise SceneError(f"{file}: closing_direction must be horizontal and non-zero ([x, y, 0]), got {closing.tolist()}")
        closing = closing / np.linalg.norm(closing)
        closing.flags.writeable = False
    return {"approach_rpy_deg": _vector(raw, "approach_rpy_deg", 3, file, "degrees"), "closing_direction": closing,
            "lift_height": _positive(raw, "lift_height", 0.10, file, "m", 0.5),
            "lift_speed": _positive(raw, "lift_speed", 0.05, file, "m/s", 0.5)}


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

    ``path`` is a file or an installed scene's name (:func:`find_scene`). A scene may name
    another with ``extends = "table.toml"`` and change only what differs."""
    file = find_scene(path) if path is not None else default_scene_path()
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
        group = tip.get("group")
        if group is not None and (group not in (0, 1) or isinstance(group, bool)):
            raise SceneError(f"{file}: {where}.group must be 0 or 1 (the fingertip's side of the hand), got {group!r}")
        tips.append(FingertipSpec(*(_get(tip, key, str, where, file)
                                    for key in ("name", "geom", "centre_site", "reference_site")), group))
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
        **_world(raw, file),
        hash=scene_hash(file),
    )
