"""The files the page may touch on the server: anyone at the page types the paths, so it writes
only inside the session's output folder, and reads only there, in the scenes and at the paths
given on the command line (symbolic links and ``..`` resolved before the check)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from reflexviz._data import scenes_dir


def _resolved(text: str | Path) -> Path:
    return Path(text).resolve()  # relative to the server's working folder, as the fields show them


@dataclass(frozen=True)
class PageFiles:
    out: Path
    """The session's output folder (presets, uploads, exports, the episode logs)."""
    read: tuple[Path, ...] = ()
    """Files and folders given on the command line (a log, its ghosts, a preset, a scene, a mesh)."""

    def readable_roots(self) -> tuple[Path, ...]:
        return (self.out, scenes_dir(), *self.read)

    def writable(self, text: str | Path) -> Path:
        """``text`` as a path the page may write, or ValueError."""
        path, out = _resolved(text), _resolved(self.out)
        if not path.is_relative_to(out):
            raise ValueError(f"the page writes only inside {self.out}/: not {text}")
        return path

    def readable(self, text: str | Path) -> Path:
        """``text`` as a path the page may read, or ValueError."""
        path = _resolved(text)
        for root in map(_resolved, self.readable_roots()):
            if path == root or path.is_relative_to(root):
                return path
        roots = ", ".join(str(r) for r in self.readable_roots())
        raise ValueError(f"the page reads only inside {roots}: not {text}")

    def object_spec(self, spec: str) -> str:
        """An object spec typed in the page: a ``mesh:FILE`` must be readable."""
        kind, _, rest = spec.partition(":")
        if kind == "mesh":
            self.readable(rest.partition(":")[0])
        return spec
