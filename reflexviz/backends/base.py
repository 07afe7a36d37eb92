"""The interface every backend implements; the controller cannot tell them apart."""

from __future__ import annotations

from typing import Protocol

from reflexviz.control.signals import Command, Observation


class Backend(Protocol):
    control_period: float
    """Seconds between observations (1 / tactile rate)."""

    def observe(self) -> Observation:
        """The latest state and tactile readings."""
        ...

    def apply(self, command: Command) -> None:
        """Send desired joint velocities; they hold until the next command."""
        ...

    def advance(self) -> None:
        """Let one control period pass (simulated time in simulation, a wait on hardware)."""
        ...
