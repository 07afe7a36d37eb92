"""The view side of compare: the chosen method's replay with the other two as ghosts beside it."""

from __future__ import annotations

from pathlib import Path

from reflexviz.app.export import export_replay
from reflexviz.recording import Recording
from reflexviz.studies import compare as headless
from reflexviz.studies.episode import EpisodeConfig, Simulation


def compare(cfg: EpisodeConfig, out: Path, sim: Simulation | None = None) -> dict:
    """Run the three methods (logs, angles.png), then export the replay of ``cfg.method`` with the others as ghosts."""
    result = headless.compare(cfg, out, sim)
    recs = {m: Recording.load(Path(r["log"])) for m, r in result["results"].items()}
    main = recs[cfg.method]
    ghosts = tuple(r for m, r in recs.items() if m != cfg.method)
    replay = export_replay(main, out, ghosts, title=f"{cfg.object}: {cfg.method} with {', '.join(g.method for g in ghosts)} as ghosts")
    return {**result, "replay": str(replay)}
