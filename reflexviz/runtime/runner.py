"""The runner: the thread that ticks a session's loop in real time — its pacing, pause and single step.

The tick itself (requests, watchdog, the loop, the frame) is the session's; the runner only
decides when one runs. While paused it runs none (Step one tick runs one) and says so
(:attr:`Runner.holding`); a tick that raises pauses it, after ``on_error`` has stopped the robot.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from reflexviz._pacing import LoopThread
from reflexviz._realtime import prioritise


class Runner:
    """Calls ``tick()`` once per ``period`` on a thread of its own, paced by ``pace`` (a
    :class:`~reflexviz._pacing.Deadline` or :class:`~reflexviz._pacing.OnSample`)."""

    def __init__(self, tick: Callable[[], object], period: float, pace, on_error: Callable[[Exception], None],
                 priority: int = 0):
        self._tick, self.period, self.pace, self._on_error = tick, period, pace, on_error
        self.priority = priority  # SCHED_FIFO while a real robot's period runs (0: normal scheduling)
        self.scheduling = "not started"
        self._paused = False
        self._single_steps = 0
        self.held_rounds = 0
        """Times the paused thread looked for a Step or a resume and ran no tick, in total."""
        self._holding = threading.Event()
        self._thread = LoopThread(self._run, "reflexviz-control")

    @property
    def paused(self) -> bool:
        return self._paused

    @paused.setter
    def paused(self, paused: bool) -> None:
        self._paused = bool(paused)

    def step_once(self) -> None:
        """One tick while paused."""
        self._single_steps += 1

    @property
    def holding(self) -> bool:
        """The thread is paused between ticks (no tick under way, none will run until Step or resume)."""
        return self._holding.is_set()

    def _run(self) -> None:
        self.scheduling = prioritise(self.priority)
        pace = self.pace
        while self._thread.running:
            if self._paused and self._single_steps == 0:
                self._holding.set()  # requests wait for the next tick (Step one tick, or resume)
                time.sleep(0.01)
                pace.reset()
                self.held_rounds += 1
                continue
            self._holding.clear()
            if self._single_steps:
                self._single_steps -= 1
            try:
                self._tick()
                pace.wait(self.period)
            except Exception as e:  # never let the loop die silently: stop the robot, report
                self._on_error(e)
                self._paused = True

    @property
    def started(self) -> bool:
        return self._thread.started

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._thread.close()
