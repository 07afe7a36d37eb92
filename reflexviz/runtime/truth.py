"""The loop's observer of the ground truth: after the controller's step and before the physics
advances, it reads the simulator's true contacts at the very state the controller observed.
Episodes and the session log it beside the sensed; the controller never sees it."""

from __future__ import annotations

from reflexviz.backends.base import Simulation
from reflexviz.backends.truth import ContactTruth
from reflexviz.runtime.loop import Tick


class TruthObserver:
    """Keeps the latest tick's :class:`ContactTruth` (None before a robot has spoken)."""

    def __init__(self, simulation: Simulation):
        self.simulation = simulation
        self.latest: ContactTruth | None = None

    def __call__(self, tick: Tick) -> None:
        self.latest = self.simulation.truth() if tick.observation is not None else None
