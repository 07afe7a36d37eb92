"""The Python API: `from reflexviz import …` loads what it names when asked, the README's snippet
runs as printed, and an episode's result is typed, frozen and carries its trajectory."""

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import reflexviz

README = Path(__file__).resolve().parents[1] / "README.md"
HEAVY = ("mujoco", "numba", "viser", "pinocchio", "osqp")


def readme_snippet(section: str) -> str:
    """The first ```python block after the heading ``section`` in the README."""
    text = README.read_text()
    start = text.index(f"\n### {section}\n") if f"\n### {section}\n" in text else text.index(f"\n## {section}\n")
    match = re.search(r"```python\n(.*?)```", text[start:], re.S)
    assert match, f"no python block under {section!r}"
    return match.group(1)


def test_import_reflexviz_loads_no_heavy_package():
    code = f"import sys, reflexviz; print(reflexviz.__version__); print([m for m in {HEAVY!r} if m in sys.modules])"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.split("\n")[:2] == [reflexviz.__version__, "[]"], run.stdout


def test_every_exported_name_resolves_to_its_definition():
    for name in reflexviz.__all__:
        assert getattr(reflexviz, name) is not None, name
    from reflexviz.app.app import App
    from reflexviz.runtime.session import Session
    from reflexviz.studies.episode import EpisodeResult, run_episode

    assert (reflexviz.App, reflexviz.Session, reflexviz.run_episode, reflexviz.EpisodeResult) == \
        (App, Session, run_episode, EpisodeResult)
    assert set(reflexviz.__all__) <= set(dir(reflexviz))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        reflexviz.nothing  # noqa: B018


def test_the_package_is_typed():
    assert (Path(reflexviz.__file__).parent / "py.typed").is_file()


def test_the_readme_snippet_runs_and_its_result_is_typed_frozen_and_whole(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(readme_snippet("From Python"), "README.md", "exec"), scope)
    result, traj = scope["result"], scope["traj"]
    # The snippet's own lines (a viser server of an earlier test may say "(viser) Server stopped"
    # on its thread while this one runs).
    printed = [line for line in capsys.readouterr().out.split("\n") if not line.startswith("(viser)")]
    assert printed[0].startswith("lifted ") and result.outcome == "lifted", printed
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.outcome = "dropped"
    assert isinstance(result.steps, int) and isinstance(result.true_angle_at_lift_deg, float)
    assert json.loads(json.dumps(result.as_dict()))["outcome"] == "lifted"
    # The trajectory in memory is the log to_log wrote, tick for tick.
    assert len(traj.t) == result.steps and traj.path is None
    written = reflexviz.Recording.load(tmp_path / "out" / "box.jsonl")
    for name in ("t", "q", "qdot_cmd", "contacts", "angles", "true_angles", "estimated_angles", "object_position"):
        np.testing.assert_array_equal(getattr(written, name), getattr(traj, name), err_msg=name)
    assert written.phase == traj.phase and written.events[-1]["result"]["outcome"] == "lifted"
    # Without a trajectory there is no log to write, and the result says why.
    from reflexviz.studies.episode import EpisodeConfig, run_episode

    bare = run_episode(EpisodeConfig(object="sphere:0.02", offset=(0.0, 0.25, 0.1)), trajectory=False)
    assert bare.trajectory is None and bare.outcome == "closed_on_nothing"
    with pytest.raises(ValueError, match="trajectory=False"):
        bare.to_log(tmp_path / "none.jsonl")
