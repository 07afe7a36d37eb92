"""Fixed-rate loops: sleep to the next deadline, and drop a backlog instead of bursting."""

from __future__ import annotations

import time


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
