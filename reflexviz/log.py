"""Episode logs: one JSON header line, then one JSON line per control tick.

Line-delimited so that a log cut off by a crash is readable up to its last complete
tick; floats are written with repr, so a replay sees bit-identical values.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

import numpy as np

FORMAT = "reflexviz-episode/1"


def tick_record(obs, command, info, object_position: np.ndarray,
                object_quat: np.ndarray) -> dict:
    """One line of the episode log: what the controller saw, decided and commanded, and where
    the object was (for replay; the controller never sees it)."""
    return {"t": obs.stamp, "q": obs.q, "qdot_cmd": command.qdot, "phase": info.phase.value,
            "tactile": [[r.stamp, r.probability, *r.point_tip, r.force] for r in obs.tactile],
            "contacts": info.contacts, "normals": info.normals, "angles": info.angles,
            "theta": info.sensing_angles, "linear": info.linear, "qp": info.qp_status,
            "object": object_position, "object_quat": object_quat}


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return [_plain(v) for v in x.tolist()] if x.ndim else _plain(x.item())
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None  # JSON has no NaN: None reads back as NaN
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


class EpisodeLog:
    """Writes a log as the episode runs (flushed every line)."""

    def __init__(self, path: Path, header: dict):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = self.path.open("w")
        self._write({"format": FORMAT, **header})
        self.ticks = 0

    def _write(self, record: dict) -> None:
        self._f.write(json.dumps(_plain(record), allow_nan=False) + "\n")
        self._f.flush()

    def tick(self, record: dict) -> None:
        self._write({"type": "tick", **record})
        self.ticks += 1

    def event(self, record: dict) -> None:
        self._write({"type": "event", **record})

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


class LogError(ValueError):
    pass


def read_log(path: Path) -> tuple[dict, list[dict], list[dict]]:
    """Header, ticks and events; a truncated last line is dropped, anything else malformed is an error."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise LogError(f"{path}: cannot read episode log: {e}") from e
    if not lines:
        raise LogError(f"{path}: empty file, not an episode log")
    records = []
    for k, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            if k == len(lines) - 1:
                break  # the tick being written when the writer stopped
            raise LogError(f"{path}: line {k + 1} is not valid JSON: {e}") from e
    header = records[0] if records else {}
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise LogError(f"{path}: not a reflexviz episode log (first line must have format {FORMAT!r})")
    ticks = [r for r in records[1:] if r.get("type") == "tick"]
    events = [r for r in records[1:] if r.get("type") == "event"]
    return header, ticks, events

