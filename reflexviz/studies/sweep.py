"""Robustness sweeps: the study's trials over the values of one typed parameter — where does
each method break as sensor noise, latency, dropouts, the force floor, the perception error,
the object's mass or its friction grow?

Every value runs the same trials (shape, size, trial index: the same perturbations and sensor
seeds at one seed) under every method, so the curves differ by the parameter only. Trials run
on any engine (:mod:`reflexviz.studies.engines`) and land in a :class:`Journal` as each ends.
"""

from __future__ import annotations

import sys
from dataclasses import asdict, dataclass, field, fields, replace
from typing import TextIO

from reflexviz.backends.objects import SHAPES
from reflexviz.config import METHODS, ControllerParams, EpisodeParams, SensorParams, metadata, with_value
from reflexviz.studies.engines import Engine, Failure, run_all
from reflexviz.studies.journal import Journal
from reflexviz.studies.study import Trial, failed_row, progress_bar, run_trial, trials

SECTIONS: dict[str, type] = {"controller": ControllerParams, "sensor": SensorParams, "episode": EpisodeParams}
DECISIONS = ("averaged", "debiased", "paper")
"""The stability decisions a sweep can set side by side: the averaged one at the sweep's
``controller.stability_window_ms`` (grasp.estimate), the de-biased one at the same window
(``stability_estimate`` debiased), and the paper's rule (the window 0: the first sample with f
under the threshold lifts)."""


def decision_of(controller: ControllerParams) -> str:
    if controller.stability_window_ms == 0:
        return "paper"
    return "debiased" if controller.stability_estimate == "debiased" else "averaged"


@dataclass(frozen=True)
class Builtin:
    param: str
    values: tuple[float, ...]


BUILTIN: dict[str, Builtin] = {
    # Ranges measured to reach failure (pilot runs: 2 sizes × 1 trial per shape and method):
    # within the sensor's everyday values (noise ≤ 5 mm, latency ≤ 100 ms, dropouts ≤ 90 %,
    # force floor ≤ 8 N) nearly nothing fails, so each range runs on to where things do.
    "noise": Builtin("sensor.noise_m", (0.0, 0.0025, 0.005, 0.01, 0.02)),  # the tip's radius is 10 mm
    "latency": Builtin("sensor.latency_ms", (0.0, 100.0, 200.0, 400.0, 800.0)),
    "dropout": Builtin("sensor.dropout", (0.0, 0.9, 0.99, 0.995, 0.999)),  # a lost reading keeps the last one
    "force-floor": Builtin("sensor.min_force", (1.0, 5.0, 10.0, 20.0, 30.0)),  # the grip force is 4 N
    "perception": Builtin("episode.perception_scale", (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)),
    "mass": Builtin("episode.mass", (0.05, 0.15, 0.3, 0.5, 0.75, 1.0)),
    "friction": Builtin("episode.friction", (0.1, 0.2, 0.3, 0.5, 0.7, 1.0)),
}


def parameter(name: str) -> dict:
    """The metadata of a sweepable parameter ``section.field`` (a number with a range)."""
    section, _, key = name.partition(".")
    choices = ", ".join(f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in fields(cls) if "range" in f.metadata)
    if section not in SECTIONS:
        raise ValueError(f"unknown parameter {name!r}: name it section.field, with section one of "
                         f"{', '.join(SECTIONS)}; e.g. one of {choices}")
    try:
        meta = metadata(SECTIONS[section], key)
    except KeyError:
        raise ValueError(f"unknown parameter {name!r}; choose one of {choices}") from None
    if "range" not in meta:
        raise ValueError(f"{name} is not a number with a range; choose one of {choices}")
    return meta


