"""Marking the per-sample functions that both engines run.

A function decorated with :func:`numba_subset` is written in the subset of
Python that Numba compiles (scalar loops over NumPy arrays, no allocation in the
loop, no Python objects). Here it stays a plain Python function: the reference
engine and the controller classes call it as it is. The compiled engine
(:mod:`ladrc.compiled`) registers every marked function with Numba
(``numba.extending.register_jitable``) before it compiles its kernel, so the
kernel calls the very same definitions. Importing this module does not import
Numba.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

_MARKED: list[Callable] = []


def numba_subset(fn: F) -> F:
    """Mark ``fn`` as one of the per-sample functions the compiled engine compiles; returns ``fn``."""
    _MARKED.append(fn)
    return fn


def marked() -> tuple[Callable, ...]:
    """Every function marked so far, in the order of marking."""
    return tuple(_MARKED)
