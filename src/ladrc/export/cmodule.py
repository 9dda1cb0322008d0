"""What every exported C module shares: the :class:`CModule` result, constant tables, comments."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..errors import InputError
from .emit_c import c_real_literal
from .escape import c_comment_line

Precision = Literal["double", "float"]
PRECISIONS: tuple[Precision, ...] = ("double", "float")
#: The smallest normal and the largest finite single-precision numbers (C's FLT_MIN, FLT_MAX).
FLT_MIN, FLT_MAX = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class CModule:
    """A generated C module: file names and their text.

    Attributes
    ----------
    kind : str
        The controller type (``"ladrc"``, ``"pid"``, ...; ``"dynamics"`` for the dynamics alone).
    precision : {"double", "float"}
    header_name, source_name : str
        ``"<prefix>.h"``/``"<prefix>.c"`` (the prefix: :func:`~ladrc.export.escape.c_identifier` of the type).
    header, source : str
        The files' text.
    """

    kind: str
    precision: Precision
    header_name: str
    source_name: str
    header: str
    source: str
    files: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "files", {self.header_name: self.header, self.source_name: self.source})


def check_precision(precision: object) -> Precision:
    """``precision`` if it is ``"double"`` or ``"float"``, else :class:`InputError`."""
    if precision not in PRECISIONS:
        raise InputError(f"precision: expected 'double' or 'float', got {precision!r}")
    return precision  # type: ignore[return-value]


def literal(x: float, precision: Precision, where: str) -> str:
    """A constant of a table as a C literal (infinity as ``HUGE_VAL``); NaN, and in ``float`` a finite
    value outside float's normal range, are :class:`InputError` naming ``where``."""
    x = float(x)
    if x != x:
        raise InputError(f"{where}: cannot write the non-finite constant {x!r} as C")
    if precision == "float" and math.isfinite(x) and x != 0 and not FLT_MIN <= abs(x) <= FLT_MAX:
        raise InputError(f"{where}: export-c --float: the constant {x!r} is outside float's range (normal numbers "
                         f"{FLT_MIN:.4g} to {FLT_MAX:.4g}; it would become {'inf' if abs(x) > FLT_MAX else '0'}): "
                         f"export in double precision (without --float) or change the scenario")
    return c_real_literal(x, precision)


def table(name: str, values: np.ndarray, precision: Precision, dims: tuple[str, ...], comment: str,
          row_names: list[str] | None = None) -> str:
    """``static const real NAME[d0][d1] = {...};`` of a 1- or 2-dimensional array, one line per row
    (each row's name, from ``row_names``, in a comment)."""
    values = np.asarray(values, dtype=float)
    head = f"static const {precision} {name}{''.join(f'[{d}]' for d in dims)} = "
    if values.ndim == 1:
        return head + "{" + ", ".join(literal(x, precision, name) for x in values) + f"}}; /* {c_comment_line(comment)} */"
    rows = []
    for i, row in enumerate(values):
        tag = f" /* {c_comment_line(row_names[i])} */" if row_names and row_names[i] else ""
        rows.append("    {" + ", ".join(literal(x, precision, name) for x in row) + "}" +
                    ("," if i < len(values) - 1 else "") + tag)
    return f"/* {c_comment_line(comment)} */\n" + head + "{\n" + "\n".join(rows) + "\n};"


def comment(lines: list[str]) -> str:
    """A block comment of ``lines``, each through :func:`~ladrc.export.escape.c_comment_line`."""
    out = ["/*"] + [(" * " + c_comment_line(line)).rstrip() for line in lines] + [" */"]
    return "\n".join(out)
