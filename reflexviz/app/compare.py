"""Vanilla, PGD and CFGD from one initial state: three episode logs, an exported replay with the
other two as ghosts beside the chosen one, and their angle curves in one PNG."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from reflexviz.app.export import angle_curves_png, export_replay
from reflexviz.app.replay import Recording
from reflexviz.config import METHODS
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode


def run_methods(cfg: EpisodeConfig, out: Path, sim: Simulation | None = None,
                methods: tuple[str, ...] = METHODS) -> dict[str, dict]:
    """One episode per method from ``cfg``'s initial state (object, pose, perturbation, seed)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = sim or Simulation.for_scene(cfg.scene)
    return {m: run_episode(replace(cfg, method=m, log=out / f"{m}.jsonl"), sim) for m in methods}  # type: ignore[arg-type]


def compare(cfg: EpisodeConfig, out: Path, sim: Simulation | None = None) -> dict:
    """Run the three methods, export the replay of ``cfg.method`` with the others as ghosts, plot the curves."""
    results = run_methods(cfg, out, sim)
    recs = {m: Recording.load(Path(r["log"])) for m, r in results.items()}
    main = recs[cfg.method]
    ghosts = tuple(r for m, r in recs.items() if m != cfg.method)
    replay = export_replay(main, out, ghosts, title=f"{cfg.object}: {cfg.method} with {', '.join(g.method for g in ghosts)} as ghosts")
    png = angle_curves_png(list(recs.values()), out / "angles.png", cfg.controller.stable_threshold_deg)
    return {"results": results, "replay": str(replay), "angles_png": str(png)}
