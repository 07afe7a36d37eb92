"""The session's one request queue: numbered as they come from any thread, taken in order by the
control thread inside its tick, and journalled as applied (or refused, and why)."""

from __future__ import annotations

import itertools
import threading
from collections import deque
from dataclasses import dataclass
from typing import Generic, TypeVar

JOURNAL = 200  # applied requests remembered

T = TypeVar("T")


@dataclass(frozen=True)
class Applied:
    """One request as the control thread applied it: its queue number, the tick, what it was."""

    seq: int
    tick: int
    what: str
    error: str = ""


class RequestQueue(Generic[T]):
    """Requests in order, none lost, none replacing another; each numbered as it is put."""

    def __init__(self):
        self._items: deque[tuple[int, T]] = deque()
        self._lock = threading.Lock()  # guards the items and the numbering
        self._seq = itertools.count(1)
        self.journal: deque[Applied] = deque(maxlen=JOURNAL)

    def number(self) -> int:
        """The next number, for a request applied at once (the safety actions' fast path)."""
        with self._lock:
            return next(self._seq)

    def put(self, item: T) -> int:
        with self._lock:
            seq = next(self._seq)
            self._items.append((seq, item))
        return seq

    def take(self) -> tuple[int, T] | None:
        """The oldest request, or None when there is none."""
        with self._lock:
            return self._items.popleft() if self._items else None

    def applied(self, seq: int, tick: int, what: str, error: str = "") -> None:
        self.journal.append(Applied(seq, tick, what, error))
