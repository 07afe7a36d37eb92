"""The loops' pacing: a fixed rate (:class:`Deadline`), or a robot's sensor rate (:class:`OnSample`)."""

from __future__ import annotations

import time
from collections.abc import Callable


class Deadline:
    """Call ``wait(period)`` once per iteration; a loop more than ``max_lag`` s late starts afresh."""

    def __init__(self, max_lag: float):
        self.max_lag = max_lag
        self.dropped = 0
        """Periods dropped with a backlog, in total (their iterations never ran)."""
        self.reset()

    def reset(self) -> None:
        self.next = time.perf_counter()

    def wait(self, period: float) -> None:
        self.next += period
        delay = self.next - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        elif delay < -self.max_lag:
            self.dropped += int(-delay // period)
            self.reset()


class OnSample:
    """Call ``wait(period)`` once per iteration: it returns as the robot's next sample arrives, so
    each tick reads a sample the moment it is here, at the sensor's rate and phase rather than a
    clock of this side's (two free-running clocks of one period meet at an arbitrary phase: the
    input is then up to a period old, and their drift makes a tick read one sample twice or skip
    one). ``arrived(timeout_s)`` blocks until a sample newer than the last read is there (True) or
    the time is up (False). Not sooner than ``period / 2`` after the iteration before (a sensor
    faster than the period does not drive the loop faster than twice its rate), not later than
    ``latest`` (in periods) after it: with no sample the tick still runs, and holds or faults by
    the input's age."""

    def __init__(self, arrived: Callable[[float], bool], latest: float):
        if not latest >= 0.5:
            raise ValueError(f"a tick's latest time must be at least half a period after the last, got {latest}")
        self.arrived, self.latest = arrived, latest
        self.reset()

    def reset(self) -> None:
        self.began = time.perf_counter()

    def wait(self, period: float) -> None:
        earliest = self.began + period / 2 - time.perf_counter()
        if earliest > 0:
            time.sleep(earliest)
        self.arrived(max(0.0, self.began + self.latest * period - time.perf_counter()))  # False: the tick runs late
        self.reset()
