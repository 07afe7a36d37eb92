"""Argument and result types for the few per-tick loops compiled with numba
(:mod:`reflexviz.control.kernels`, the collision rows): explicit signatures compile them when
their module is imported, so no tick waits for the compiler."""

from __future__ import annotations

from numba import types as nt


def arg(ndim: int, dtype: nt.Type = nt.float64) -> nt.Array:
    """An argument: read only, any layout (a writable or strided array converts to it)."""
    return nt.Array(dtype, ndim, "A", readonly=True)


def result(ndim: int, dtype: nt.Type = nt.float64) -> nt.Array:
    """A result, or an array written in place: C-contiguous."""
    return nt.Array(dtype, ndim, "C")
