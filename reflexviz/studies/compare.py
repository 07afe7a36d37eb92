"""Vanilla, PGD and CFGD from one initial state: one episode log each, and their angle curves
½(φ₁+φ₂), sensed and true, in one PNG (Fig. 11-like)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from reflexviz.recording import Recording
from reflexviz.config import METHODS
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

METHOD_COLOURS = {"vanilla": (140, 140, 140), "pgd": (224, 138, 44), "cfgd": (43, 123, 186)}


def run_methods(cfg: EpisodeConfig, out: Path, sim: Simulation | None = None,
                methods: tuple[str, ...] = METHODS) -> dict[str, dict]:
    """One episode per method from ``cfg``'s initial state (object, pose, perturbation, seed)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = sim or Simulation.for_scene(cfg.scene)
    return {m: run_episode(replace(cfg, method=m, log=out / f"{m}.jsonl"), sim, trajectory=False).as_dict()  # type: ignore[arg-type]
            for m in methods}


def angle_curves_png(recordings: list[Recording], path: Path, threshold_deg: float = 10.0) -> Path:
    """The mean angle ½(φ₁+φ₂) over time of several runs in one plot, sensed (what the controller
    saw, solid) and true (the simulator's, dashed), lift marked on both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for r in recordings:
        colour = np.array(METHOD_COLOURS.get(r.method, (100, 100, 100))) / 255
        t = r.t - r.t[0]
        lift = next((i for i, p in enumerate(r.phase) if p == "lifting"), None)
        for mean, style, label in ((r.mean_angle_deg(), dict(ls="-", lw=0.7, alpha=0.5), "sensed"),
                                   (r.true_mean_angle_deg(), dict(ls=(0, (4, 1.5)), lw=1.8, zorder=3), "true")):
            if not np.isfinite(mean).any():
                continue  # no truth on hardware
            ax.plot(t, mean, color=colour, label=f"{r.method} {label}", **style)
            if lift is not None:
                ax.plot(t[lift], mean[lift], "o", color=colour, ms=7, mec="k", mfc="w" if label == "true" else colour,
                        zorder=4)
    ax.axhline(threshold_deg, color="green", ls="--", lw=1, label="stable threshold")
    ax.plot([], [], "o", color="w", mec="k", label="lift starts")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("½(φ₁+φ₂) (deg), both tips in contact")
    ax.set_title("Mean angle: SENSED (thin, solid) and TRUE (thick, dashed); lift: ● sensed, ○ true", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def compare(cfg: EpisodeConfig, out: Path, sim: Simulation | None = None) -> dict:
    """Run the three methods into ``out/{method}.jsonl`` and plot their curves to ``out/angles.png``."""
    results = run_methods(cfg, out, sim)
    recs = [Recording.load(Path(r["log"])) for r in results.values()]
    png = angle_curves_png(recs, Path(out) / "angles.png", cfg.controller.stable_threshold_deg)
    return {"results": results, "angles_png": str(png)}
