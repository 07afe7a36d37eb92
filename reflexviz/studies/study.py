"""The paper's simulation study (Sec. IV-C, Fig. 9): box, cylinder and ellipsoid, five
sizes each, the paper's perception errors, vanilla / PGD / CFGD, N trials per cell.

Trials are plain data (:class:`Trial`) run by a module-level function, so any engine
(:mod:`reflexviz.studies.engines`: local processes, Dask, Ray) can take them. Each trial's
perturbation depends only on (seed, shape, size, trial index), so the three methods meet the
same initial states and a study is reproducible on any engine and any number of workers.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from reflexviz.backends.objects import SHAPES, SIZES
from reflexviz.config import METHODS, ControllerParams, EpisodeParams, SensorParams
from reflexviz.robot import RobotModel, load_scene
from reflexviz.studies.curves import failures
from reflexviz.studies.engines import Engine, Failure, LocalPool, run_all
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode


@dataclass(frozen=True)
class Trial:
    shape: str
    size_index: int
    trial: int
    method: str
    object: str
    offset: tuple[float, float, float]
    yaw_deg: float
    seed: int
    scene: str | None = None
    """Scene TOML (None: the built-in table scene; e.g. the rack scene)."""
    log_dir: str | None = None
    """Write the episode log here (replayable with ``reflexviz replay``)."""
    controller: ControllerParams = field(default_factory=ControllerParams)
    """The study's controller parameters, with this trial's method."""
    sensor: SensorParams = field(default_factory=SensorParams)
    episode: EpisodeParams = field(default_factory=EpisodeParams)
    """The object's mass and friction (the perception error is already in offset and yaw)."""


ROW = tuple(f.name for f in fields(Trial) if f.name not in ("controller", "sensor", "episode"))
"""A trial's columns in the results (the parameters, one set per study, are in its config)."""


def perturbation(shape: str, spec: str, rng: np.random.Generator, episode: EpisodeParams = EpisodeParams(),
                 closing: np.ndarray = np.array([0.0, 1.0, 0.0])) -> tuple[tuple[float, float, float], float]:
    """The paper's perception errors, times ``episode.perception_scale``, laid out along the
    scene's ``closing`` direction (horizontal, unit; the built-in hand closes along world y): yaw
    about the vertical for boxes, a horizontal offset across the closing direction for cylinders,
    a vertical offset for ellipsoids; every object also turns by ``episode.yaw_deg`` (of the same
    sign). A box's and an ellipsoid's y sides (the study's sizes name y the closing direction)
    are first turned onto the closing direction."""
    sign = 1.0 if rng.random() < 0.5 else -1.0
    size = [float(v) for v in spec.partition(":")[2].split("x")]
    scale, yaw = episode.perception_scale, (sign * episode.yaw_deg if episode.yaw_deg else 0.0)
    facing = math.degrees(math.atan2(closing[1], closing[0])) - 90.0  # turns y onto the closing direction
    if shape == "box":
        return (0.0, 0.0, 0.0), facing + (scale * (sign * rng.uniform(15.0, 35.0)) + yaw)
    if shape == "cylinder":
        across = scale * (sign * rng.uniform(0.4, 0.7) * size[0])
        return (across * closing[1] + 0.0, -across * closing[0] + 0.0, 0.0), yaw  # closing × z
    if shape == "ellipsoid":
        # Upward only: the reach keeps the fingertips 3 cm above the table, which would
        # swallow a downward error on objects this small.
        return (0.0, 0.0, scale * (rng.uniform(0.35, 0.6) * size[2])), facing + yaw
    raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}")


