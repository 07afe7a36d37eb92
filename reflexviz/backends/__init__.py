"""Backends: a simulated robot (MuJoCo) or a real one, behind one interface."""

from reflexviz.backends.base import Backend
from reflexviz.backends.objects import ObjectSpec, parse_object

__all__ = ["Backend", "ObjectSpec", "parse_object"]
