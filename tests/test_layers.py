"""The package's layers: each imports only from its own layer or below, and module-level
imports form no cycle (grasp maths → robot → control → backends → runtime → studies → app)."""

import ast
from pathlib import Path

import reflexviz

ROOT = Path(reflexviz.__file__).parent
LAYERS = [
    ("reflexviz._compiled", "reflexviz._data", "reflexviz._pacing", "reflexviz._realtime", "reflexviz.config", "reflexviz.grasp"),
    ("reflexviz.robot",),
    ("reflexviz.control",),
    ("reflexviz.backends", "reflexviz.log", "reflexviz.recording"),  # the log: a backend's ticks and its object
    ("reflexviz.runtime",),
    ("reflexviz.studies",),
    ("reflexviz.app",),
    ("reflexviz.bench", "reflexviz.cli", "reflexviz.testing"),
]


def layer(module: str) -> int:
    for k, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    raise AssertionError(f"{module} belongs to no layer: add it to LAYERS")


def modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = path
    return out


def imports(path: Path, top_level_only: bool) -> set[str]:
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    found = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("reflexviz"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("reflexviz")}
    return found


def test_no_import_runs_upward():
    mods = modules()
    bad = [f"{m} (layer {layer(m)}) imports {i} (layer {layer(i)})"
           for m, path in mods.items() if m != "reflexviz"
           for i in imports(path, top_level_only=False) if i != "reflexviz" and layer(i) > layer(m)]
    assert not bad, "\n".join(bad)


def test_no_cycle_between_modules():
    mods = modules()
    graph = {m: {i for i in imports(p, top_level_only=True) if i in mods and i != m} for m, p in mods.items()}
    # A package's __init__ re-exports its modules: an edge from a module to its own package is not a cycle.
    graph = {m: {i for i in deps if not m.startswith(i + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for i in graph[m]:
            if state.get(i) == 1:
                raise AssertionError("import cycle: " + " → ".join(path[path.index(i):] + [i]))
            if i not in state:
                visit(i, path + [i])
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m, [m])
