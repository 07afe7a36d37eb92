"""The session's episode log: one file per grasp episode, opened when the episode begins,
written every tick, and closed when the episode is over (into the hold, after a release, a
drop or a fault, a close on nothing or a blocked reach, a stop, a reset, a new grasp, or the
length cap), saying why."""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

from reflexviz.grasp import Phase
from reflexviz.log import EpisodeLog, versions
from reflexviz.runtime.log_writer import LogWriter

HOLD_RECORDED_S = 2.0  # a recording ends this far into the hold (an episode's hold time)
RELEASE_RECORDED_S = 1.0  # … or into the release
FAULT_RECORDED_S = 0.5  # … or after a fault or a drop
MAX_RECORDED_S = 60.0  # and is never longer than this


class Recorder:
    """Writes the episode logs of one session into ``folder`` (None: records nothing)."""

    def __init__(self, folder: Path | None):
        self.folder = folder
        self._writer: LogWriter | None = None  # the logs are written off the control thread
        if folder is not None:
            versions()  # read the packages' metadata now (6 ms each), not in the tick that opens a log
            self._writer = LogWriter()
        self.logs: list[Path] = []
        self.episodes = 0
        self._log: EpisodeLog | None = None
        self._ticks = 0
        self._phase: Phase | None = None  # the recorded episode's mode, the one before it, and since when
        self._before: Phase | None = None
        self._since = 0.0

    @property
    def path(self) -> Path | None:
        """The log being recorded, if any (its path is in :attr:`logs` from the start)."""
        return None if self._log is None else self._log.path

    @property
    def writing(self) -> Path | None:
        """The last log not yet complete on disk: being recorded, or its last records still
        being written (None once every log is whole, and can be read)."""
        unfinished = () if self._writer is None else self._writer.unfinished
        return unfinished[-1] if unfinished else None

    def open(self, header: dict, t: float) -> None:
        """A new episode's log (closing the one before: "new grasp")."""
        self.close("new grasp", t)
        if self.folder is None:
            return
        self.episodes += 1
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path = Path(self.folder) / f"episode-{stamp}-{self.episodes:03d}.jsonl"
        self._log = self._writer.open(path, header)
        self._phase, self._before, self._since, self._ticks = None, None, t, 0
        self.logs.append(path)

    def note(self, event: dict) -> None:
        """An event (a parameter change) in the open log, if one is."""
        if self._log is not None:
            self._writer.event(self._log, event)

    def tick(self, record: dict, phase: Phase, t: float, period: float, outcome: str = "") -> None:
        """One tick of the open log; closes it when the episode is over (``outcome``: how the
        controller's last motion ended, when not as asked)."""
        if self._log is None:
            return
        self._writer.tick(self._log, record)
        self._ticks += 1
        over = self._over(phase, t, period, outcome)
        if over:
            self.close(over, t)

    def close(self, reason: str, t: float) -> None:
        """End the recording, saying why (its last records are written after this returns:
        :attr:`writing`)."""
        if self._log is not None:
            self._writer.event(self._log, {"t": t, "closed": reason})
            self._writer.close(self._log)
            self._log = None

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until every record given so far is on disk (False if that took over ``timeout_s``)."""
        return self._writer is None or self._writer.flush(timeout_s)

    def stop(self) -> None:
        """Wait until every log closed is written, and end the writer (close the recording first)."""
        if self._writer is not None:
            self._writer.stop()

    def _over(self, phase: Phase, t: float, period: float, outcome: str = "") -> str | None:
        """Why the recorded episode is over, if it is: its hold or release has lasted long enough,
        the controller dropped the object, faulted, stopped (released, or a motion's outcome), or
        the recording reached its length cap."""
        if phase is not self._phase:
            self._before, self._phase, self._since = self._phase, phase, t
        lasted = t - self._since
        if phase is Phase.HOLDING and lasted >= HOLD_RECORDED_S:
            return "held"
        if phase is Phase.RELEASING and lasted >= RELEASE_RECORDED_S and not outcome:  # a close on nothing opens to idle
            return "released"
        if phase is Phase.FAULT and lasted >= FAULT_RECORDED_S:
            return "fault"
        if phase is Phase.DROPPED and lasted >= FAULT_RECORDED_S:
            return "dropped"
        if phase is Phase.IDLE:
            return outcome.replace("_", " ") if outcome else "released" if self._before is Phase.RELEASING else "stopped"
        if self._ticks * period >= MAX_RECORDED_S:
            return "length cap"
        return None
