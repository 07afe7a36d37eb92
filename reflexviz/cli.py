"""The ``reflexviz`` command: one verb per job.

The verbs that run the controller take its typed parameters (:mod:`reflexviz.config`) as nested
flags — ``--controller.stable-threshold-deg 8``, ``--sensor.noise-m 0.001``,
``--bridge.fault-age-ms 150`` — and ``--preset FILE.toml``. A value comes from the defaults,
then the preset, then the flags: the preset becomes the verb's defaults before the flags are read.
Bad input, a flag's value out of range included, is ``error: …`` on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import tyro

from reflexviz.backends.objects import DEFAULT_OBJECT, SPEC_HELP
from reflexviz.config import (METHODS, BridgeSettings, ControllerParams, EpisodeParams, FoxgloveSettings, Method,
                              Preset, SensorParams, ViewSettings, metadata, validated)

ObjectArg = Annotated[str, tyro.conf.arg(help=f"Object to grasp: {SPEC_HELP}.")]
SceneArg = Annotated[Path | None, tyro.conf.arg(
    help="Scene: an installed scene's name (reflexviz scenes lists them; default: table), e.g. rack for the paper's rack, "
         "or a scene TOML file.")]
LogSceneArg = Annotated[Path | None, tyro.conf.arg(
    help="Read the log against this scene (a name or a TOML file) instead of the one it names.")]
PresetArg = Annotated[Path | None, tyro.conf.arg(
    help="Parameters from a preset file (TOML, as the app's Presets panel saves); flags given beside it win.")]
SECTIONS = ("controller", "sensor", "bridge", "episode", "view")  # a verb's typed parameters, by field name
Shape = Literal["box", "cylinder", "ellipsoid"]
SHAPES: tuple[Shape, ...] = ("box", "cylinder", "ellipsoid")


class BadInput(Exception):
    """Input the verb refuses: ``main`` prints ``error: …`` and returns 2, as for a parse error."""


def parse_offset(text: str) -> tuple[float, float, float]:
    """--offset x,y,z in metres."""
    try:
        offset = tuple(float(v) for v in text.split(","))
        if len(offset) != 3 or not all(map(math.isfinite, offset)):
            raise ValueError
    except ValueError:
        raise BadInput(f"--offset must be three finite numbers x,y,z, got {text!r}") from None
    return offset  # type: ignore[return-value]


DECIMALS = {"_s": 3, "_deg": 2, "_m": 4}  # by the unit a result's name ends with


def rounded(key: str, value: Any) -> str:
    """A result for people: floats to a fixed precision by unit (else 4 significant digits)."""
    if value is None:
        return "–"
    if not isinstance(value, float):
        return str(value)
    decimals = next((d for suffix, d in DECIMALS.items() if key.endswith(suffix)), None)
    return f"{value:.{decimals}f}" if decimals is not None else f"{value:.4g}"


@dataclass
class Table1:
    """Reproduce the paper's Table I: PGD vs CFGD convergence on random shapes."""

    trials: int = 100
    """Random shapes (and start points) per shape kind."""
    seed: int = 0
    """Seed of the random shapes and start points."""
    json: bool = False
    """Print one JSON object instead of the table."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/table1")
    """Folder for the figures (paths like Fig. 5, CFGD failures like Fig. 6)."""
    figures: bool = True
    """Write the figures (of the two-finger table)."""
    literal: bool = False
    """Also run eq. 11 read literally (n₁ inside φ₂), to show that it does not reproduce Table I."""
    fingers: Literal[2, 3] = 2
    """3: two fingers against one, each side's normals against the line between the sides' centroids."""

    def run(self) -> int:
        from reflexviz.studies.table1 import convergence_table, format_table

        if self.trials < 1:
            raise BadInput("--trials must be at least 1")
        if self.literal and self.fingers != 2:
            raise BadInput("--literal is eq. 11 as printed, a two-finger field: not with --fingers 3")
        methods = ("pgd", "cfgd", "cfgd_literal") if self.literal else ("pgd", "cfgd")
        groups = (0, 0, 1) if self.fingers == 3 else None
        result = convergence_table(self.trials, self.seed, methods=methods, groups=groups)
        if self.figures and groups is None:
            from reflexviz.studies.table1_figures import failures_figure, paths_figure

            self.out.mkdir(parents=True, exist_ok=True)
            result["figures"] = [
                str(paths_figure(self.out / "paths.png", self.seed)),
                str(failures_figure(self.out / "cfgd_failures.png", self.seed)),
            ]
        if self.json:
            print(json.dumps(result))
        else:
            print(format_table(result))
            for f in result.get("figures", []):
                print(f"wrote {f}")
        return 0


@dataclass
class Bench:
    """Print timing figures (median and p99) for the project's speed targets."""

    json: bool = False
    """Print one JSON object of figures instead of a table."""
    only: Annotated[list[str], tyro.conf.arg(help="Run only these rows (by name).")] = field(default_factory=list)
    soak_minutes: float = 30.0
    """How long the hw_soak row grasps (the issue's figure is 30 minutes)."""

    def run(self) -> int:
        from reflexviz.bench import run_bench

        if not 1.0 <= self.soak_minutes <= 600.0:
            raise SystemExit(f"--soak-minutes must be 1 to 600, got {self.soak_minutes}")
        return run_bench(self.only, as_json=self.json, soak_s=60.0 * self.soak_minutes)


