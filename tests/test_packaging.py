import tomllib
from pathlib import Path

import setuptools

from reflexviz._data import scenes_dir, static_dir

ROOT = Path(__file__).resolve().parent.parent


def test_every_subpackage_is_listed_for_installation():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"reflexviz." + p if p != "reflexviz" else p for p in setuptools.find_packages(str(ROOT / "reflexviz"))}
    found = {p.replace("reflexviz.reflexviz", "reflexviz") for p in found} | {"reflexviz"}
    assert found <= listed, found - listed


def test_scene_and_static_files_are_found():
    assert (scenes_dir() / "table.toml").is_file()
    assert (scenes_dir() / "gen3_two_finger_hand.xml").is_file()
    assert static_dir().is_dir()


def test_a_wheel_carries_scenes_and_static(tmp_path):
    import subprocess
    import sys
    import zipfile

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                   check=True)
    names = zipfile.ZipFile(next(tmp_path.glob("*.whl"))).namelist()
    assert "reflexviz/scenes/table.toml" in names
    assert "reflexviz/scenes/gen3_two_finger_hand.xml" in names
    assert any(n.startswith("reflexviz/static/") for n in names)
