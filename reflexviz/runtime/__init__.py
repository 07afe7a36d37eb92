"""The runtime: the one control loop (:class:`Loop`) and the live session the views share."""

from reflexviz.runtime.loop import Loop, Tick

__all__ = ["Loop", "Tick"]
