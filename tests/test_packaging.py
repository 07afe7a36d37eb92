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
    assert "reflexviz/py.typed" in names  # the package is typed
    wheel = zipfile.ZipFile(next(tmp_path.glob("*.whl")))
    entry_points = wheel.read(next(n for n in names if n.endswith(".dist-info/entry_points.txt"))).decode()
    assert "[pytest11]" in entry_points and "reflexviz = reflexviz.testing" in entry_points  # the pytest plugin


OPTIONAL = {"pytest": "reflexviz.testing is pytest's plugin: pytest imports it"}
DISTRIBUTION = {"pinocchio": "pin", "coal": "coal", "ray": "ray"}  # modules whose distribution has another name


def _requirement_names(requirements: list[str]) -> set[str]:
    """The distributions named, with those an extra in brackets brings (dask[distributed]: distributed)."""
    import re

    names = set()
    for r in requirements:
        names.add(re.split(r"[\s<>=!~\[;]", r, maxsplit=1)[0].lower())
        names |= {e.strip().lower() for e in re.findall(r"\[([^\]]*)\]", r)[0].split(",")} if "[" in r else set()
    return names


def test_every_package_the_code_imports_is_declared():
    """Each third-party module imported anywhere in reflexviz/ belongs to a distribution named in
    the dependencies (or, for the clusters', the benchmark's and the tests' code, in an extra)."""
    import ast
    import importlib.metadata as md
    import sys

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    required = _requirement_names(project["dependencies"])
    extras = set().union(*(_requirement_names(v) for v in project["optional-dependencies"].values()))
    modules = set()
    for path in (ROOT / "reflexviz").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                modules |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                modules.add(node.module.split(".")[0])
    third = sorted(m for m in modules if m not in sys.stdlib_module_names and m != "reflexviz" and m not in OPTIONAL)
    where = md.packages_distributions()
    undeclared = []
    for m in third:
        names = {d.lower() for d in where.get(m, [])} | ({DISTRIBUTION[m]} if m in DISTRIBUTION else set())
        assert names, f"{m}: imported, but no installed distribution provides it"
        if not names & (required | extras):
            undeclared.append(f"{m} ({', '.join(sorted(names))})")
    assert not undeclared, f"imported but not declared in pyproject.toml: {undeclared}"
    assert {"rich", "websockets", "tqdm", "mcap", "foxglove-sdk"} <= required


def test_the_viser_internals_the_app_patches_are_where_it_patches_them():
    """app/access.py reroutes viser's one websockets serve call, app/script.py runs a gizmo's
    callbacks where on_update keeps them: if a viser release moves either, this fails first
    (viser is bounded above the version tested, in pyproject.toml)."""
    import viser
    import viser.infra._infra as viser_infra
    import websockets.asyncio.server

    from reflexviz.app.access import _Seen, _install

    assert isinstance(viser_infra.websockets, _Seen) or viser_infra.websockets is websockets, \
        "viser's server no longer imports websockets as a module of its own"
    _install()
    assert viser_infra.websockets.asyncio.server.serve.__name__ == "_serve", "the origin check is not on viser's serve"
    import inspect

    assert "websockets.asyncio.server.serve(" in inspect.getsource(viser_infra), \
        "viser's server no longer calls websockets.asyncio.server.serve: app/access.py's origin check needs updating"
    from reflexviz.app._quiet import quiet_viser

    with quiet_viser():
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        gizmo = server.scene.add_transform_controls("/g")
        seen = []
        gizmo.on_update(lambda event: seen.append(event.phase))
        assert list(gizmo._impl_aux.update_cb), "a gizmo's callbacks are no longer in _impl_aux.update_cb (app/script.py's drag)"
        from reflexviz.app.script import drag

        drag(gizmo, (0.1, 0.0, 0.0))
        assert seen == ["start", "update", "end"]
    finally:
        server.stop()
    bound = next(r for r in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
                 if r.startswith("viser"))
    assert "<" in bound, f"viser must be bounded above the version whose internals the app patches: {bound}"


def test_no_file_carries_merge_markers():
    """A merge left half-resolved (README once carried one for two sessions) fails here."""
    root = Path(__file__).resolve().parent.parent
    files = [root / "README.md", *(p for d in ("reflexviz", "tests", "scenes", "static") for p in (root / d).rglob("*")
                                   if p.suffix in {".py", ".md", ".toml", ".xml", ".lcm", ".txt"})]
    marked = [str(p.relative_to(root)) for p in files
              if any(line.startswith(("<<<<<<< ", ">>>>>>> ")) for line in p.read_text(errors="replace").splitlines())]
    assert marked == []
