"""Writing result tables as CSV or Parquet, bit-exact on reading back (polars does the writing).

CSV: a header line of the column names, then one line per row, ``,`` between numbers,
every float64 in its *shortest round-trip* form (``0.1``, ``1e-300``, ``-0.0``,
``1.7976931348623157e+308``, ``5e-324``, ``inf``, ``NaN``): ``numpy.loadtxt``, Python's
``float``, pandas and polars read back the identical double. Parquet: the same columns,
typed ``Float64``, zstd-compressed (about 2.9× smaller for a result table), read back
exactly by polars, pandas or pyarrow.

Both formats are written by `polars <https://pola.rs>`_ (its compiled writer; no Numba, so
the reference engine writes its files without the compiled engine). The measurement that
chose it is in ``docs/performance.md`` ("Writing results").
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal, get_args

import numpy as np

from ..escaping import csv_header

#: The file formats of a result table (``--format`` of ``ladrc run``, ``paper`` and ``sweep``).
TableFormat = Literal["csv", "parquet"]
TABLE_FORMATS: tuple[str, ...] = get_args(TableFormat)


def table_frame(names: list[str], table: np.ndarray):
    """``table`` (shape (m, len(names)), float64) as a polars DataFrame with columns ``names``.

    Raises
    ------
    ValueError
        ``table`` is not 2-D with one column per name, or the names are not distinct.
    """
    import polars as pl

    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table: expected shape (m, {len(names)}), got {table.shape}")
    if len(set(names)) != len(names):
        raise ValueError(f"names: expected distinct column names, got {names}")
    return pl.DataFrame({name: table[:, k] for k, name in enumerate(names)},
                        schema={name: pl.Float64 for name in names})


def write_table(path: str | Path, names: list[str], table: np.ndarray, format: TableFormat = "csv") -> None:
    """Write ``table`` (shape (m, len(names)), float64) to ``path`` with the columns ``names``.

    Parameters
    ----------
    path : str or Path
        The file to write (replaced if it exists, through :func:`ladrc.files.write_output`: a
        temporary file renamed into place; a link or special file there is refused).
    names : list of str
        Column names, in order (the CSV header line).
    table : ndarray, shape (m, len(names))
        The values; every one reads back as the same double.
    format : {"csv", "parquet"}
        ``"csv"``: header line (:func:`ladrc.escaping.csv_header`), ``,`` separators, ``\\n`` line
        ends, shortest round-trip numbers. ``"parquet"``: ``Float64`` columns, zstd compression.
    """
    if format not in TABLE_FORMATS:
        raise ValueError(f"format: expected one of {', '.join(TABLE_FORMATS)}, got {format!r}")
    from ..files import write_output

    frame = table_frame(names, table)
    if format == "csv":
        def write(tmp: Path) -> None:
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(csv_header(names) + "\n")
                frame.write_csv(f, include_header=False)

        write_output(path, write)
    else:
        write_output(path, frame.write_parquet)