@dataclass
class Episode:
    """Run one simulated reflexive-grasp episode (reach, close, adjust, lift (10 cm on the built-in scenes), hold 2 s)."""

    object: ObjectArg = DEFAULT_OBJECT
    offset: str = "0,0,0"
    """Perception error x* − object centre, metres, as x,y,z."""
    yaw: float = 0.0
    """Object yaw about the vertical, degrees."""
    seed: int = 0
    """Seed of the sensor's noise and dropouts."""
    controller: ControllerParams = ControllerParams()
    sensor: SensorParams = SensorParams()
    preset: PresetArg = None
    ideal_sensor: bool = False
    """Start the sensor from no noise, latency, dropouts or sensing cap (over a preset's; --sensor.* flags still win)."""
    json: bool = False
    """Print the result as one JSON object (full precision) instead of a rounded table."""
    log: Annotated[Path, tyro.conf.arg(name="out", aliases=("-o", "--log"))] = Path("out/episode.jsonl")
    """Where the episode log (replayable) is written (--log: the same)."""
    scene: SceneArg = None

    def run(self) -> int:
        from reflexviz.studies.episode import EpisodeConfig, run_episode

        cfg = EpisodeConfig(object=self.object, method=self.controller.method, offset=parse_offset(self.offset),
                            yaw_deg=self.yaw, seed=self.seed, controller=self.controller, sensor=self.sensor,
                            scene=self.scene, log=self.log)
        try:
            result = run_episode(cfg, trajectory=False).as_dict()
        except ValueError as e:
            raise BadInput(str(e)) from None
        if self.json:
            print(json.dumps(result))
        else:
            for key, value in result.items():
                print(f"{key:24s} {rounded(key, value)}")
        return 0


@dataclass
class Engines:
    """Where a study's trials run (the flags of ``study`` and ``sweep``)."""

    executor: Literal["local", "dask", "ray"] = "local"
    """Where trials run: worker processes on this machine, a Dask cluster or a Ray cluster (pip install 'reflexviz[dask]' or 'reflexviz[ray]')."""
    address: str | None = None
    """The cluster to use: dask tcp://HOST:8786, ray HOST:6379 or ray://HOST:10001 (default: start one here with --workers workers)."""
    workers: int | None = None
    """Worker processes on this machine (default: one per core); a cluster at --address has its own."""

    def engine(self):
        from reflexviz.studies.engines import open_engine

        try:
            return open_engine(self.executor, self.workers, self.address)
        except ValueError as e:
            raise BadInput(str(e)) from None


def _interrupt(*_) -> None:
    raise KeyboardInterrupt


