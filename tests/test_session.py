"""The session's one request queue: requests from any thread are applied in order inside the
tick, none lost, none replacing another."""

import threading
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from reflexviz.grasp import Phase
from reflexviz.runtime.session import Session


@pytest.fixture
def session():
    s = Session.simulated(record_dir=None)
    yield s
    s.close()


def test_a_drag_and_a_grasp_in_one_tick_both_take_effect_in_order(session):
    palm = session.frame.palm
    target = pin.SE3(palm.rotation, palm.translation + np.array([0.0, 0.0, 0.02]))
    session.move_palm(target)
    session.grasp()
    frame = session.tick()
    assert frame.phase is Phase.CLOSING  # the drag did not replace the grasp
    names = [a.what for a in session.journal]
    assert names == ["MovePalm", "new episode", "Grasp"]
    session.stop()
    session.tick()
    session.grasp()
    session.move_palm(target)  # a drag after the grasp: applied (ignored outside idle), the grasp stands
    assert session.tick().phase is Phase.CLOSING
    assert [a.what for a in session.journal][-3:] == ["new episode", "Grasp", "MovePalm"]


def test_requests_from_many_threads_are_all_applied_in_each_threads_order(session):
    """Drags, parameter changes, grasps and resets fired at once from four threads while
    the control thread ticks: every request is applied exactly once, each thread's in order."""
    n = 20  # 4 threads' requests (some queue two items) fit the journal
    issued: dict[int, list[int]] = {}
    start = threading.Barrier(5)
    palm = session.frame.palm

    def drags(k: int) -> None:
        start.wait()
        issued[k] = [session.move_palm(pin.SE3(palm.rotation, palm.translation + [0, 0, 1e-4 * i])) for i in range(n)]

    def params(k: int) -> None:
        start.wait()
        issued[k] = [session.set_params(replace(session.params, closing_speed=0.01 + 1e-4 * i)) for i in range(n)]

    def grasps(k: int) -> None:
        start.wait()
        issued[k] = [session.grasp() if i % 2 == 0 else session.reset() for i in range(n)]

    def objects(k: int) -> None:
        start.wait()
        issued[k] = [session.set_object(np.array([0.5, 0.0, 0.05]) + [1e-4 * i, 0, 0]) for i in range(n)]

    threads = [threading.Thread(target=f, args=(k,)) for k, f in enumerate((drags, params, grasps, objects))]
    for t in threads:
        t.start()
    start.wait()
    while any(t.is_alive() for t in threads):
        session.tick()
    for t in threads:
        t.join()
    session.tick()
    applied = [a.seq for a in session.journal if a.seq > 0]
    assert applied == sorted(applied), "requests were applied out of queue order"
    assert len(set(applied)) == len(applied), "a request was applied twice"
    done = set(applied)
    for k in range(4):
        assert all(seq in done for seq in issued[k]), f"thread {k} lost a request"
        assert issued[k] == sorted(issued[k])
    set_params = [a for a in session.journal if a.what == "SetParams"]
    assert len(set_params) == n
    assert session.controller.params.closing_speed == pytest.approx(0.01 + 1e-4 * (n - 1))
    assert not any(a.error for a in session.journal)


def test_a_reset_drops_the_requests_queued_before_it_and_keeps_those_after(session):
    session.grasp()
    session.reset()
    session.lift()
    frame = session.tick()
    assert frame.phase is Phase.LIFTING  # the lift after the reset went to the new controller
    assert [a.what for a in session.journal] == ["new episode", "Grasp", "reset", "Lift"]
