"""The control loop's pacing: a backlog is dropped, and the dropped periods are counted."""

import time

from reflexviz._pacing import Deadline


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
