"""The loops' pacing: a fixed rate (:class:`Deadline`), or a robot's sensor rate (:class:`OnSample`);
and the thread a loop runs on (:class:`LoopThread`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class LoopThread:
    """One daemon thread running ``target`` (a loop that goes on while :attr:`running`): started
    once, stopped and joined on :meth:`close`."""

    def __init__(self, target: Callable[[], None], name: str):
        self._target, self._name = target, name
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._running.is_set()

    @property
    def started(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._target, name=self._name, daemon=True)
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None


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


SLACK = 0.05
"""How far past its nominal time (in periods) a tick waits for a sample before it runs on the one
held: 0.25 ms at 200 Hz, so that a lost sample leaves the period at 1.05 periods, not longer
(the thread's wake-up on a loaded machine adds 0.5–1 ms at p90–p99 to a tick that waited out)."""


class OnSample:
    """Call ``wait(period)`` once per iteration: it returns as the robot's next sample arrives, so
    each tick reads a sample the moment it is here, at the sensor's rate and phase rather than a
    clock of this side's (two free-running clocks of one period meet at an arbitrary phase: the
    input is then up to a period old, and their drift makes a tick read one sample twice or skip
    one). ``arrived(timeout_s)`` blocks until a sample newer than the last read is there (its
    arrival time on ``clock``) or the time is up (None).

    A tick's nominal time is one period after the tick before's: its sample's arrival (not when
    the tick woke to it, so that a late wake-up does not push the next deadline out), or its own
    nominal time. It runs on a sample arriving from half a period after the last tick on a new
    sample (a sensor faster than the period does not drive the loop faster than twice its rate;
    a sample just after a late tick is read at once) to ``slack`` periods past its nominal time; with none by then it
    runs on the sample held (the backend counts it, a *late tick*; the watchdog holds or faults by
    the input's age), and the next nominal time is one period after this one's, so that lost
    samples neither stretch the period past ``1 + slack`` periods nor shift the ticks' phase. A
    tick held up beyond a period starts afresh. ``clock`` and ``sleep`` are injected for tests."""

    def __init__(self, arrived: Callable[[float], float | None], slack: float = SLACK,
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        if not 0 <= slack < 0.5:
            raise ValueError(f"a tick's slack past its nominal time must be 0 to half a period, got {slack}")
        self.arrived, self.slack, self.clock, self.sleep = arrived, slack, clock, sleep
        self.reset()

    def reset(self) -> None:
        self.began = self.ticked = self.clock()  # the tick before: its nominal time; the last on a new sample: its time

    def wait(self, period: float) -> None:
        nominal = self.began + period
        earliest = self.ticked + period / 2 - self.clock()
        if earliest > 0:
            self.sleep(earliest)
        arrival = self.arrived(max(0.0, nominal + self.slack * period - self.clock()))
        now = self.clock()
        if now - nominal > period:  # held up beyond a period: afresh
            self.began = self.ticked = now
        elif arrival is None:  # on the sample held, at the nominal phase
            self.began = nominal
        else:  # on the sample's phase (never before the tick before)
            self.began, self.ticked = min(now, max(arrival, self.began)), now
