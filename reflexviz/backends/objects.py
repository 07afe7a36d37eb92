"""Objects to grasp, from short specs such as ``box:0.06x0.08x0.12``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the CLI's help reads the specs here: no numpy for that
    import numpy as np

FORMS = {
    "box": ("full sizes x, y, z", 3),
    "cylinder": ("radius x height", 2),
    "ellipsoid": ("semi-axes a x b x c", 3),
    "sphere": ("radius", 1),
    "capsule": ("radius x cylinder length", 2),
}
SPEC_HELP = (
    "box:XxYxZ (full sizes), cylinder:RxH, ellipsoid:AxBxC (semi-axes), sphere:R, capsule:RxL, "
    "mesh:FILE[:SCALE] (any format trimesh reads); metres"
)


@dataclass(frozen=True)
class ObjectSpec:
    kind: str
    size: tuple[float, ...]
    mesh: Path | None = None
    mass: float = 0.15
    friction: float = 1.0

    @property
    def spec(self) -> str:
        """The short spec this object parses from."""
        if self.kind == "mesh":
            return f"mesh:{self.mesh}:{self.size[3]:g}"
        return f"{self.kind}:" + "x".join(f"{v:g}" for v in self.size)

    def half_height(self) -> float:
        """Half its extent along z when upright (for placing it on the table)."""
        if self.kind == "box":
            return self.size[2] / 2
        if self.kind == "cylinder":
            return self.size[1] / 2
        if self.kind == "ellipsoid":
            return self.size[2]
        if self.kind == "sphere":
            return self.size[0]
        if self.kind == "capsule":
            return self.size[1] / 2 + self.size[0]
        return float(self.size[2] / 2)

    def mujoco_size(self) -> list[float]:
        if self.kind == "box":
            return [s / 2 for s in self.size]
        if self.kind in ("cylinder", "capsule"):
            return [self.size[0], self.size[1] / 2]
        return list(self.size)

SHAPES = ("box", "cylinder", "ellipsoid")
DEFAULT_OBJECT = "box:0.05x0.07x0.10"  # the study's first box: the app's, the episode's and the sim-server's object
SIZES: dict[str, tuple[str, ...]] = {
    # The simulation study's objects (Sec. IV-C, Fig. 9). Full sizes; y is the closing
    # direction of the hand at the reach pose (the study turns y onto the scene's closing_direction).
    "box": ("box:0.05x0.04x0.10", "box:0.06x0.045x0.10", "box:0.07x0.05x0.10",
            "box:0.07x0.055x0.11", "box:0.08x0.06x0.12"),
    # Radius x height.
    "cylinder": ("cylinder:0.02x0.10", "cylinder:0.025x0.10", "cylinder:0.03x0.12",
                 "cylinder:0.035x0.12", "cylinder:0.04x0.12"),
    # Semi-axes; resting on the shortest (vertical) one so that it stands still.
    "ellipsoid": ("ellipsoid:0.03x0.035x0.025", "ellipsoid:0.03x0.04x0.03", "ellipsoid:0.035x0.04x0.03",
                  "ellipsoid:0.035x0.045x0.032", "ellipsoid:0.04x0.045x0.035"),
}


def random_object(rng: np.random.Generator) -> "ObjectSpec":
    """One of the study's objects, at random."""
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    return parse_object(SIZES[shape][int(rng.integers(len(SIZES[shape])))])


def parse_object(text: str, mass: float = 0.15, friction: float = 1.0) -> ObjectSpec:
    """Parse an object spec; a malformed one raises ValueError that shows the accepted forms."""
    kind, _, rest = text.partition(":")
    if kind == "mesh":
        path_text, _, scale_text = rest.partition(":")
        path = Path(path_text)
        if not path.is_file():
            raise ValueError(f"mesh file {path} not found")
        import trimesh

        try:
            mesh = trimesh.load(path, force="mesh")
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ValueError(f"{path}: trimesh could not read this mesh: {e}") from e
        scale = float(scale_text) if scale_text else 1.0
        extents = tuple(float(v) * scale for v in mesh.extents)
        return ObjectSpec("mesh", extents + (scale,), path, mass, friction)
    if kind not in FORMS:
        raise ValueError(f"unknown object {text!r}; expected {SPEC_HELP}")
    try:
        size = tuple(float(v) for v in rest.split("x"))
    except ValueError:
        raise ValueError(f"object {text!r}: sizes must be numbers; {kind} takes {FORMS[kind][0]}") from None
    if len(size) != FORMS[kind][1] or not all(map(math.isfinite, size)) or min(size) <= 0 or max(size) > 1.0:
        raise ValueError(f"object {text!r}: {kind} takes {FORMS[kind][0]}, positive, at most 1 m")
    if not (0 < mass < 20 and 0 < friction < 5):
        raise ValueError(f"object mass {mass} kg and friction {friction} must be positive and plausible")
    return ObjectSpec(kind, size, None, mass, friction)
