"""The ``reflexviz`` command: one verb per job."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro


def parse_offset(text: str) -> tuple[float, float, float]:
    """--offset x,y,z in metres; anything else exits with a message."""
    try:
        offset = tuple(float(v) for v in text.split(","))
        if len(offset) != 3 or not all(map(math.isfinite, offset)):
            raise ValueError
    except ValueError:
        raise SystemExit(f"--offset must be three finite numbers x,y,z, got {text!r}") from None
    return offset  # type: ignore[return-value]


@dataclass
class Table1:
    """Reproduce the paper's Table I: PGD vs CFGD convergence on random shapes."""

    trials: int = 100
    """Random shapes (and start points) per shape kind."""
    seed: int = 0
    json: bool = False
    """Print one JSON object instead of the table."""
    out: Path = Path("out/table1")
    """Folder for the figures (paths like Fig. 5, CFGD failures like Fig. 6)."""
    figures: bool = True
    literal: bool = False
    """Also run eq. 11 read literally (n₁ inside φ₂), to show that it does not reproduce Table I."""

    def run(self) -> int:
        from reflexviz.studies.table1 import convergence_table, format_table

        if self.trials < 1:
            raise SystemExit("--trials must be at least 1")
        methods = ("pgd", "cfgd", "cfgd_literal") if self.literal else ("pgd", "cfgd")
        result = convergence_table(self.trials, self.seed, methods=methods)
        if self.figures:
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

    def run(self) -> int:
        from reflexviz.bench import run_bench

        return run_bench(self.only, as_json=self.json)


@dataclass
class Episode:
    """Run one simulated reflexive-grasp episode (reach, close, adjust, lift 10 cm, hold 2 s)."""

    object: Annotated[str, tyro.conf.arg(help="Object spec: " + "box:XxYxZ (full sizes), cylinder:RxH, "
                                          "ellipsoid:AxBxC (semi-axes), sphere:R, capsule:RxL, mesh:FILE[:SCALE]; metres")] = "box:0.05x0.07x0.10"
    method: Literal["vanilla", "pgd", "cfgd"] = "cfgd"
    offset: str = "0,0,0"
    """Perception error x* − object centre, metres, as x,y,z."""
    yaw: float = 0.0
    """Object yaw about the vertical, degrees."""
    seed: int = 0
    ideal_sensor: bool = False
    """No noise, latency, dropouts or sensing cap."""
    json: bool = False
    log: Path = Path("out/episode.jsonl")
    """Where the episode log (replayable) is written."""
    scene: Path | None = None

    def run(self) -> int:
        from reflexviz.config import SensorParams
        from reflexviz.studies.episode import EpisodeConfig, run_episode

        offset = parse_offset(self.offset)
        cfg = EpisodeConfig(object=self.object, method=self.method, offset=offset, yaw_deg=self.yaw, seed=self.seed,
                            sensor=SensorParams.ideal() if self.ideal_sensor else SensorParams(), scene=self.scene, log=self.log)
        try:
            result = run_episode(cfg)
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        if self.json:
            print(json.dumps(result))
        else:
            for key, value in result.items():
                print(f"{key:24s} {value}")
        return 0