@dataclass
class Study(Engines):
    """The paper's simulation study (Fig. 9): box, cylinder, ellipsoid × 5 sizes × vanilla/PGD/CFGD."""

    trials: int = 10
    """Trials per (shape, size, method) cell; the methods of one trial share its perturbation."""
    seed: int = 0
    """Seed of the perturbations (and of each trial's sensor)."""
    shapes: tuple[Shape, ...] = SHAPES
    """Shapes to run (five sizes each)."""
    methods: tuple[Method, ...] = METHODS
    """Methods to run on every trial's initial state."""
    controller: ControllerParams = ControllerParams()
    """Controller parameters of every trial (--methods sets each trial's method)."""
    sensor: SensorParams = SensorParams()
    preset: PresetArg = None
    ideal_sensor: bool = False
    """Start the sensor from no noise, latency, dropouts or sensing cap (over a preset's; --sensor.* flags still win)."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/study")
    """Folder for results.json, results.csv and fig9.png."""
    json: bool = False
    """Print the per-shape summary as one JSON object instead of tables."""
    progress: bool = True
    """Show a progress bar on stderr."""
    scene: SceneArg = None
    logs: bool = False
    """Also write every trial's episode log to OUT/logs (replayable with reflexviz replay)."""

    def todo(self) -> list:
        """The trials this study runs, each with the study's controller and sensor parameters."""
        from reflexviz.studies.study import trials

        try:
            return trials(self.trials, self.seed, self.shapes, self.methods, str(self.scene) if self.scene else None,
                          str(self.out / "logs") if self.logs else None, self.controller, self.sensor)
        except ValueError as e:
            raise BadInput(str(e)) from None

    def run(self) -> int:
        from reflexviz.studies.study import by_shape, format_table, progress_bar, run_study, summarise, write_results

        todo = self.todo()
        if self.scene is not None:
            from reflexviz.robot import load_scene

            try:
                load_scene(self.scene)
            except ValueError as e:
                raise BadInput(str(e)) from None
        t0 = time.perf_counter()
        with self.engine() as engine:
            results = run_study(todo, engine, progress=progress_bar(len(todo)) if self.progress else None)
        wall = time.perf_counter() - t0
        threshold = self.controller.stable_threshold_deg
        config = {"trials": self.trials, "seed": self.seed, "shapes": list(self.shapes), "methods": list(self.methods),
                  "episodes": len(todo), "wall_time_s": wall, "scene": str(self.scene) if self.scene else "table",
                  "executor": engine.name, "workers": engine.workers,
                  "controller": asdict(self.controller), "sensor": asdict(self.sensor)}
        paths = write_results(self.out, config, results, threshold)
        if self.json:
            print(json.dumps({"config": config, "shapes": by_shape(results, threshold),
                              "files": {k: str(v) for k, v in paths.items()}}))
        else:
            print(format_table(summarise(results, threshold)))
            print()
            print(format_table(by_shape(results, threshold)))
            print(f"\n{len(todo)} episodes in {wall:.0f} s; wrote " + ", ".join(str(p) for p in paths.values()))
        return 0


SweepName = Literal["noise", "latency", "dropout", "force-floor", "perception", "mass", "friction"]