def trials(n: int, seed: int = 0, shapes: Iterable[str] = SHAPES, methods: Iterable[str] = METHODS,
           scene: str | None = None, log_dir: str | None = None,
           controller: ControllerParams = ControllerParams(), sensor: SensorParams = SensorParams(),
           episode: EpisodeParams = EpisodeParams(), sizes: Iterable[int] | None = None) -> list[Trial]:
    """Every (shape, size, trial, method), the perturbation shared by the methods of a trial; each
    trial runs with ``controller`` (its method set to the trial's), ``sensor`` and ``episode``.
    ``sizes``: the size indices to run (default: all five)."""
    if n < 1:
        raise ValueError(f"trials per cell must be at least 1, got {n}")
    sizes = sorted(set(range(5) if sizes is None else sizes))
    if not sizes or not all(0 <= s < 5 for s in sizes):
        raise ValueError(f"sizes are indices 0 to 4, got {sizes}")
    closing = RobotModel(load_scene(scene)).closing_direction
    out = []
    for shape in shapes:
        if shape not in SIZES:
            raise ValueError(f"unknown shape {shape!r}; expected one of {SHAPES}")
        for s in sizes:
            spec = SIZES[shape][s]
            for k in range(n):
                key = zlib.crc32(f"{shape}/{s}/{k}".encode())
                rng = np.random.default_rng([seed, key])
                offset, yaw = perturbation(shape, spec, rng, episode, closing)
                episode_seed = int(rng.integers(2**31))
                out += [Trial(shape, s, k, m, spec, offset, yaw, episode_seed, scene, log_dir,
                              replace(controller, method=m), sensor, episode) for m in methods]
    return out


RESULTS = ("outcome", "stable", "time_to_stable_s", "adjust_time_s", "mean_angle_at_lift_deg",
           "estimated_angle_at_lift_deg", "mean_angle_last_deg",
           "true_angle_at_lift_deg", "true_angle_hold_deg", "true_angle_last_deg", "mode_switches", "max_theta_deg",
           "object_shift_m", "lifted", "held", "object_rise_m", "steps", "sim_time_s", "wall_time_s")
"""An episode's results kept in a study's record (see :func:`reflexviz.studies.episode.run_episode`)."""

_SIMS: dict[str | None, Simulation] = {}  # one model per scene in each worker process, shared by its threads


def run_trial(trial: Trial) -> dict:
    """One episode (the scene's model is built once per worker process)."""
    if trial.scene not in _SIMS:
        _SIMS.setdefault(trial.scene, Simulation.for_scene(Path(trial.scene) if trial.scene else None))
    log = None
    if trial.log_dir is not None:
        log = Path(trial.log_dir) / f"{trial.shape}-{trial.size_index}-{trial.trial:03d}-{trial.method}.jsonl"
    cfg = EpisodeConfig(object=trial.object, method=trial.method, offset=trial.offset,  # type: ignore[arg-type]
                        yaw_deg=trial.yaw_deg, seed=trial.seed, controller=trial.controller, sensor=trial.sensor,
                        log=log, scene=Path(trial.scene) if trial.scene else None,
                        mass=trial.episode.mass, friction=trial.episode.friction)
    result = run_episode(cfg, _SIMS[trial.scene], trajectory=False)
    row = {k: getattr(trial, k) for k in ROW}
    # The loop's timers are a bench figure (wall time, not the trial's): a record is its trial's.
    return {**row, **{k: v for k, v in result.as_dict().items() if k not in row and k != "tick_times_s"}}


def failed_row(trial: Trial, failure: Failure) -> dict:
    """The row of a trial that could not run (its worker died twice, say): no outcome but ``error``."""
    return {**{k: getattr(trial, k) for k in ROW}, "outcome": "error", "error": failure.reason,
            "stable": False, "lifted": False, "held": False, "log": None}


