"""Where the top-level ``scenes/`` and ``static/`` folders are.

A plain ``pip install .`` installs them as the packages ``reflexviz.scenes`` and
``reflexviz.static``; in a checkout or an editable install they are beside the package.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def data_dir(name: str) -> Path:
    try:
        installed = Path(str(resources.files(f"reflexviz.{name}")))
        if installed.is_dir():
            return installed
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parent.parent / name


def scenes_dir() -> Path:
    return data_dir("scenes")


def static_dir() -> Path:
    return data_dir("static")