@dataclass
class Sweep(Engines):
    """Robustness curves: each method's success as one parameter grows (built-in: noise, latency,
    dropout, force-floor, perception, mass, friction; or --param and --values). Every finished trial
    is appended to OUT/trials.jsonl; --resume carries on from it after a crash or Ctrl-C."""

    name: tyro.conf.Positional[SweepName | None] = None
    """A built-in sweep: noise (sensor.noise_m), latency (sensor.latency_ms), dropout (sensor.dropout), force-floor (sensor.min_force), perception (episode.perception_scale), mass (episode.mass), friction (episode.friction)."""
    param: str | None = None
    """The parameter to vary instead, as section.field: controller.*, sensor.* or episode.* (perception_scale, yaw_deg, mass, friction)."""
    values: tuple[float, ...] = ()
    """Its values (default: the built-in sweep's), each inside the parameter's range."""
    trials: int = 2
    """Trials per (value, shape, size, method); every value and method meets the same perturbations."""
    seed: int = 0
    """Seed of the perturbations (and of each trial's sensor)."""
    shapes: tuple[Shape, ...] = SHAPES
    """Shapes to run."""
    sizes: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Sizes of each shape to run, as indices 0 (smallest) to 4."""
    methods: tuple[Method, ...] = METHODS
    """Methods to run on every trial."""
    controller: ControllerParams = ControllerParams()
    """Controller parameters of every trial (the swept one aside; --methods sets each trial's method)."""
    sensor: SensorParams = SensorParams()
    episode: EpisodeParams = EpisodeParams()
    """The object and perception error of every trial (the swept one aside)."""
    preset: PresetArg = None
    ideal_sensor: bool = False
    """Start the sensor from no noise, latency, dropouts or sensing cap (over a preset's; --sensor.* flags still win)."""
    out: Annotated[Path | None, tyro.conf.arg(aliases=("-o",))] = None
    """Folder for trials.jsonl, results.json, results.csv and curves.png (default: out/sweep/NAME or out/sweep/PARAM)."""
    resume: bool = False
    """Carry on from OUT/trials.jsonl: skip the trials already there (it must be the same sweep)."""
    json: bool = False
    """Print the rows as one JSON object instead of a table."""
    progress: bool = True
    """Show a progress bar on stderr (trials done, rate, time to go)."""
    scene: SceneArg = None
    decisions: tuple[Literal["averaged", "debiased", "paper"], ...] = ()
    """Run every PGD and CFGD trial under each of these stability decisions, side by side: averaged and debiased (--controller.stability-estimate, both at --controller.stability-window-ms) and paper (the window 0). Default: the one the window and the estimate set."""

    def spec(self):
        from reflexviz.studies.sweep import BUILTIN, SweepSpec

        if self.name and self.param:
            raise BadInput(f"give a built-in sweep ({self.name}) or --param, not both")
        if not self.name and not self.param:
            raise BadInput(f"name a built-in sweep ({', '.join(BUILTIN)}) or give --param and --values")
        if self.trials < 1:
            raise BadInput("--trials must be at least 1")
        builtin = BUILTIN[self.name] if self.name else None
        param = builtin.param if builtin else str(self.param)
        values = self.values or (builtin.values if builtin else ())
        if not values:
            raise BadInput(f"--values: give at least one value of {param}")
        try:
            return SweepSpec(param, values, self.trials, self.seed, self.shapes, self.methods, self.sizes,
                             self.controller, self.sensor, self.episode, str(self.scene) if self.scene else None,
                             self.decisions)
        except ValueError as e:
            raise BadInput(str(e)) from None

    def run(self) -> int:
        from reflexviz.studies.curves import format_table, summarise, write_results
        from reflexviz.studies.journal import Journal
        from reflexviz.studies.sweep import run_sweep

        spec = self.spec()
        try:
            spec.todo()
        except ValueError as e:  # a size index out of range
            raise BadInput(str(e)) from None
        out = self.out or Path("out/sweep") / (self.name or spec.param)
        try:
            journal = Journal(out / "trials.jsonl", spec.identity(), self.resume)
        except ValueError as e:
            raise BadInput(str(e)) from None
        before = len(journal.records)
        t0 = time.perf_counter()
        previous = signal.signal(signal.SIGTERM, _interrupt)  # a kill stops as Ctrl-C does: workers ended, journal kept
        try:
            with journal, self.engine() as engine:
                records = run_sweep(spec, engine, journal, sys.stderr if self.progress else None)
        except KeyboardInterrupt:
            print(f"stopped: {len(journal.records)} trials are in {journal.path}; carry on with --resume",
                  file=sys.stderr)
            return 130
        finally:
            signal.signal(signal.SIGTERM, previous)
        wall = time.perf_counter() - t0
        ran = len(journal.records) - before
        config = {**spec.identity(), "values": list(spec.values), "trials": spec.trials, "shapes": list(spec.shapes),
                  "sizes": list(spec.sizes), "methods": list(spec.methods), "decisions": list(spec.decisions),
                  "label": spec.label,
                  "executor": engine.name, "workers": engine.workers, "trials_run": ran, "wall_time_s": wall,
                  "trials_per_s": ran / wall if wall > 0 else None}
        paths = write_results(out, config, records, spec.label)
        rows = summarise(records)
        if self.json:
            print(json.dumps({"config": config, "rows": rows, "files": {k: str(v) for k, v in paths.items()}}))
        else:
            print(format_table(rows, spec.param))
            print(f"\n{ran} trials run in {wall:.0f} s ({config['trials_per_s'] or 0:.2f}/s, {engine.name}, "
                  f"{engine.workers} workers), {len(records) - ran} resumed; wrote "
                  + ", ".join(str(p) for p in paths.values()))
        return 0


@dataclass(kw_only=True)
class Foxglove:
    """The live stream to Foxglove (the flags of ``app``, ``hw`` and ``replay``)."""

    foxglove: bool = False
    """Also stream the session to Foxglove (its WebSocket protocol, the channels of export --format mcap): in Foxglove, Open connection → Foxglove WebSocket → ws://127.0.0.1:8765."""
    foxglove_port: Annotated[int, tyro.conf.arg(help=metadata(FoxgloveSettings, "port")["help"])] = \
        FoxgloveSettings.port
    foxglove_host: str = FoxgloveSettings.host
    """Interface the Foxglove stream serves on (it has no token: 0.0.0.0 shows the session to anyone who reaches the port)."""
    foxglove_rate: Annotated[float | None, tyro.conf.arg(
        help=metadata(FoxgloveSettings, "rate_hz")["help"] + " (default: the view's, --view.moving-hz)")] = None

    def foxglove_settings(self, view: ViewSettings = ViewSettings()) -> FoxgloveSettings | None:
        """The stream asked for (None without --foxglove), its values in range."""
        if not self.foxglove:
            return None
        rate = view.moving_hz if self.foxglove_rate is None else self.foxglove_rate
        try:
            return validated(FoxgloveSettings(self.foxglove_host, self.foxglove_port, rate))
        except ValueError as e:
            raise BadInput(str(e)) from None


@dataclass
class App(Foxglove):
    """The web app on the simulated scene (the default verb): open the printed URL in a browser."""

    port: int = 8080
    """First port to try; the next free one is used if it is taken."""
    host: str = "127.0.0.1"
    """Interface to serve on; 0.0.0.0 exposes the app (and the robot) to the network."""
    scene: SceneArg = None
    object: ObjectArg = DEFAULT_OBJECT
    seed: int = 0
    """Seed of the simulated sensor's noise and dropouts."""
    controller: ControllerParams = ControllerParams()
    sensor: SensorParams = SensorParams()
    preset: PresetArg = None
    record: Annotated[Path, tyro.conf.arg(name="out", aliases=("-o", "--record"))] = Path("out/app")
    """Folder for the episode logs of the session (--record: the same)."""
    backend: Literal["sim", "lcm"] = "sim"
    """sim: the built-in MuJoCo simulation; lcm: whatever robot answers on the LCM channels (arm to move)."""
    bridge: BridgeSettings = BridgeSettings()
    """The LCM bridge (with --backend lcm)."""
    view: ViewSettings = ViewSettings()
    """How the page is drawn (on a GPU: --view.shadows --view.environment-light for the full look)."""

    def run(self) -> int:
        from reflexviz.app.server import serve

        return serve(self, self.foxglove_settings(self.view))


@dataclass
class Hw(App):
    """The app driving a robot over LCM, its control loop in a process of its own (a slow page never stalls it)."""

    backend: Literal["sim", "lcm"] = "lcm"
    """sim: the built-in MuJoCo simulation; lcm: whatever robot answers on the LCM channels (arm to move)."""
    in_process: bool = False
    """Run the control loop in the app's own process, as app --backend lcm does (a page can then stall the robot's commands)."""
    attach: Path | None = None
    """Attach to a running reflexviz controller on this socket rather than starting a control process."""


@dataclass
class Controller:
    """The control process alone, headless (a robot PC without a browser); reflexviz hw --attach SOCKET attaches to it."""

    scene: SceneArg = None
    controller: ControllerParams = ControllerParams()
    sensor: SensorParams = SensorParams()
    bridge: BridgeSettings = BridgeSettings()
    record: Annotated[Path, tyro.conf.arg(name="out", aliases=("-o", "--record"))] = Path("out/app")
    """Folder for the episode logs (--record: the same)."""
    socket: Path = Path("out/controller.sock")
    """The Unix socket an app attaches on (this user only; its key is written beside it)."""

    def run(self) -> int:
        import signal
        import threading

        from reflexviz.runtime.control_process import ControlOptions, serve_headless

        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
        options = ControlOptions(str(self.scene) if self.scene else None, self.bridge, self.controller, self.sensor,
                                 self.record)
        print(f"reflexviz controller: attach with reflexviz hw --attach {self.socket}  (Ctrl-C stops)", flush=True)
        try:
            serve_headless(options, self.socket, stop)
        except ValueError as e:
            raise BadInput(str(e)) from None
        except KeyboardInterrupt:
            pass
        return 0


@dataclass
class SimServer:
    """A stand-in robot: the MuJoCo simulation behind the LCM protocol, as its own process."""

    scene: SceneArg = None
    object: ObjectArg = DEFAULT_OBJECT
    yaw: float = 0.0
    """Object yaw about the vertical, degrees."""
    latency_ms: float = 0.0
    """Delay of every state and tactile message."""
    jitter_ms: float = 0.0
    """Extra random delay, uniform in [0, jitter]."""
    loss: float = 0.0
    """Probability that a message is lost."""
    seed: int = 0
    """Seed of the sensor's noise and of the link's delays and losses."""
    sensor: SensorParams = SensorParams()
    preset: Annotated[Path | None, tyro.conf.arg(
        help="Sensor parameters from a preset file (TOML; its controller section is not used); flags beside it win.")] = None
    ideal_sensor: bool = False
    """Start the sensor from no noise, latency, dropouts or sensing cap (over a preset's; --sensor.* flags still win)."""
    bridge: BridgeSettings = BridgeSettings()
    duration: float | None = None
    """Stop after this many seconds (default: run until Ctrl-C or SIGTERM)."""

    def run(self) -> int:
        from reflexviz.runtime.sim_server import LinkQuality
        from reflexviz.runtime.sim_server import SimServer as Server
        from reflexviz.runtime.sim_server import serve

        try:
            server = Server(self.bridge, str(self.scene) if self.scene else None, self.object, self.yaw, self.sensor,
                            LinkQuality(self.latency_ms, self.jitter_ms, self.loss), self.seed)
        except ValueError as e:
            raise BadInput(str(e)) from None
        return serve(server, self.duration)


def _loaded(file: Path, scene: Path | None):
    """A log's Recording, read against ``scene`` if given; a warning on stderr when its scene's
    files are not the ones it was written with."""
    from reflexviz.log import LogError, scene_mismatch
    from reflexviz.recording import Recording
    from reflexviz.robot import SceneError

    try:
        rec = Recording.load(file, scene)
    except SceneError as e:  # an lcm-logger recording is read on the scene given
        raise LogError(f"{file}: {e}") from None
    if mismatch := scene_mismatch(rec.header):
        print(f"warning: {file}: {mismatch}", file=sys.stderr)
    return rec


@dataclass
class Scenes:
    """List the installed scenes (by name, for --scene NAME): their files, robots and fingertips."""

    def run(self) -> int:
        from reflexviz.robot import installed_scenes, load_scene

        for name, path in installed_scenes().items():
            try:
                spec = load_scene(path)
            except ValueError as e:
                print(f"{name:12s} {path}  (cannot be read: {e})")
                continue
            print(f"{name:12s} {path}  robot {spec.robot.name}, {len(spec.fingertips)} fingertips "
                  f"({', '.join(t.name for t in spec.fingertips)}), obstacles {', '.join(spec.environment)}")
        return 0


@dataclass
class Scene:
    """Check a scene before it runs: ``reflexviz scene check FILE`` prints what is right and what
    to fix, one line each; exit status 2 on anything that would stop an episode."""

    action: tyro.conf.Positional[Literal["check"]]
    """check: load the scene as every verb does and test it."""
    file: tyro.conf.Positional[Path]
    """The scene: a TOML file or an installed scene's name."""

    def run(self) -> int:
        from reflexviz.backends.scene_check import check_scene, passed

        findings = check_scene(self.file)
        for f in findings:
            print(f.line())
        stops = sum(1 for f in findings if not f.ok and f.stops)
        print(f"{self.file}: " + ("passed" if passed(findings) else
                                  f"{stops} finding{'s' if stops > 1 else ''} would stop an episode"))
        return 0 if passed(findings) else 2


@dataclass
class Replay(Foxglove):
    """Open an episode log in the app's timeline (robot, object, overlays, plots), or --verify it."""

    file: tyro.conf.Positional[Path]
    """The episode log (JSONL) to open, or a session recorded with lcm-logger."""
    port: int = 8080
    """First port to try; the next free one is used if it is taken."""
    host: str = "127.0.0.1"
    """Interface to serve on; 0.0.0.0 exposes the app to the network."""
    ghost: tuple[Path, ...] = ()
    """Logs to show as translucent ghosts beside it (e.g. the other methods of a compare run)."""
    verify: bool = False
    """Re-run a simulated episode log from its header and compare every joint position bit for bit."""
    scene: LogSceneArg = None

    def run(self) -> int:
        from reflexviz.log import LogError
        from reflexviz.recording import Recording
        from reflexviz.studies.replay_check import verify_replay

        try:
            if self.verify:
                same, report = verify_replay(self.file, self.scene)
                print(f"{self.file}: {report}")
                return 0 if same else 1
            rec = _loaded(self.file, self.scene)
            for g in self.ghost:
                _loaded(g, self.scene)
        except LogError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        from reflexviz.app.server import serve_replay

        return serve_replay(self, rec, self.foxglove_settings())


@dataclass
class Export:
    """Write an episode log's replay as a self-contained HTML viewer (no Python needed to open it),
    or as an MCAP file for Foxglove (--format mcap: its 3D panel and plots, no reflexviz needed)."""

    file: tyro.conf.Positional[Path]
    """The episode log (JSONL) to export, or a session recorded with lcm-logger."""
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/export")
    """html: the folder for index.html; mcap: the file (FILE.mcap), or a folder for LOG-NAME.mcap."""
    format: Literal["html", "mcap"] = "html"
    """html: viser's static viewer; mcap: Foxglove's well-known schemas (FrameTransforms, SceneUpdate) and JSON plots."""
    ghost: tuple[Path, ...] = ()
    """Logs to draw as translucent ghosts beside it (html only)."""
    scene: LogSceneArg = None

    def run(self) -> int:
        from reflexviz.log import LogError

        if self.format == "mcap" and self.ghost:
            raise BadInput("--ghost is drawn in the html viewer only; export each log to its own MCAP file")
        try:
            rec = _loaded(self.file, self.scene)
            if self.format == "mcap":
                from reflexviz.app.mcap_export import export_mcap

                target = self.out if self.out.suffix == ".mcap" else self.out / f"{self.file.stem}.mcap"
                path = export_mcap(rec, target)
            else:
                from reflexviz.app.export import export_replay

                path = export_replay(rec, self.out, tuple(_loaded(g, self.scene) for g in self.ghost))
        except LogError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"wrote {path}")
        return 0


