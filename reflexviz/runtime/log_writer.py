"""Episode logs written on a thread of their own, so that the control thread only queues each
record: encoding a tick and flushing it to disk took 0.14 ms at the median but 4–8 ms at the
worst on a loaded machine, most of a 5 ms period. One writer serves every log of a session: a
thread started per log cost the tick that opened it 2 ms (``Thread.start`` waits for the new
thread to run), and joining it at the log's end waited on whatever it had left to write."""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np

from reflexviz.log import EpisodeLog


class LogWriter:
    """Writes the records of :class:`EpisodeLog` files in the order queued. :meth:`open` opens the
    file at once (an error is the caller's); the header, ticks, events and the close are written
    on the writer's thread. :attr:`unfinished` names the logs opened and not yet closed on disk."""

    def __init__(self):
        self._queue: queue.SimpleQueue[tuple[str, EpisodeLog | None, dict | threading.Event | None] | None] = \
            queue.SimpleQueue()
        self._lock = threading.Lock()
        self._unfinished: list[Path] = []
        self._thread = threading.Thread(target=self._write, name="reflexviz-log", daemon=True)
        self._thread.start()

    def open(self, path: Path, head: dict) -> EpisodeLog:
        log = EpisodeLog(path)
        with self._lock:
            self._unfinished.append(log.path)
        self._queue.put(("head", log, head))
        return log

    def tick(self, log: EpisodeLog, record: dict) -> None:
        """Queue a tick; its arrays are copied (whoever made them may reuse their buffers)."""
        self._queue.put(("tick", log, {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in record.items()}))

    def event(self, log: EpisodeLog, record: dict) -> None:
        self._queue.put(("event", log, record))

    def close(self, log: EpisodeLog) -> None:
        """Close ``log`` once what was queued before is written (this returns at once)."""
        self._queue.put(("close", log, None))

    def flush(self, timeout_s: float) -> bool:
        """Wait until what was queued before is written (False if that took over ``timeout_s``;
        True at once once the writer has stopped: it wrote everything before it did)."""
        if not self._thread.is_alive():
            return True
        done = threading.Event()
        self._queue.put(("flush", None, done))
        return done.wait(timeout_s)

    @property
    def unfinished(self) -> tuple[Path, ...]:
        with self._lock:
            return tuple(self._unfinished)

    def stop(self) -> None:
        """Write what is queued (the logs closed in it are closed on disk) and end the thread."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def _write(self) -> None:
        while (item := self._queue.get()) is not None:
            kind, log, record = item
            if kind == "flush":
                record.set()
                continue
            try:
                match kind:
                    case "head":
                        log.header(record)
                    case "tick":
                        log.tick(record)
                    case "event":
                        log.event(record)
                    case "close":
                        log.close()
            except (OSError, ValueError):  # a full disk, a file closed under it: this log ends here
                log.close()
            if kind == "close" or log.closed:
                with self._lock:
                    if log.path in self._unfinished:
                        self._unfinished.remove(log.path)
