"""The value types of scenario tables, shared by the scenario schema (:mod:`ladrc.scenario.schema`) and
the controller types' own tables (each declared in its module, :mod:`ladrc.controllers.registry`).

A leaf module (it imports only pydantic), so that a controller module can declare its
``[controllers.NAME]`` table without importing the scenario package.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, PlainSerializer, PlainValidator


def _number(x: object, allow_inf: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"expected a number or a list of numbers, got {x!r}")
    if not (math.isfinite(x) or (allow_inf and x == math.inf)):
        raise ValueError(f"expected a finite number{' or inf' if allow_inf else ''}, got {x!r}")
    return float(x)


def _vec(x: object, allow_inf: bool = False) -> float | list[float]:
    if isinstance(x, (list, tuple)):
        if not x:
            raise ValueError("expected a number or a non-empty list of numbers, got []")
        return [_number(e, allow_inf) for e in x]
    return _number(x, allow_inf)


def _keyword_or_vec(keyword: str, allow_inf: bool):
    """A validator accepting the string ``keyword`` or a per-joint vector."""

    def check(x: object) -> str | float | list[float]:
        if x == keyword:
            return keyword
        if isinstance(x, str):
            raise ValueError(f"expected \"{keyword}\" or a list of numbers, got {x!r}")
        return _vec(x, allow_inf)

    return check


#: A per-joint quantity: one number (every joint) or a list with one value per joint.
Vec = Annotated[object, PlainValidator(_vec), PlainSerializer(lambda v: v)]


def _values(v: object) -> list[float]:
    """A table's per-joint value as a list (``[]`` for ``None`` or a keyword)."""
    return [] if v is None or isinstance(v, str) else (list(v) if isinstance(v, list) else [v])


class _Strict(BaseModel):
    """A table: unknown keys are errors, no string-to-number coercion, frozen."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)
