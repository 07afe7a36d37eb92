"""An episode log written on a thread of its own, so that the control thread only queues each
record: encoding a tick and flushing it to disk took 0.14 ms at the median but 4–8 ms at the
worst on a loaded machine, most of a 5 ms period."""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np

from reflexviz.log import EpisodeLog


class BackgroundLog:
    """The records of one :class:`EpisodeLog`, written in the order given; ``close`` waits for the last."""

    def __init__(self, log: EpisodeLog):
        self._log = log
        self._queue: queue.SimpleQueue[tuple[str, dict] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._write, name="reflexviz-log", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self._log.path

    def tick(self, record: dict) -> None:
        """Queue a tick; its arrays are copied (whoever made them may reuse their buffers)."""
        self._queue.put(("tick", {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in record.items()}))

    def event(self, record: dict) -> None:
        self._queue.put(("event", record))

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()

    def _write(self) -> None:
        try:
            while (item := self._queue.get()) is not None:
                kind, record = item
                (self._log.tick if kind == "tick" else self._log.event)(record)
        finally:
            self._log.close()
