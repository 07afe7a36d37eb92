"""The loops' pacing: a fixed rate drops a backlog and counts it; a robot's sensor paces a tick
on each sample, from half a period after the tick before to a twentieth of a period past its
nominal time (the sensor on an injected clock: no timed assertions)."""

import time

import numpy as np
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


class Sensor:
    """A robot's sensor on an injected clock: samples arrive at the given times; ``arrived`` is what
    a backend offers the pacing (a sample newer than the last a tick took, or the time up), ``take``
    what a tick does."""

    def __init__(self, arrivals, wake: float = 0.0):
        self.now, self.wake = 0.0, wake  # wake: how late the waiting thread runs after its wait ends
        self.arrivals = sorted(arrivals)
        self.taken = 0  # arrivals a tick has taken (those before it, read or skipped)

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s

    def arrived(self, timeout_s: float) -> float | None:
        if self.taken < len(self.arrivals) and self.arrivals[self.taken] <= self.now + timeout_s:
            self.now = max(self.now, self.arrivals[self.taken])
            newest = max(a for a in self.arrivals[self.taken:] if a <= self.now)
            self.now += self.wake
            return newest
        self.now += timeout_s + self.wake
        return None

    def take(self) -> bool:
        """A tick: True if it read a new sample."""
        before = self.taken
        while self.taken < len(self.arrivals) and self.arrivals[self.taken] <= self.now:
            self.taken += 1
        return self.taken > before

    def ticks(self, period: float, n: int):
        """The times of ``n`` ticks and whether each read a new sample."""
        pace = OnSample(self.arrived, clock=self.clock, sleep=self.sleep)
        out = []
        for _ in range(n):
            pace.wait(period)
            out.append((self.now, self.take()))
        return pace, np.array(out)


P = 0.005


def test_a_tick_runs_as_its_sample_arrives_not_on_a_clock_of_its_own():
    sensor = Sensor([0.004])  # the sensor's phase: 4 ms into a 5 ms period
    _, ticks = sensor.ticks(P, 1)
    assert ticks[0, 0] == pytest.approx(0.004) and ticks[0, 1]


def test_no_sooner_than_half_a_period_after_the_last_tick_on_a_new_sample():
    sensor = Sensor([0.0, 0.001, 0.002])  # a sensor faster than the period: already there
    _, ticks = sensor.ticks(P, 1)
    assert ticks[0, 0] == pytest.approx(P / 2) and ticks[0, 1]


def test_a_lost_sample_runs_the_tick_a_twentieth_of_a_period_late_on_the_one_held_at_the_sensors_phase():
    sensor = Sensor([0.010, 0.0152])  # the samples of 5 ms lost (and the next, 10 ms, on time)
    _, ticks = sensor.ticks(P, 4)
    # 5.25 ms on the held sample; 10 ms on its own; 15.2 ms on its (0.2 ms later than nominal);
    # none at 20 ms: 20.45 ms, a twentieth past the nominal time 20.2 ms
    assert ticks[:, 0] == pytest.approx([0.00525, 0.010, 0.0152, 0.02045])
    assert list(ticks[:, 1]) == [False, True, True, False]


def test_a_late_wake_up_does_not_push_the_next_deadline_out():
    _, ticks = Sensor([0.004], wake=0.0003).ticks(P, 3)  # the thread runs 0.3 ms after each wait ends
    # on the sample at 4.3 ms; held at 9.55 (its deadline 9.25 from the sample's arrival, not its wake-up), 14.55
    assert ticks[:, 0] == pytest.approx([0.0043, 0.00955, 0.01455])


def test_a_sample_just_after_a_late_tick_is_read_at_once():
    _, ticks = Sensor([0.0053, 0.0101]).ticks(P, 3)  # 0.05 ms after the deadline
    assert ticks[:, 0] == pytest.approx([0.00525, 0.0053, 0.0101]) and list(ticks[:, 1]) == [False, True, True]


def test_a_silent_link_ticks_once_a_period_on_the_held_sample_never_later():
    _, ticks = Sensor([]).ticks(P, 5)
    assert ticks[:, 0] == pytest.approx([0.00525, 0.01025, 0.01525, 0.02025, 0.02525])


def test_a_tick_held_up_beyond_a_period_starts_afresh():
    sensor = Sensor([])
    pace = OnSample(sensor.arrived, clock=sensor.clock, sleep=sensor.sleep)
    sensor.now = 0.030  # the tick took 30 ms (the machine stalled)
    pace.wait(P)
    assert sensor.now == pytest.approx(0.030) and pace.began == pace.ticked == pytest.approx(0.030)
    pace.wait(P)
    assert sensor.now == pytest.approx(0.03525)


def test_at_ten_ms_of_jitter_and_five_percent_loss_no_period_exceeds_a_twentieth_past_one():
    rng = np.random.default_rng(0)
    sent = np.arange(4000) * P  # 20 s of a 200 Hz sensor, each sample lost with 5 %, delayed 0–10 ms
    arrivals = (sent + rng.uniform(0, 0.010, sent.size))[rng.random(sent.size) >= 0.05]
    # the backend keeps a sample only if it is newer than any before it (else superseded)
    order = np.argsort(arrivals)  # the kept samples, in sending order, taken in arrival order
    fresh = arrivals[order][np.diff(np.maximum.accumulate(order), prepend=-1) > 0]
    _, ticks = Sensor(fresh).ticks(P, 3500)
    period = np.diff(ticks[:, 0])
    assert period.max() <= 1.05 * P + 1e-9
    assert np.diff(ticks[ticks[:, 1] == 1, 0]).min() >= P / 2 - 1e-9  # new samples drive it at most at twice the rate
    # the late ticks on a held sample come on top of the sensor's rate (a sample just after one
    # runs a tick half a period after it): 3.7 ms at the mean here, 61 % of the ticks on a new sample
    assert 0.7 * P < period.mean() < P and ticks[:, 1].mean() > 0.55


def test_the_slack_must_leave_room_for_the_earliest_tick():
    with pytest.raises(ValueError, match="half a period"):
        OnSample(lambda _t: 0.0, slack=0.5)
