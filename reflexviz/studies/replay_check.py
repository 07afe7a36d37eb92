"""Does a simulated log re-run to what it recorded? The episode is run again from the log's
header (scene, object and its start pose, start joint positions — or the simulation's whole
snapshot, for an episode begun mid-session in the app — method, parameters, sensor, seed,
the request that opened it), with the parameter changes made during it applied at their
times, and every joint position is compared: bit for bit when the log was recorded with the
MuJoCo that re-runs it, else within ``ACROSS_VERSIONS`` (MuJoCo's results differ in the last
bits between releases, and a grasp's contacts make such differences grow)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from reflexviz.config import SensorParams, logged_params
from reflexviz.log import LogError, versions
from reflexviz.recording import Recording
from reflexviz.studies.episode import EpisodeConfig, InitialState, Simulation, run_episode

ACROSS_VERSIONS = 1e-9
"""rad: how far a re-run with another MuJoCo may move a joint from its log (the v1 test log,
50 ticks of a reach recorded with MuJoCo 4.0.1, re-runs within 8.2e-20 rad with 4.1.0 and 4.2.0)."""


def episode_from_header(rec: Recording) -> tuple[EpisodeConfig, InitialState, Simulation]:
    """The episode a simulated log records, ready to run again. A log that does not name the
    request that opened it (the app's: it opens the log before it queues the request) shows it
    in its first tick's mode: reaching for a reach to the object, anything else for a grasp."""
    h = rec.header
    c, obj = h["config"], h["object"]
    offset = (0.0, 0.0, 0.0) if c["offset"] is None else tuple(float(v) for v in c["offset"])
    cfg = EpisodeConfig(object=c["object"], method=c["method"], offset=offset, yaw_deg=float(c["yaw_deg"]),  # type: ignore[arg-type]
                        seed=int(c["seed"]), controller=logged_params(h["params"]),
                        sensor=SensorParams(**h["sensor"]), scene=Path(h["scene"]),
                        mass=float(obj["mass"]), friction=float(obj["friction"]))
    sim = Simulation.for_scene(cfg.scene)
    q = sim.robot.spec.home if h["q_start"] is None else np.array(h["q_start"], dtype=float)
    request = h["request"] or ("reach" if rec.phase[0] == "reaching" else "grasp")
    changes = tuple((float(e["t"]), kind, e[kind]) for e in rec.events for kind in ("params", "sensor") if kind in e)
    return cfg, InitialState(q, np.array(h["object_start"], dtype=float), request, h.get("sim_state"), changes), sim


def verify_replay(path: Path, scene: str | Path | None = None) -> tuple[bool, str]:
    """Re-run a simulated log (``reflexviz episode``, ``study``, ``compare`` or the app's) and
    compare its joint positions tick by tick. Returns (identical, a one-line report).

    An episode log ends with its result: the re-run must end at the same tick. A log without one
    (the app's, which ends when its user moves on, or one cut off) is compared over the ticks
    both have. ``scene``: re-run on this scene (a path or an installed scene's name) rather than
    the one the log names."""
    rec = Recording.load(path, scene)
    if rec.header["backend"] != "sim":
        raise LogError(f"{path}: recorded on a robot (backend {rec.header['backend']}), not simulated: nothing to re-run")
    try:
        cfg, initial, sim = episode_from_header(rec)
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{path}: the header does not describe an episode that can be run again ({type(e).__name__}: {e})") from None
    result = run_episode(replace(cfg, log=None), sim, initial)
    again = result.trajectory
    ended = any("result" in e for e in rec.events)
    n = min(len(rec.t), len(again.t))
    if ended and len(again.t) != len(rec.t):
        return False, f"{len(rec.t)} ticks recorded, {len(again.t)} on re-running"
    recorded = rec.header.get("versions", {}).get("mujoco")
    running = versions()["mujoco"]
    if recorded != running:
        worst = float(np.max(np.abs(again.q[:n] - rec.q[:n]))) if n else 0.0
        return worst <= ACROSS_VERSIONS, (
            f"{n} ticks re-run with MuJoCo {running}, recorded with {recorded or 'a MuJoCo the log does not name'}: "
            f"max |Δq| = {worst:.3g} rad ({'within' if worst <= ACROSS_VERSIONS else 'beyond'} {ACROSS_VERSIONS:g} "
            f"across versions; bit for bit only at the same version)")
    diff = np.flatnonzero(np.any(again.q[:n] != rec.q[:n], axis=1))
    if diff.size:
        i = int(diff[0])
        late = (f"; the log starts {rec.t[0]:.3f} s into its session, from a state its header does not hold"
                if rec.t[0] != again.t[0] else "")
        return False, (f"first difference at tick {i} (t = {rec.t[i]:.3f} s): "
                       f"max |Δq| = {np.max(np.abs(again.q[i] - rec.q[i])):.3g}{late}")
    if n < len(rec.t):
        return True, (f"{n} ticks re-run, every joint position identical, bit for bit, until the simulated episode "
                      f"ends ({result.outcome}); the log goes on for {len(rec.t) - n} more")
    if ended:
        return True, f"{n} ticks re-run: every joint position identical, bit for bit"
    return True, f"{n} ticks re-run (the log ends before a result): every joint position identical, bit for bit"
