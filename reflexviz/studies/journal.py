"""A run's journal, ``DIR/trials.jsonl``: a header line naming the run, then one line per
finished trial, appended and flushed as the trial ends. A killed run loses only the trials in
flight (a line cut short by the kill is dropped on reading), and a resumed run carries on from
the lines already there."""

from __future__ import annotations

import json
from pathlib import Path

HEADER = "reflexviz_journal"
VERSION = 1


class Journal:
    """Open ``path`` for a run named by ``header`` (a JSON object). A new journal starts with that
    header; with ``resume``, an existing one must carry the same header and its records are read
    back into :attr:`records`; without, one that holds records is refused (ValueError)."""

    def __init__(self, path: Path, header: dict, resume: bool = False):
        self.path = Path(path)
        self.records: list[dict] = []
        header = json.loads(json.dumps(header))  # as it reads back: tuples become lists
        exists = self.path.is_file() and b"\n" in self.path.read_bytes()[:1 << 20]
        if exists and not resume:
            if read_journal(self.path)[1]:
                raise ValueError(f"{self.path} holds trials: pass --resume to carry on from it, or choose another --out")
            exists = False  # a header alone: nothing to lose
        if exists:
            theirs, self.records, good = read_journal(self.path)
            if theirs != header:
                changed = sorted(k for k in {*theirs, *header} if theirs.get(k) != header.get(k))
                raise ValueError(f"{self.path} holds another run (a different {', '.join(changed)}); "
                                 "resume it with the same options or choose another --out")
            with self.path.open("r+b") as f:  # drop a line the last run was killed in the middle of
                f.truncate(good)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("a" if exists else "w")
        if not exists:
            self._write({HEADER: VERSION, **header})

    def _write(self, obj: dict) -> None:
        self._file.write(json.dumps(obj) + "\n")
        self._file.flush()

    def append(self, record: dict) -> dict:
        """Write one finished trial (flushed at once); the record as a resumed run reads it back."""
        record = json.loads(json.dumps(record))
        self._write(record)
        self.records.append(record)
        return record

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "Journal":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_journal(path: Path) -> tuple[dict, list[dict], int]:
    """(header, records, bytes up to the end of the last whole line). Only the last line may be
    cut short (the run was killed while writing it); a bad line before it is an error."""
    data = Path(path).read_bytes()
    lines = data.split(b"\n")
    header, records, good = None, [], 0
    for n, line in enumerate(lines, 1):
        whole = n < len(lines)  # the piece after the last newline is unfinished
        try:
            obj = json.loads(line) if whole else None
        except json.JSONDecodeError:
            if n < len(lines) - 1:
                raise ValueError(f"{path}:{n}: not a JSON line; the journal is damaged") from None
            obj = None
        if obj is None:
            break
        if header is None:
            if not isinstance(obj, dict) or obj.get(HEADER) != VERSION:
                raise ValueError(f"{path}: not a reflexviz journal (its first line has no {HEADER!r}: {VERSION})")
            header = {k: v for k, v in obj.items() if k != HEADER}
        else:
            records.append(obj)
        good += len(line) + 1
    if header is None:
        raise ValueError(f"{path}: not a reflexviz journal (no header line)")
    return header, records, good
