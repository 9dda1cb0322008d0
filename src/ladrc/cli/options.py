"""Argument types with stated limits, checked when the command line is parsed (before any work).

``count(low, high)`` is an integer option within ``[low, high]``; ``real(low, high)`` a finite
number within ``(low, high]`` (or ``[low, high]``). A value outside is refused by argparse with one
line naming the option and the value (``ladrc run: error: argument --decimate: expected an
integer from 1 to 1000000000, got '1e30'``), exit status 2. The limits themselves live with the
code they protect (``ladrc.scenario.budget.MAX_DECIMATE``, ``ladrc.analysis.coupled.MAX_POSES``,
...); README's "What is invalid input" lists them.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from ..errors import MAX_QUOTED_CHARS


def _shown(text: str) -> str:
    r = repr(text)
    return r if len(r) <= 40 else f"{r[:40]}... ({len(text)} characters)"


def count(low: int, high: int) -> Callable[[str], int]:
    """An argparse ``type``: an integer from ``low`` to ``high`` (inclusive).

    Parameters
    ----------
    low, high : int
        The accepted range.
    """

    def parse(text: str) -> int:
        try:
            value = int(text.strip()) if len(text) <= MAX_QUOTED_CHARS else None
        except ValueError:
            value = None
        if value is None or not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer from {low} to {high}, got {_shown(text)}")
        return value

    parse.__name__ = "count"
    return parse


def real(low: float, high: float, *, include_low: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number above ``low`` (at ``low`` too with ``include_low``) and at
    most ``high``.

    Parameters
    ----------
    low, high : float
        The accepted range.
    include_low : bool
        Accept ``low`` itself.
    """

    def parse(text: str) -> float:
        try:
            value = float(text) if len(text) <= MAX_QUOTED_CHARS else math.nan
        except ValueError:
            value = math.nan
        above = value >= low if include_low else value > low
        if not (math.isfinite(value) and above and value <= high):
            bracket = "[" if include_low else "("
            raise argparse.ArgumentTypeError(f"expected a number in {bracket}{low:g}, {high:g}], got {_shown(text)}")
        return value

    parse.__name__ = "real"
    return parse
