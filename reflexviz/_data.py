"""Where the top-level ``scenes/`` and ``static/`` folders are.

A plain ``pip install .`` installs them inside the package (``reflexviz/scenes``,
``reflexviz/static``); in a checkout or an editable install they sit beside it.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_dir(name: str) -> Path:
    installed = _PACKAGE / name
    return installed if installed.is_dir() else _PACKAGE.parent / name


def scenes_dir() -> Path:
    return data_dir("scenes")


def static_dir() -> Path:
    return data_dir("static")
