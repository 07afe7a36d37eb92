"""The engines a study's trials run on: a failed call is retried once and then reported with its
reason, a worker that dies costs only the call it was running, and the same trials give the same
results (all but wall times) on local processes, Dask and Ray, whatever the number of workers."""

import os
import signal
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from reflexviz.studies.engines import Failure, FuturesEngine, LocalPool, open_engine, run_all
from reflexviz.studies.study import run_trial, trials

_calls: dict[int, int] = {}
_lock = threading.Lock()


def _flaky(x: int) -> int:
    """Fails on the first call for 1, on every call for 2."""
    with _lock:
        _calls[x] = _calls.get(x, 0) + 1
        n = _calls[x]
    if x == 2 or (x == 1 and n == 1):
        raise RuntimeError(f"bad luck on {x}")
    return 10 * x


def _die_on_one(x: int) -> int:
    if x == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return 10 * x


def test_run_all_retries_a_failed_call_once_then_reports_why():
    _calls.clear()
    with ThreadPoolExecutor(2) as ex:
        got = {i: (r, n) for i, r, n in run_all(FuturesEngine(ex), _flaky, [0, 1, 2])}
    assert got[0] == (0, 1) and got[1] == (10, 2)
    assert got[2] == (Failure("RuntimeError: bad luck on 2"), 2) and _calls[2] == 2


def test_a_worker_that_dies_twice_on_a_call_costs_that_call_only():
    with LocalPool(1) as pool:
        got = {i: (r, n) for i, r, n in run_all(pool, _die_on_one, [0, 1, 2, 3])}
    assert {i: got[i] for i in (0, 2, 3)} == {0: (0, 1), 2: (20, 1), 3: (30, 1)}
    failure, attempts = got[1]
    assert attempts == 2 and isinstance(failure, Failure)
    assert failure.reason.startswith("worker ") and failure.reason.endswith("died (exit code -9)")


def test_an_address_needs_a_cluster_executor():
    with pytest.raises(ValueError, match="--executor dask or --executor ray"):
        open_engine("local", address="tcp://127.0.0.1:8786")
    with pytest.raises(ValueError, match="at least 1"):
        open_engine("local", workers=0)


def _strip(r: dict) -> dict:
    return {k: v for k, v in r.items() if k != "wall_time_s"}


TODO = [t for t in trials(1, seed=3, shapes=("ellipsoid", "box"), methods=("vanilla", "cfgd")) if t.size_index == 1]


@pytest.fixture(scope="module")
def reference():
    """The trials run one after another in this process."""
    return [_strip(run_trial(t)) for t in TODO]


def _results(engine) -> list[dict]:
    out = [None] * len(TODO)
    with engine:
        for i, r, _ in run_all(engine, run_trial, TODO):
            out[i] = r
    return [_strip(r) for r in out]


def test_a_killed_local_worker_costs_only_its_trial_which_is_retried(reference):
    pool = LocalPool(2)
    got, killed = [None] * len(TODO), None
    with pool:
        for i, r, attempts in run_all(pool, run_trial, TODO):
            got[i] = (_strip(r), attempts)
            if killed is None:  # a result is back: kill a worker in the middle of another trial
                killed, pid = next(iter(pool.running().items()))
                os.kill(pid, signal.SIGKILL)
    assert killed is not None
    assert [g[0] for g in got] == reference
    assert [g[1] for g in got] == [2 if i == killed else 1 for i in range(len(TODO))]


@pytest.mark.parametrize("workers", [1, 2])
def test_local_workers_give_the_same_trials_whatever_their_number(reference, workers):
    assert _results(LocalPool(workers)) == reference


def test_a_dask_cluster_of_two_single_threaded_workers_gives_the_same_trials(reference):
    pytest.importorskip("distributed")
    engine = open_engine("dask", workers=2)
    assert engine.workers == 2
    assert _results(engine) == reference


@pytest.mark.slow
def test_a_local_ray_gives_the_same_trials(reference):
    pytest.importorskip("ray")
    assert _results(open_engine("ray", workers=2)) == reference