@dataclass
class Compare:
    """Vanilla, PGD and CFGD from one initial state: logs, a replay with ghosts, and their angle curves."""

    object: ObjectArg = DEFAULT_OBJECT
    offset: str = "0,0,0"
    """Perception error x* − object centre, metres, as x,y,z."""
    yaw: float = 0.0
    """Object yaw about the vertical, degrees."""
    seed: int = 0
    """Seed of the sensor's noise and dropouts (the same for the three runs)."""
    controller: ControllerParams = ControllerParams()
    """Controller parameters of the three runs; its method is the run shown solid, the other two are ghosts."""
    sensor: SensorParams = SensorParams()
    preset: PresetArg = None
    ideal_sensor: bool = False
    """Start the sensor from no noise, latency, dropouts or sensing cap (over a preset's; --sensor.* flags still win)."""
    scene: SceneArg = None
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/compare")
    """Folder for the three logs, the replay (index.html) and angles.png."""
    json: bool = False
    """Print the results as one JSON object (full precision)."""

    def run(self) -> int:
        from reflexviz.app.compare import compare
        from reflexviz.studies.episode import EpisodeConfig

        cfg = EpisodeConfig(object=self.object, method=self.controller.method, offset=parse_offset(self.offset),
                            yaw_deg=self.yaw, seed=self.seed, controller=self.controller, sensor=self.sensor,
                            scene=self.scene)
        try:
            result = compare(cfg, self.out)
        except ValueError as e:
            raise BadInput(str(e)) from None
        if self.json:
            print(json.dumps(result))
        else:
            for m, r in result["results"].items():
                sensed, true = ("–" if r[k] is None else f"{r[k]:.1f}°" for k in ("mean_angle_at_lift_deg",
                                                                                    "true_angle_at_lift_deg"))
                print(f"{m:8s} {r['outcome']:12s} ½(φ₁+φ₂) at lift: sensed {sensed}, true {true}; "
                      f"adjust {rounded('_s', r['adjust_time_s'])} s, {r['mode_switches']} switches")
            print(f"wrote {result['replay']} and {result['angles_png']}")
        return 0


