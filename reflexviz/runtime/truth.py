"""The loop's observer of the ground truth: after the controller's step and before the physics
advances, it reads the simulator's true contacts at the very state the controller observed.
Episodes and the session log it beside the sensed; the controller never sees it."""

from __future__ import annotations

from collections.abc import Callable

from reflexviz.backends.base import Simulation
from reflexviz.backends.truth import ContactTruth
from reflexviz.runtime.loop import Tick


class TruthObserver:
    """Keeps the latest tick's :class:`ContactTruth` (None before a robot has spoken, and on the
    ticks ``when`` declines: an episode that writes no log reads the truth only in the phases
    its measures use)."""

    def __init__(self, simulation: Simulation, when: Callable[[Tick], bool] | None = None):
        self.simulation, self.when = simulation, when
        self.latest: ContactTruth | None = None

    def __call__(self, tick: Tick) -> None:
        wanted = tick.observation is not None and (self.when is None or self.when(tick))
        self.latest = self.simulation.truth() if wanted else None