@dataclass
class Study:
    """The paper's simulation study (Fig. 9): box, cylinder, ellipsoid × 5 sizes × vanilla/PGD/CFGD."""

    trials: int = 10
    """Trials per (shape, size, method) cell; the methods of one trial share its perturbation."""
    seed: int = 0
    workers: int | None = None
    """Worker processes (default: one per core)."""
    shapes: tuple[Literal["box", "cylinder", "ellipsoid"], ...] = ("box", "cylinder", "ellipsoid")
    methods: tuple[Literal["vanilla", "pgd", "cfgd"], ...] = ("vanilla", "pgd", "cfgd")
    out: Path = Path("out/study")
    """Folder for results.json, results.csv and fig9.png."""
    json: bool = False
    """Print the per-shape summary as one JSON object instead of tables."""
    progress: bool = True
    scene: Path | None = None
    """Scene TOML (default: the built-in table); e.g. scenes/rack.toml for the paper's rack."""
    logs: bool = False
    """Also write every trial's episode log to OUT/logs (replayable with reflexviz replay)."""

    def run(self) -> int:
        from reflexviz.studies.study import by_shape, format_table, progress_bar, run_study, summarise, trials, write_results

        try:
            todo = trials(self.trials, self.seed, self.shapes, self.methods, str(self.scene) if self.scene else None,
                          str(self.out / "logs") if self.logs else None)
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        if self.workers is not None and self.workers < 1:
            raise SystemExit("--workers must be at least 1")
        if self.scene is not None:
            from reflexviz.robot import load_scene

            try:
                load_scene(self.scene)
            except ValueError as e:
                raise SystemExit(f"error: {e}") from None
        t0 = time.perf_counter()
        results = run_study(todo, workers=self.workers, progress=progress_bar(len(todo)) if self.progress else None)
        wall = time.perf_counter() - t0
        config = {"trials": self.trials, "seed": self.seed, "shapes": list(self.shapes), "methods": list(self.methods),
                  "episodes": len(todo), "wall_time_s": wall, "scene": str(self.scene) if self.scene else "table"}
        paths = write_results(self.out, config, results)
        if self.json:
            print(json.dumps({"config": config, "shapes": by_shape(results), "files": {k: str(v) for k, v in paths.items()}}))
        else:
            print(format_table(summarise(results)))
            print()
            print(format_table(by_shape(results)))
            print(f"\n{len(todo)} episodes in {wall:.0f} s; wrote " + ", ".join(str(p) for p in paths.values()))
        return 0


@dataclass
class App:
    """The web app on the simulated scene (the default verb): open the printed URL in a browser."""

    port: int = 8080
    """First port to try; the next free one is used if it is taken."""
    host: str = "127.0.0.1"
    """Interface to serve on; 0.0.0.0 exposes the app (and the robot) to the network."""
    scene: Path | None = None
    object: str = "box:0.05x0.07x0.10"
    method: Literal["vanilla", "pgd", "cfgd"] = "cfgd"
    preset: Path | None = None
    """Controller and sensor parameters from a preset file (TOML)."""
    record: Path = Path("out/app")
    """Folder for the episode logs of the session."""
    seed: int = 0
    headless: bool = True
    """Always on: the app is served to browsers, there is no desktop window."""
    backend: Literal["sim", "lcm"] = "sim"
    """sim: the built-in MuJoCo simulation; lcm: whatever robot answers on the LCM channels (arm to move)."""
    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    channel_prefix: str = "REFLEXVIZ_"

    def run(self) -> int:
        from reflexviz.app.server import serve

        return serve(self)


@dataclass
class Hw(App):
    """The app driving a robot over LCM (same as ``app --backend lcm``)."""

    backend: Literal["sim", "lcm"] = "lcm"


@dataclass
class SimServer:
    """A stand-in robot: the MuJoCo simulation behind the LCM protocol, as its own process."""

    scene: Path | None = None
    object: str = "box:0.05x0.07x0.10"
    yaw: float = 0.0
    """Object yaw about the vertical, degrees."""
    latency_ms: float = 0.0
    """Delay of every state and tactile message."""
    jitter_ms: float = 0.0
    """Extra random delay, uniform in [0, jitter]."""
    loss: float = 0.0
    """Probability that a message is lost."""
    seed: int = 0
    ideal_sensor: bool = False
    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    channel_prefix: str = "REFLEXVIZ_"
    duration: float | None = None
    """Stop after this many seconds (default: run until Ctrl-C or SIGTERM)."""

    def run(self) -> int:
        from reflexviz.runtime.sim_server import LinkQuality
        from reflexviz.runtime.sim_server import SimServer as Server
        from reflexviz.runtime.sim_server import serve
        from reflexviz.config import BridgeSettings, SensorParams

        try:
            server = Server(BridgeSettings(url=self.lcm_url, channel_prefix=self.channel_prefix),
                            str(self.scene) if self.scene else None, self.object, self.yaw,
                            SensorParams.ideal() if self.ideal_sensor else SensorParams(),
                            LinkQuality(self.latency_ms, self.jitter_ms, self.loss), self.seed)
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        return serve(server, self.duration)