@dataclass
class Script:
    """Run a UI scenario (TOML: actions and expectations) against the app, headless.

    Exit status 1 if an expectation fails, 2 if the scenario file is bad."""

    file: tyro.conf.Positional[Path]
    """The scenario (TOML)."""
    scene: SceneArg = None
    port: int | None = None
    """First port to try for the (unattended) viser server (default: a free one)."""
    controller: ControllerParams = ControllerParams()
    """Controller parameters the session starts with (the scenario's steps may change them)."""
    sensor: SensorParams = SensorParams()
    preset: PresetArg = None

    def run(self) -> int:
        from reflexviz.app.script import run_scenario_file

        try:  # a ScenarioError names the file and the step; a bad --scene is a ValueError too
            report = run_scenario_file(self.file, self.scene, self.port, self.controller, self.sensor)
        except ValueError as e:
            raise BadInput(str(e)) from None
        print(report.text())
        return 0 if report.ok else 1


VERBS = {
    "app": App,
    "hw": Hw,
    "controller": Controller,
    "sim-server": SimServer,
    "script": Script,
    "replay": Replay,
    "export": Export,
    "compare": Compare,
    "table1": Table1,
    "bench": Bench,
    "scenes": Scenes,
    "scene": Scene,
    "episode": Episode,
    "study": Study,
    "sweep": Sweep,
}