@dataclass(frozen=True)
class SweepSpec:
    """One sweep: ``param`` over ``values``, the other parameters at ``controller``, ``sensor``, ``episode``."""

    param: str
    values: tuple[float, ...]
    trials: int = 2
    seed: int = 0
    shapes: tuple[str, ...] = SHAPES
    methods: tuple[str, ...] = METHODS
    sizes: tuple[int, ...] = (0, 1, 2, 3, 4)
    controller: ControllerParams = field(default_factory=ControllerParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    episode: EpisodeParams = field(default_factory=EpisodeParams)
    scene: str | None = None
    decisions: tuple[str, ...] = ()
    """Each trial under each of these stability decisions (``DECISIONS``; none given: the one
    ``controller.stability_window_ms`` sets); vanilla judges nothing and runs once."""

    def __post_init__(self):
        parameter(self.param)
        object.__setattr__(self, "decisions", tuple(dict.fromkeys(self.decisions or (decision_of(self.controller),))))
        if not self.decisions or not set(self.decisions) <= set(DECISIONS):
            raise ValueError(f"decisions are {', '.join(DECISIONS)}; got {', '.join(self.decisions) or 'none'}")
        windowed = [d for d in self.decisions if d != "paper"]
        if windowed and self.controller.stability_window_ms == 0:
            raise ValueError(f"the {windowed[0]} decision needs controller.stability_window_ms above 0")
        if not self.values:
            raise ValueError(f"give {self.param} at least one value")
        section, _, key = self.param.partition(".")
        for v in self.values:
            try:
                with_value(getattr(self, section), key, float(v))
            except ValueError as e:
                raise ValueError(f"{self.param}: {e}") from None
        object.__setattr__(self, "values", tuple(sorted({float(v) for v in self.values})))

    @property
    def label(self) -> str:
        """The parameter for people: its label and unit."""
        meta = parameter(self.param)
        return f"{meta['label']} ({meta['unit']})" if meta["unit"] else meta["label"]

    def at(self, value: float) -> dict:
        """The controller, sensor and episode parameters with the swept one at ``value``."""
        section, _, key = self.param.partition(".")
        params = {s: getattr(self, s) for s in SECTIONS}
        params[section] = with_value(params[section], key, value)
        return params

    def identity(self) -> dict:
        """What makes two runs the same sweep (values, shapes, methods, sizes, trials and decisions
        may grow on resume)."""
        return {"param": self.param, "seed": self.seed, "scene": self.scene,
                **{s: asdict(getattr(self, s)) for s in SECTIONS}}

    def todo(self) -> list[tuple[float, Trial]]:
        out = []
        for v in self.values:
            p = self.at(v)
            for d in self.decisions:
                window = {"paper": 0.0}.get(d, p["controller"].stability_window_ms)
                estimate = "debiased" if d == "debiased" else "mean"
                controller = replace(p["controller"], stability_window_ms=window, stability_estimate=estimate)
                methods = [m for m in self.methods if m != "vanilla" or d == self.decisions[0]]
                out += [(v, t) for t in trials(self.trials, self.seed, self.shapes, methods, self.scene, None,
                                               controller, p["sensor"], p["episode"], self.sizes)]
        return out


def key(value: float, r) -> tuple:
    """A trial's identity in a sweep (from a Trial or from its record)."""
    if isinstance(r, dict):
        return (float(value), r["shape"], r["size_index"], r["trial"], r["method"], r.get("decision", "averaged"))
    return (float(value), r.shape, r.size_index, r.trial, r.method, decision_of(r.controller))


def run_sweep(spec: SweepSpec, engine: Engine, journal: Journal, progress: TextIO | None = sys.stderr) -> list[dict]:
    """Run the trials the journal does not hold yet, appending each as it ends; every record of
    the sweep (resumed and new), in the sweep's order. A trial whose call failed twice is
    recorded with its ``error``."""
    todo = spec.todo()
    done = {key(r["value"], r): r for r in journal.records}
    left = [(v, t) for v, t in todo if key(v, t) not in done]
    show = progress_bar(len(todo), len(todo) - len(left), progress) if progress else None
    for n, (i, r, attempts) in enumerate(run_all(engine, run_trial, [t for _, t in left]), len(todo) - len(left) + 1):
        v, t = left[i]
        record = {"value": v, "decision": decision_of(t.controller),
                  **(failed_row(t, r) if isinstance(r, Failure) else r), "attempts": attempts}
        done[key(v, t)] = journal.append(record)
        if show:
            show(n)
    return [done[key(v, t)] for v, t in todo]
