"""A recorded episode as arrays (index = control tick), read from its log or an lcm-logger recording."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reflexviz.backends.truth import ContactTruth
from reflexviz.control.controller import Phase
from reflexviz.log import LogError, read_log


def _array(ticks: list[dict], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """A per-tick field as floats (None → NaN); missing in older logs → NaN."""
    out = np.full((len(ticks), *shape), np.nan)
    for i, t in enumerate(ticks):
        v = t.get(key)
        if v is not None:
            out[i] = np.array(v, dtype=float).reshape(shape)  # JSON null inside reads as NaN
    return out


def _truth(ticks: list[dict], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """One field of the simulator's truth, (ticks, *shape); NaN where a tick has none (hardware, older logs)."""
    return _array([t.get("truth") or {} for t in ticks], key, shape)


def _tactile(ticks: list[dict], name: str) -> np.ndarray:
    """One named field of every tip's reading, (ticks, m, *its shape); None → NaN."""
    return np.array([[np.array(r[name], dtype=float) for r in t["tactile"]] for t in ticks], dtype=float)


@dataclass
class Recording:
    """One episode log as arrays (index = control tick)."""

    path: Path | None  # None: an episode's trajectory in memory (reflexviz.studies.episode.EpisodeResult)
    header: dict
    events: list[dict]
    t: np.ndarray
    q: np.ndarray
    phase: list[str]
    contacts: np.ndarray
    normals: np.ndarray
    angles: np.ndarray
    theta: np.ndarray
    linear: np.ndarray
    qdot_cmd: np.ndarray
    object_position: np.ndarray
    object_quat: np.ndarray
    probability: np.ndarray
    force: np.ndarray
    stamp: np.ndarray  # (ticks, m): each reading's time
    point_tip: np.ndarray  # (ticks, m, 3): each reading's contact point in its tip's frame
    true_contacts: np.ndarray  # (ticks, m, 3): the simulator's, NaN where none
    true_normals: np.ndarray
    true_angles: np.ndarray  # (ticks, m)
    estimated_angles: np.ndarray  # (ticks, m): φ̂ᵢ the stability decision judged, NaN without its window (and in older logs)
    qp_status: list[str]  # the QP's status per tick ("" where a log has none: LCM recordings)
    qp_iterations: np.ndarray  # (ticks,) OSQP's iterations, NaN in older logs

    @staticmethod
    def load(path: Path, scene: str | Path | None = None) -> "Recording":
        """Read an episode log, or a session recorded with ``lcm-logger`` (LogError names the file
        and what is wrong; a cut-off last line is dropped), against ``scene`` when given (a path
        or an installed scene's name) rather than the one the log names."""
        from reflexviz.backends.lcm_log import is_lcm_log, read_lcm_log  # the robot model, only for LCM logs

        path = Path(path)
        return Recording.from_records(path, *(read_lcm_log(path, scene) if is_lcm_log(path) else read_log(path, scene)))

    @staticmethod
    def from_records(path: Path | None, header: dict, ticks: list[dict] | tuple[dict, ...],
                     events: list[dict] | tuple[dict, ...]) -> "Recording":
        """The records of a log (as :func:`reflexviz.log.read_log` returns them) as arrays; ``path``:
        the file they came from (None: an episode's own, in memory)."""
        events = list(events)
        try:
            n = len(ticks[0]["q"])
            m = len(ticks[0]["tactile"])
            rec = Recording(
                path=path, header=header, events=events,
                t=np.array([t["t"] for t in ticks], dtype=float),
                q=_array(ticks, "q", (n,)), phase=[t["phase"] for t in ticks],
                contacts=_array(ticks, "contacts", (m, 3)), normals=_array(ticks, "normals", (m, 3)),
                angles=_array(ticks, "angles", (m,)), theta=_array(ticks, "theta", (m,)),
                linear=_array(ticks, "linear", (m, 3)), qdot_cmd=_array(ticks, "qdot_cmd", (n,)),
                object_position=_array(ticks, "object", (3,)), object_quat=_array(ticks, "object_quat", (4,)),
                probability=_tactile(ticks, "probability"), force=_tactile(ticks, "force"),
                stamp=_tactile(ticks, "stamp"), point_tip=_tactile(ticks, "point_tip"),
                true_contacts=_truth(ticks, "contacts", (m, 3)), true_normals=_truth(ticks, "normals", (m, 3)),
                true_angles=_truth(ticks, "angles", (m,)), estimated_angles=_array(ticks, "estimated_angles", (m,)),
                qp_status=[str(t.get("qp", "")) for t in ticks], qp_iterations=_array(ticks, "qp_iterations", ()),
            )
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise LogError(f"{path}: a tick record is malformed ({type(e).__name__}: {e})") from None
        for p in rec.phase:
            if p not in {ph.value for ph in Phase}:
                raise LogError(f"{path}: unknown mode {p!r} in a tick record")
        if not np.all(np.isfinite(rec.q)):
            raise LogError(f"{path}: a tick record has a non-finite joint position")
        return rec

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def index_at(self, t: float) -> int:
        """The last tick at or before time ``t`` (seconds from the first tick)."""
        return int(np.clip(np.searchsorted(self.t - self.t[0], t, side="right") - 1, 0, len(self.t) - 1))

    @property
    def method(self) -> str:
        return str(self.header["config"]["method"])

    @property
    def param_marks(self) -> list[tuple[float, dict]]:
        """Parameter changes during the episode: (time from the first tick, the new params)."""
        return [(float(e["t"]) - float(self.t[0]), e["params"]) for e in self.events if "params" in e and "t" in e]

    def mean_angle_deg(self) -> np.ndarray:
        """The sensed ½(φ₁+φ₂) per tick (as the controller saw it)."""
        return np.degrees(np.mean(self.angles, axis=1))

    def true_mean_angle_deg(self) -> np.ndarray:
        """The true ½(φ₁+φ₂) per tick (the simulator's contacts; NaN on hardware)."""
        return np.degrees(np.mean(self.true_angles, axis=1))

    @property
    def has_truth(self) -> bool:
        return bool(np.isfinite(self.true_contacts).any())

    def truth_at(self, i: int) -> ContactTruth | None:
        """Tick ``i``'s true contacts (None for a log without truth: hardware, older logs)."""
        if not self.has_truth:
            return None
        return ContactTruth(self.true_contacts[i], self.true_normals[i], self.true_angles[i],
                            np.full(self.true_angles.shape[1], np.nan))
