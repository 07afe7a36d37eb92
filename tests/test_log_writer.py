"""The session's episode logs: written off the control thread by one writer, the header built
from what is in memory (a tick that opens a log reads no file)."""

import importlib.metadata
import json
import math
from pathlib import Path

import numpy as np
import pytest

from reflexviz.log import read_log
from reflexviz.runtime.log_writer import LogWriter
from reflexviz.runtime.session import Session


def test_one_writer_writes_each_log_in_order_and_names_those_not_yet_whole(tmp_path):
    writer = LogWriter()
    a, b = writer.open(tmp_path / "a.jsonl", {"format": "x", "n": 1}), writer.open(tmp_path / "b.jsonl", {"n": 2})
    q = np.zeros(3)
    for k in range(100):
        q[0] = k  # the caller reuses its buffer: each tick is copied when queued
        writer.tick(a, {"t": k * 0.005, "q": q})
    writer.event(b, {"closed": "test"})
    writer.close(a)
    assert writer.flush(5.0)
    assert writer.unfinished == (b.path,)  # a closed; b still open
    lines = [json.loads(line) for line in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert lines[0] == {"format": "x", "n": 1} and [t["q"][0] for t in lines[1:]] == list(range(100))
    writer.close(b)
    writer.stop()
    assert writer.unfinished == () and a.closed and b.closed
    assert writer.flush(0.0)  # stopped: everything is written


def test_a_log_that_cannot_be_written_ends_and_the_writer_goes_on(tmp_path):
    writer = LogWriter()
    bad, good = writer.open(tmp_path / "bad.jsonl", {"n": 1}), writer.open(tmp_path / "good.jsonl", {"n": 2})
    bad._f.close()  # as a full disk would: the next write raises
    writer.tick(bad, {"t": 0.0})
    writer.tick(good, {"t": 0.0})
    writer.close(good)
    assert writer.flush(5.0) and writer.unfinished == ()
    writer.stop()
    assert len((tmp_path / "good.jsonl").read_text().splitlines()) == 2


def test_the_tick_that_opens_an_episode_reads_no_file_nor_package_metadata(tmp_path, monkeypatch):
    """The header is built from the loaded scene (its name and hash read once, with it) and the
    versions read when the recorder was made: reading them in the tick took 12–20 ms."""
    s = Session.simulated(record_dir=tmp_path, yaw=math.radians(20))
    try:
        s.tick()

        def refused(*args, **kwargs):
            raise AssertionError("read in the control tick")
        monkeypatch.setattr(Path, "read_bytes", refused)
        monkeypatch.setattr(Path, "read_text", refused)
        monkeypatch.setattr(importlib.metadata, "version", refused)
        s.reach()
        s.tick()
        assert s.recording is not None
        monkeypatch.undo()
        s.tick()
        assert s.flush_logs()
        header, ticks, _ = read_log(s.logs[-1])
        assert header["scene_name"] == "table" and len(header["scene_hash"]) == 64 and header["versions"]["mujoco"]
        assert len(ticks) == 2
    finally:
        s.close()
