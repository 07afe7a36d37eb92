"""Where a study's trials run: local worker processes, a Dask or a Ray cluster, or any
``concurrent.futures`` executor — one interface, results back as each call ends.

An :class:`Engine` takes calls ``fn(arg)`` under a key and reports each finished call as
``(key, ok, value)``: the return value, or why it failed (an exception, or its worker dying).
:func:`run_all` retries a failed call once and then reports it as a :class:`Failure`, so a worker
that dies costs only the call it was running. The engines never retry on their own (Dask's
``allowed-failures`` is 0 on the clusters made here, Ray's ``max_retries`` 0), so a call runs at
most twice whatever the engine.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any, Literal

Kind = Literal["local", "dask", "ray"]
KINDS: tuple[Kind, ...] = ("local", "dask", "ray")
Finished = tuple[int, bool, Any]
"""(key, ok, the call's value or, if not ok, the reason it failed)."""


@dataclass(frozen=True)
class Failure:
    """A call that failed on both attempts; ``reason`` is the last attempt's."""

    reason: str


def _reason(e: BaseException) -> str:
    return f"{type(e).__name__}: {e}"


class Engine(ABC):
    """Runs calls on its workers; :meth:`finished` blocks until at least one has ended."""

    name: str
    workers: int

    @abstractmethod
    def submit(self, key: int, fn: Callable[[Any], Any], arg: Any) -> None: ...

    @abstractmethod
    def finished(self) -> list[Finished]: ...

    def close(self) -> None:
        """Stop the workers (calls still running are lost)."""

    def __enter__(self) -> "Engine":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def run_all(engine: Engine, fn: Callable[[Any], Any], args: Sequence[Any], retries: int = 1
            ) -> Iterator[tuple[int, Any, int]]:
    """``(index, fn(args[index]) or a Failure, attempts)`` for every arg, in the order they end."""
    attempts = dict.fromkeys(range(len(args)), 1)
    for i, a in enumerate(args):
        engine.submit(i, fn, a)
    left = len(args)
    while left:
        for i, ok, value in engine.finished():
            if not ok and attempts[i] <= retries:
                attempts[i] += 1
                engine.submit(i, fn, args[i])
                continue
            left -= 1
            yield i, (value if ok else Failure(value)), attempts[i]


def _serve(conn: Connection) -> None:
    """A local worker: run the calls the pool sends until it sends None or goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the pool's to handle; it stops us
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        fn, arg = job
        try:
            out = (True, fn(arg))
        except Exception as e:  # reported to the pool as this call's failure; the worker lives on
            out = (False, _reason(e))
        conn.send(out)


class LocalPool(Engine):
    """Worker processes on this machine, one call each at a time, so that a worker's death is
    charged to its own call only; a dead worker is replaced. Workers fork from a server that has
    imported the study (multiprocessing's forkserver: safe beside threads, and starting a worker
    costs no import); as with any such pool, a script that starts one keeps its work under
    ``if __name__ == "__main__":``, since each worker imports the main module."""

    name = "local"

    def __init__(self, workers: int | None = None, preload: Sequence[str] = ("reflexviz.studies.study",)):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.workers = workers or os.cpu_count() or 1
        self._ctx = mp.get_context("forkserver")
        self._ctx.set_forkserver_preload(list(preload))
        self._idle: list[tuple[mp.process.BaseProcess, Connection]] = []
        self._busy: dict[Connection, tuple[mp.process.BaseProcess, int]] = {}
        self._pending: deque[tuple[int, Callable, Any]] = deque()
        self._started = 0

    def _spawn(self) -> tuple[mp.process.BaseProcess, Connection]:
        ours, theirs = self._ctx.Pipe()
        process = self._ctx.Process(target=_serve, args=(theirs,), daemon=True, name=f"reflexviz-worker-{self._started}")
        process.start()
        theirs.close()
        self._started += 1
        return process, ours

    def _dispatch(self) -> None:
        while self._pending and (self._idle or len(self._busy) < self.workers):
            process, conn = self._idle.pop() if self._idle else self._spawn()
            key, fn, arg = self._pending[0]
            try:
                conn.send((fn, arg))
            except OSError:  # it died while idle: start another
                conn.close()
                process.join(5)
                continue
            self._pending.popleft()
            self._busy[conn] = (process, key)

    def submit(self, key: int, fn: Callable[[Any], Any], arg: Any) -> None:
        self._pending.append((key, fn, arg))
        self._dispatch()

    def running(self) -> dict[int, int]:
        """The key of each call in flight and the pid of the worker running it."""
        return {key: process.pid for process, key in self._busy.values()}

    def finished(self) -> list[Finished]:
        if not self._busy:
            raise RuntimeError("nothing is running")
        sentinels = {process.sentinel: conn for conn, (process, _) in self._busy.items()}
        out = []
        ready = set(wait([*self._busy, *sentinels]))
        for conn in {c for c in ready if isinstance(c, Connection)} | {sentinels[s] for s in ready if s in sentinels}:
            process, key = self._busy.pop(conn)
            try:
                if not conn.poll():  # the process ended without answering
                    raise EOFError
                ok, value = conn.recv()
            except (EOFError, OSError):
                process.join(5)
                conn.close()
                out.append((key, False, f"worker {process.pid} died (exit code {process.exitcode})"))
                continue
            if process.is_alive():
                self._idle.append((process, conn))
            out.append((key, ok, value))
        self._dispatch()
        return out

    def close(self) -> None:
        self._pending.clear()
        for process, conn in self._idle:
            try:
                conn.send(None)
            except OSError:  # it has gone already
                pass
            conn.close()
        for conn, (process, _) in self._busy.items():
            process.kill()
            conn.close()
        for process, _ in self._idle:
            process.join(5)
        for process, _ in self._busy.values():
            process.join(5)
        self._idle, self._busy = [], {}


class FuturesEngine(Engine):
    """Any ``concurrent.futures`` executor (threads, say, to run trials in this process)."""

    name = "futures"

    def __init__(self, executor: Executor, workers: int = 1):
        self.executor, self.workers = executor, workers
        self._keys: dict[Future, int] = {}

    def submit(self, key: int, fn: Callable[[Any], Any], arg: Any) -> None:
        self._keys[self.executor.submit(fn, arg)] = key

    def finished(self) -> list[Finished]:
        done, _ = wait_futures(list(self._keys), return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            key = self._keys.pop(f)
            e = f.exception()
            out.append((key, True, f.result()) if e is None else (key, False, _reason(e)))
        return out


class DaskEngine(Engine):
    """A Dask distributed cluster: the scheduler at ``address``, or a LocalCluster of ``workers``
    single-threaded worker processes on this machine."""

    name = "dask"

    def __init__(self, workers: int | None = None, address: str | None = None):
        try:
            import dask
            from distributed import Client, LocalCluster, as_completed
        except ImportError:
            raise ValueError("the dask executor needs dask.distributed: pip install 'reflexviz[dask]'") from None
        self._cluster = None
        try:
            if address:
                self.client = Client(address, timeout="10s")
            else:
                with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
                    self._cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                                 processes=True, dashboard_address=None, silence_logs=logging.ERROR)
                self.client = Client(self._cluster)
        except OSError as e:  # no scheduler there, or it did not answer in time
            raise ValueError(f"cannot reach the Dask scheduler at {address}: {e}") from None
        self.workers = sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values())
        self._keys: dict[Any, int] = {}
        self._done = as_completed()

    def submit(self, key: int, fn: Callable[[Any], Any], arg: Any) -> None:
        future = self.client.submit(fn, arg, pure=False)
        self._keys[future] = key
        self._done.add(future)

    def finished(self) -> list[Finished]:
        out = []
        for future in self._done.next_batch(block=True):
            key = self._keys.pop(future)
            if future.status == "finished":
                out.append((key, True, future.result()))
            else:
                out.append((key, False, _reason(future.exception())))
            future.release()
        return out

    def close(self) -> None:
        for future in self._keys:
            future.cancel()
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()


def _call(fn: Callable[[Any], Any], arg: Any) -> Any:
    return fn(arg)


class RayEngine(Engine):
    """A Ray cluster: the one at ``address``, or a local one of ``workers`` CPUs."""

    name = "ray"

    def __init__(self, workers: int | None = None, address: str | None = None):
        try:
            import ray
        except ImportError:
            raise ValueError("the ray executor needs ray: pip install 'reflexviz[ray]'") from None
        self._ray = ray
        options = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
        try:
            if address:
                ray.init(address=address, **options)
            else:
                ray.init(num_cpus=workers or os.cpu_count() or 1, **options)
        except (ConnectionError, RuntimeError) as e:
            raise ValueError(f"cannot start or reach Ray{f' at {address}' if address else ''}: {e}") from None
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_call)
        self._keys: dict[Any, int] = {}

    def submit(self, key: int, fn: Callable[[Any], Any], arg: Any) -> None:
        self._keys[self._remote.remote(fn, arg)] = key

    def finished(self) -> list[Finished]:
        ray = self._ray
        refs = list(self._keys)
        ready, _ = ray.wait(refs, num_returns=1)
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=0) if len(refs) > 1 else (ready, None)
        out = []
        for ref in ready:
            key = self._keys.pop(ref)
            try:
                out.append((key, True, ray.get(ref)))
            except ray.exceptions.RayError as e:  # a task's own exception is its cause
                cause = getattr(e, "cause", None)
                out.append((key, False, _reason(cause if isinstance(cause, Exception) else e)))
        return out

    def close(self) -> None:
        for ref in self._keys:
            self._ray.cancel(ref, force=True)
        self._ray.shutdown()


def open_engine(kind: Kind = "local", workers: int | None = None, address: str | None = None) -> Engine:
    """The engine named ``kind``; ValueError (with what to do) if it cannot start."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be at least 1, got {workers}")
    if kind == "local":
        if address:
            raise ValueError("--address names a cluster: use it with --executor dask or --executor ray")
        return LocalPool(workers)
    if kind == "dask":
        return DaskEngine(workers, address)
    if kind == "ray":
        return RayEngine(workers, address)
    raise ValueError(f"unknown executor {kind!r}; expected one of {', '.join(KINDS)}")
