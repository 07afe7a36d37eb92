"""Silence for the verbs that build a viser scene but serve no one (export, compare, scripts)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import rich


@contextmanager
def quiet_viser() -> Iterator[None]:
    """No viser banner with a server address, no "Server stopped" line (viser prints both through
    rich's console whatever its ``verbose`` says; a server started and stopped inside stays quiet)."""
    console = rich.get_console()
    before = console.quiet
    console.quiet = True
    try:
        yield
    finally:
        console.quiet = before