@dataclass
class Replay:
    """Open an episode log in the app's timeline (robot, object, overlays, plots), or --verify it."""

    file: tyro.conf.Positional[Path]
    port: int = 8080
    host: str = "127.0.0.1"
    ghost: tuple[Path, ...] = ()
    """Logs to show as translucent ghosts beside it (e.g. the other methods of a compare run)."""
    verify: bool = False
    """Re-run a simulated episode log from its header and compare every joint position bit for bit."""

    def run(self) -> int:
        from reflexviz.log import LogError
        from reflexviz.recording import Recording
        from reflexviz.studies.replay_check import verify_replay

        try:
            if self.verify:
                same, report = verify_replay(self.file)
                print(f"{self.file}: {report}")
                return 0 if same else 1
            rec = Recording.load(self.file)
            for g in self.ghost:
                Recording.load(g)
        except LogError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        from reflexviz.app.server import serve_replay

        return serve_replay(self, rec)


@dataclass
class Export:
    """Write an episode log's replay as a self-contained HTML viewer (no Python needed to open it)."""

    file: tyro.conf.Positional[Path]
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/export")
    ghost: tuple[Path, ...] = ()
    """Logs to draw as translucent ghosts beside it."""

    def run(self) -> int:
        from reflexviz.app.export import export_replay
        from reflexviz.log import LogError
        from reflexviz.recording import Recording

        try:
            path = export_replay(Recording.load(self.file), self.out, tuple(Recording.load(g) for g in self.ghost))
        except LogError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"wrote {path}")
        return 0


@dataclass
class Compare:
    """Vanilla, PGD and CFGD from one initial state: logs, a replay with ghosts, and their angle curves."""

    object: str = "box:0.05x0.07x0.10"
    method: Literal["vanilla", "pgd", "cfgd"] = "cfgd"
    """The run shown solid; the other two are ghosts."""
    offset: str = "0,0,0"
    """Perception error x* − object centre, metres, as x,y,z."""
    yaw: float = 0.0
    seed: int = 0
    scene: Path | None = None
    out: Annotated[Path, tyro.conf.arg(aliases=("-o",))] = Path("out/compare")
    json: bool = False

    def run(self) -> int:
        from reflexviz.app.compare import compare
        from reflexviz.studies.episode import EpisodeConfig

        offset = parse_offset(self.offset)
        try:
            result = compare(EpisodeConfig(object=self.object, method=self.method, offset=offset, yaw_deg=self.yaw,
                                           seed=self.seed, scene=self.scene), self.out)
        except ValueError as e:
            raise SystemExit(f"error: {e}") from None
        if self.json:
            print(json.dumps(result))
        else:
            for m, r in result["results"].items():
                angle = r["mean_angle_at_lift_deg"]
                print(f"{m:8s} {r['outcome']:12s} angle at lift {'–' if angle is None else f'{angle:.1f}°'}")
            print(f"wrote {result['replay']} and {result['angles_png']}")
        return 0


@dataclass
class Script:
    """Run a UI scenario (TOML: actions and expectations) against the app, headless; non-zero exit on failure."""

    file: tyro.conf.Positional[Path]
    scene: Path | None = None
    port: int = 8080
    """First port to try for the (unattended) viser server."""

    def run(self) -> int:
        from reflexviz.app.script import ScenarioError, run_scenario_file

        try:
            report = run_scenario_file(self.file, self.scene, self.port)
        except ScenarioError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(report.text())
        return 0 if report.ok else 1


VERBS = {
    "app": App,
    "hw": Hw,
    "sim-server": SimServer,
    "script": Script,
    "replay": Replay,
    "export": Export,
    "compare": Compare,
    "table1": Table1,
    "bench": Bench,
    "episode": Episode,
    "study": Study,
}


def with_default_verb(args: list[str]) -> list[str]:
    """`reflexviz` alone, or with only options (`reflexviz --port 8081`), starts the app."""
    if not args or (args[0].startswith("-") and args[0] not in ("-h", "--help")):
        return ["app", *args]
    return args


def main(argv: list[str] | None = None) -> int:
    args = with_default_verb(list(sys.argv[1:] if argv is None else argv))
    verb = tyro.extras.subcommand_cli_from_dict(VERBS, args=args, prog="reflexviz")
    return verb.run()


if __name__ == "__main__":
    raise SystemExit(main())