def progress_bar(total: int, done: int = 0, stream=sys.stderr) -> Callable[[int], None]:
    """tqdm's bar of trials done out of ``total`` (a notebook's widget in a notebook), with the
    rate and time to go, fed by the driver as each trial comes back (from local workers or a
    cluster alike); ``done`` trials were done before (a resumed run: the rate counts this run's
    only). Redrawn in place on a terminal; into a file or a pipe, at most every 10 %."""
    from tqdm.auto import tqdm

    tty = hasattr(stream, "isatty") and stream.isatty()
    bar = tqdm(total=total, initial=done, file=stream, unit="trial", smoothing=0, dynamic_ncols=tty,
               mininterval=0.1 if tty else 0.0, miniters=None if tty else max(1, total // 10), ascii=not tty)
    if done >= total:
        bar.close()

    def show(n: int) -> None:
        bar.update(n - bar.n)
        if n >= total:
            bar.close()

    return show


def run_study(todo: list[Trial], engine: Engine | None = None, workers: int | None = None,
              progress: Callable[[int], None] | None = None) -> list[dict]:
    """Run the trials on ``engine`` (default: local worker processes, one per core), results in
    the order of ``todo``; a trial that fails twice gets a :func:`failed_row`."""
    own = engine is None
    engine = engine or LocalPool(workers)
    try:
        results: list[dict] = [{}] * len(todo)
        for done, (i, r, _) in enumerate(run_all(engine, run_trial, todo), 1):
            results[i] = failed_row(todo[i], r) if isinstance(r, Failure) else r
            if progress:
                progress(done)
        return results
    finally:
        if own:
            engine.close()


def _median(values: list) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def summarise(results: list[dict], threshold_deg: float = 10.0) -> list[dict]:
    """Per (shape, size, method) cell: stable rate, lift-and-hold rate, times, angles at lift
    (sensed: what the controller decided on; true: the simulator's), chatter. Trials that could
    not run (``error``) are counted apart and left out of the rates."""
    cells: dict[tuple, list[dict]] = {}
    for r in results:
        cells.setdefault((r["shape"], r["size_index"], r["method"]), []).append(r)
    rows = []
    for (shape, size, method), every in cells.items():
        rs = [r for r in every if "error" not in r]
        sensed = [r["mean_angle_at_lift_deg"] for r in rs if r["mean_angle_at_lift_deg"] is not None]
        true = [r["true_angle_at_lift_deg"] for r in rs if r["true_angle_at_lift_deg"] is not None]
        stable = [r for r in rs if r["stable"]]

        def rate(k: int) -> float | None:
            return k / len(rs) if rs else None

        rows.append({
            "shape": shape, "size_index": size, "object": every[0]["object"], "method": method, "trials": len(rs),
            "errors": len(every) - len(rs),
            "stable_rate": rate(len(stable)),
            "below_threshold_rate": rate(sum(a < threshold_deg for a in sensed)),
            "true_below_threshold_rate": rate(sum(a < threshold_deg for a in true)),
            "lift_hold_rate": rate(sum(r["held"] for r in rs)),
            "median_time_to_stable_s": _median([r["time_to_stable_s"] for r in stable]),
            "median_adjust_time_s": _median([r["adjust_time_s"] for r in stable]),
            "median_angle_at_lift_deg": _median(sensed),
            "median_true_angle_at_lift_deg": _median(true),
            "median_true_angle_hold_deg": _median([r["true_angle_hold_deg"] for r in rs]),
            "median_true_angle_unlifted_deg": _median([r["true_angle_last_deg"] for r in rs
                                                       if r["mean_angle_at_lift_deg"] is None]),
            "median_mode_switches": _median([r["mode_switches"] for r in rs]),
            "median_object_shift_m": _median([r["object_shift_m"] for r in rs]),
            "failures": failures(rs),
        })
    return rows


def by_shape(results: list[dict], threshold_deg: float = 10.0) -> list[dict]:
    """The same figures pooled over the five sizes (one row per shape and method)."""
    pooled = [{**r, "size_index": -1, "object": r["shape"]} for r in results]
    return summarise(pooled, threshold_deg)


def format_table(rows: list[dict]) -> str:
    """Angles (medians): sensed at lift, true at lift, true over the hold, and the true angle at the
    end of the runs that never lifted."""
    def num(v: float | None, fmt: str, unit: str) -> str:
        return "-" if v is None else format(v, fmt) + unit

    head = (f"{'object':32s} {'method':8s} {'n':>3s} {'stable':>7s} {'held':>6s} {'t_stable':>9s} {'t_adjust':>9s} "
            f"{'switches':>8s} {'sensed':>7s} {'true':>7s} {'true<thr':>8s} {'hold':>7s} {'unlifted':>8s}  not lifted")
    lines = [head, "-" * len(head)]

    def pct(rate: float | None, width: int) -> str:
        return f"{'-':>{width}s}" if rate is None else f"{100 * rate:{width - 1}.0f}%"

    for r in rows:
        errors = f"  ({r['errors']} could not run)" if r["errors"] else ""
        lines.append(
            f"{r['object']:32s} {r['method']:8s} {r['trials']:3d} {pct(r['stable_rate'], 7)} "
            f"{pct(r['lift_hold_rate'], 6)} {num(r['median_time_to_stable_s'], '.2f', ' s'):>9s} "
            f"{num(r['median_adjust_time_s'], '.2f', ' s'):>9s} {num(r['median_mode_switches'], '.0f', ''):>8s} "
            f"{num(r['median_angle_at_lift_deg'], '.1f', '°'):>7s} {num(r['median_true_angle_at_lift_deg'], '.1f', '°'):>7s} "
            f"{pct(r['true_below_threshold_rate'], 8)} {num(r['median_true_angle_hold_deg'], '.1f', '°'):>7s} "
            f"{num(r['median_true_angle_unlifted_deg'], '.1f', '°'):>8s}  {r['failures']}{errors}".rstrip())
    return "\n".join(lines)


def write_results(out: Path, config: dict, results: list[dict], threshold_deg: float = 10.0) -> dict[str, Path]:
    """results.json (config, every trial, summaries), results.csv (one row per trial), fig9.png."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "results.json", "csv": out / "results.csv", "figure": out / "fig9.png"}
    paths["json"].write_text(json.dumps({"config": config, "trials": results,
                                         "cells": summarise(results, threshold_deg),
                                         "shapes": by_shape(results, threshold_deg)}, indent=1))
    with paths["csv"].open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(dict.fromkeys(k for r in results for k in r)))
        writer.writeheader()
        for r in results:
            writer.writerow({k: (";".join(map(str, v)) if isinstance(v, (tuple, list)) else v) for k, v in r.items()})
    angle_figure(paths["figure"], results, threshold_deg, sensor_label(config["sensor"]) if "sensor" in config else "")
    return paths


def sensor_label(sensor: dict) -> str:
    """The emulated sensor a study ran with, in a few words (for its figure)."""
    if SensorParams(**sensor) == SensorParams.ideal():
        return "ideal sensor"
    return (f"sensor: noise {1000 * sensor['noise_m']:g} mm, force floor {sensor['min_force']:g} N, "
            f"latency {sensor['latency_ms']:g} ms, dropout {sensor['dropout']:g}, cap {'on' if sensor['cap_enabled'] else 'off'}")


COLOURS = {"vanilla": "#8c8c8c", "pgd": "#e08a2c", "cfgd": "#2b7bba"}


def _violin(ax, values: list[float], x: float, colour: str, hollow: bool) -> None:
    if len(values) < 2:
        return
    parts = ax.violinplot([values], positions=[x], widths=0.34, showmedians=True)
    for body in parts["bodies"]:
        body.set_facecolor("none" if hollow else colour)
        body.set_edgecolor(colour)
        body.set_linestyle("--" if hollow else "-")
        body.set_alpha(0.9 if hollow else 0.6)
    for key in ("cbars", "cmins", "cmaxes", "cmedians"):
        parts[key].set_color(colour)


def _strip(ax, values: list[float], x: float, colour: str, rng: np.random.Generator) -> None:
    """Every trial as a dot, the median as a bar."""
    if not values:
        ax.text(x, 0.5, "n/a", transform=ax.get_xaxis_transform(), ha="center", fontsize=8, color="#777")
        return
    ax.scatter(x + rng.uniform(-0.12, 0.12, len(values)), values, s=7, color=colour, alpha=0.7, zorder=3)
    ax.plot([x - 0.25, x + 0.25], [np.median(values)] * 2, color="k", lw=1.5, zorder=4)


def angle_figure(path: Path, results: list[dict], threshold_deg: float = 10.0, sensor_label: str = "") -> Path:
    """Fig. 9 per shape and method: the mean angle ½(φ₁+φ₂) at lift, true (the simulator's,
    filled) beside sensed (what the controller decided on, dashed outline); runs that never
    lifted at their last angle (×); then the adjustment time and the closing ⇄ adjusting switches."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = [r for r in results if "error" not in r]
    shapes = [s for s in SHAPES if any(r["shape"] == s for r in results)]
    methods = [m for m in METHODS if any(r["method"] == m for r in results)]
    fig, axes = plt.subplots(3, len(shapes), figsize=(4.2 * len(shapes), 9.0), sharey="row", squeeze=False,
                             gridspec_kw={"height_ratios": [1.6, 1, 1]})
    for col, shape in enumerate(shapes):
        rng = np.random.default_rng(0)
        ax_angle, ax_time, ax_switch = axes[0][col], axes[1][col], axes[2][col]
        for i, m in enumerate(methods, 1):
            cell = [r for r in results if r["shape"] == shape and r["method"] == m]
            colour = COLOURS[m]
            true = [r["true_angle_at_lift_deg"] for r in cell if r["true_angle_at_lift_deg"] is not None]
            sensed = [r["mean_angle_at_lift_deg"] for r in cell if r["mean_angle_at_lift_deg"] is not None]
            # Trials that never lifted: their last angle (true and sensed), as ×.
            stuck = [r for r in cell if r["mean_angle_at_lift_deg"] is None]
            stuck_true = [r["true_angle_last_deg"] for r in stuck if r["true_angle_last_deg"] is not None]
            stuck_sensed = [r["mean_angle_last_deg"] for r in stuck if r["mean_angle_last_deg"] is not None]
            _violin(ax_angle, true + stuck_true, i - 0.19, colour, hollow=False)
            _violin(ax_angle, sensed + stuck_sensed, i + 0.19, colour, hollow=True)
            for x, label in ((i - 0.19, "true"), (i + 0.19, "sensed")):
                ax_angle.text(x, 0.98, label, transform=ax_angle.get_xaxis_transform(), ha="center", va="top",
                              fontsize=7, color=colour)
            for x, lifted, unlifted in ((i - 0.19, true, stuck_true), (i + 0.19, sensed, stuck_sensed)):
                ax_angle.scatter(x + rng.uniform(-0.05, 0.05, len(lifted)), lifted, s=5, color="k", alpha=0.5, zorder=3)
                ax_angle.scatter(x + rng.uniform(-0.05, 0.05, len(unlifted)), unlifted, s=12, marker="x",
                                 color="#a33", alpha=0.7, zorder=3)
            held = sum(r["held"] for r in cell)
            ax_angle.text(i, -0.02, f"{held}/{len(cell)} held", transform=ax_angle.get_xaxis_transform(),
                          ha="center", va="top", fontsize=8)
            _strip(ax_time, [r["adjust_time_s"] for r in cell if r["stable"] and r["adjust_time_s"] is not None],
                   i, colour, rng)
            _strip(ax_switch, [r["mode_switches"] for r in cell], i, colour, rng)
        ax_angle.axhline(threshold_deg, color="green", ls="--", lw=1)
        ax_angle.set_title(shape)
        for ax in (ax_angle, ax_time, ax_switch):
            ax.set_xticks(range(1, len(methods) + 1), methods)
            ax.set_xlim(0.4, len(methods) + 0.6)
        ax_angle.tick_params(axis="x", pad=14)
    axes[0][0].set_ylabel("½(φ₁+φ₂) at lift (deg)\nTRUE filled · SENSED dashed")
    axes[1][0].set_ylabel("adjust time (s)\nfirst sensed contact → stable")
    axes[2][0].set_ylabel("closing ⇄ adjusting switches\nbefore lift (sensed contact)")
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig.legend(handles=[Patch(facecolor="#999", edgecolor="#999", label="true (simulator)"),
                        Patch(facecolor="none", edgecolor="#555", ls="--", label="sensed (controller)"),
                        Line2D([], [], color="green", ls="--", label="stable threshold"),
                        Line2D([], [], marker="x", color="#a33", ls="", label="never lifted: last angle")],
               loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle("Fig. 9: mean angle at lift, true vs sensed" + (f" ({sensor_label})" if sensor_label else ""),
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