def with_default_verb(args: list[str]) -> list[str]:
    """`reflexviz` alone, or with only options (`reflexviz --port 8081`), starts the app; the
    help and tyro's own flags (``--tyro-print-completion bash``: the shell completion) stay the
    program's."""
    if not args or (args[0].startswith("-") and args[0] not in ("-h", "--help") and not args[0].startswith("--tyro-")):
        return ["app", *args]
    return args


def preset_defaults(cls: type, args: list[str]):
    """``cls`` with ``--preset FILE`` (and ``--ideal-sensor``) from ``args`` as its defaults, so that the
    flags, read after, still win: defaults < preset < flags. None if ``args`` names neither."""
    names = {f.name for f in fields(cls)}
    if "preset" not in names:
        return None
    early = argparse.ArgumentParser(add_help=False, allow_abbrev=False, exit_on_error=False)
    early.add_argument("--preset", type=Path)
    early.add_argument("--ideal-sensor", "--ideal_sensor", action=argparse.BooleanOptionalAction, default=False)
    try:
        known, _ = early.parse_known_args(args)
    except argparse.ArgumentError:  # e.g. --preset without a file: tyro's parse says so
        return None
    values: dict[str, Any] = {}
    if known.preset is not None:
        try:
            preset = Preset.load(known.preset)
        except ValueError as e:
            raise BadInput(str(e)) from None
        values = {"controller": preset.controller, "sensor": preset.sensor}
    if known.ideal_sensor and "ideal_sensor" in names:
        values["sensor"] = SensorParams.ideal()
    if not values:
        return None
    required = {f.name: tyro.MISSING for f in fields(cls)
                if f.default is MISSING and f.default_factory is MISSING}
    return cls(**required, **{k: v for k, v in values.items() if k in names})


