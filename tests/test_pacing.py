"""The loops' pacing: a fixed rate drops a backlog and counts it; a robot's sensor paces a tick
on each sample, within half a period and ``latest`` periods of the tick before."""

import threading
import time

import pytest

from reflexviz._pacing import Deadline, OnSample


def test_a_late_loop_catches_up_a_short_lag_and_counts_the_periods_of_a_long_one_it_drops():
    deadline = Deadline(max_lag=0.1)
    deadline.wait(0.01)
    time.sleep(0.05)  # 50 ms late: caught up (the next iterations run at once), nothing dropped
    deadline.wait(0.01)
    assert deadline.dropped == 0
    deadline.reset()
    time.sleep(0.25)  # a stall of 250 ms: beyond the lag allowed, about 24 periods never run
    deadline.wait(0.01)
    assert 20 <= deadline.dropped <= 30
    start = time.perf_counter()
    deadline.wait(0.01)  # started afresh: the next period is waited for again
    assert time.perf_counter() - start >= 0.005


class Samples:
    """A sensor stand-in: ``arrive()`` delivers a sample; ``wait`` is what a backend offers."""

    def __init__(self):
        self.new = threading.Event()
        self.timeouts: list[float] = []
        self.late = 0  # waits that ran out

    def arrive(self) -> None:
        self.new.set()

    def wait(self, timeout_s: float) -> bool:
        self.timeouts.append(timeout_s)
        arrived = self.new.wait(timeout_s)
        self.new.clear()  # the tick reads it
        self.late += not arrived
        return arrived


def test_a_tick_runs_as_its_sample_arrives_not_on_a_clock_of_its_own():
    samples, period = Samples(), 0.05
    pace = OnSample(samples.wait, latest=1.5)
    timer = threading.Timer(0.04, samples.arrive)  # the sensor's phase: 40 ms into a 50 ms period
    start = time.perf_counter()
    timer.start()
    pace.wait(period)
    waited = time.perf_counter() - start
    assert 0.04 <= waited < 0.075  # at the sample, before the wait would have run out
    assert samples.late == 0
    timer.join()


def test_no_sooner_than_half_a_period_and_no_later_than_latest_without_a_sample():
    samples, period = Samples(), 0.04
    pace = OnSample(samples.wait, latest=1.5)
    samples.arrive()  # already there: a sensor faster than the period waits for half of it
    start = time.perf_counter()
    pace.wait(period)
    assert time.perf_counter() - start >= period / 2 and samples.late == 0
    start = time.perf_counter()
    pace.wait(period)  # none arrives: the tick runs 1.5 periods after the one before, late
    assert time.perf_counter() - start >= 1.5 * period - 1e-3
    assert samples.late == 1
    assert samples.timeouts[-1] <= 1.5 * period


def test_the_latest_tick_must_leave_room_for_the_earliest():
    with pytest.raises(ValueError, match="half a period"):
        OnSample(lambda _t: True, latest=0.25)
