"""Backends: a simulated robot (MuJoCo) or a real one, behind one interface.

``Backend``, ``ObjectSpec`` and ``parse_object`` are imported when first asked for, so that a
module reading only the object specs (the CLI's help) does not load the robot's stack."""

from importlib import import_module
from typing import Any

_EXPORTS = {"Backend": "reflexviz.backends.base", "ObjectSpec": "reflexviz.backends.objects",
            "parse_object": "reflexviz.backends.objects"}
__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'reflexviz.backends' has no attribute {name!r}")
    return getattr(import_module(_EXPORTS[name]), name)