def checked(verb):
    """``verb`` if its typed parameters are in range; the message names the parameter by its label."""
    for name in SECTIONS:
        if hasattr(verb, name):
            try:
                validated(getattr(verb, name))
            except ValueError as e:
                raise BadInput(str(e)) from None
    return verb


def parse(args: list[str]):
    """The verb named by ``args`` with its options (tyro: a parse error exits 2 with its message)."""
    args = with_default_verb(args)
    union = []
    for name, cls in VERBS.items():
        default = preset_defaults(cls, args[1:]) if name == args[0] else None
        extra = {} if default is None else {"default": default}
        union.append(Annotated[Any, tyro.conf.subcommand(name=name, constructor=cls, **extra)])
    return checked(tyro.cli(Union[tuple(union)], args=args, prog="reflexviz"))  # type: ignore[arg-type]


VERBOSITY = {"-q": logging.WARNING, "--quiet": logging.WARNING, "-v": logging.DEBUG, "--verbose": logging.DEBUG}


def configure_logging(args: list[str]) -> list[str]:
    """The runtime's and the bridge's messages (stdlib ``logging``, loggers ``reflexviz.*``) to
    stderr: INFO by default, ``-q``/``--quiet`` warnings only, ``-v``/``--verbose`` everything. The
    flags may stand anywhere before a verb's own; ``args`` without them."""
    level = next((VERBOSITY[a] for a in reversed(args) if a in VERBOSITY), logging.INFO)
    rest = [a for a in args if a not in VERBOSITY]
    logger = logging.getLogger("reflexviz")
    if not logger.handlers:  # a program embedding reflexviz routes these its own way
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
    logger.setLevel(level)
    return rest


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args in (["--version"], ["-V"]):  # before any verb is parsed (or imported)
        from reflexviz import __version__

        print(f"reflexviz {__version__}")
        return 0
    args = configure_logging(args)
    try:
        return parse(args).run()
    except BadInput as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
