"""Fast CSV writing of result tables, bit-exact on reading back.

``numpy.savetxt(..., fmt="%.17g")`` formats each number through Python's
``%`` operator, about 0.5 µs a number: three 20 001-row result files take more
than a second. :func:`write_csv` writes the same header and the same table with
every number in its *shortest round-trip* form — the text of ``repr(float)``
(``0.1``, ``1e-05``, ``-0.0``, ``inf``, ``nan``), which reads back (``float``,
``numpy.loadtxt``) to the identical double — formatted by a compiled
implementation of the Ryu algorithm (Adams, PLDI 2018) into one byte buffer.

The text differs from ``%.17g`` (``0.001`` rather than ``0.001``'s 17-digit
``0.0010000000000000000``; ``0.1`` rather than ``0.10000000000000001``), the
values do not. The formatter is compiled code (:mod:`ladrc.compiled.ryu`),
loaded from the ahead-of-time module when it has been built, else through Numba.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def kernels():
    """The compiled formatting functions (ahead-of-time module if built, else Numba; see
    :mod:`ladrc.compiled.engine`)."""
    from ..compiled.engine import kernels as _kernels

    return _kernels()


def _format_block(table: np.ndarray) -> np.ndarray:
    """The CSV text of ``table``'s rows, as a uint8 array."""
    buf = np.empty(table.size * 25 + table.shape[0] + 1, dtype=np.uint8)
    bits = table.reshape(-1).view(np.uint64)
    outputs = np.empty(bits.size, dtype=np.uint64)
    exps = np.empty(bits.size, dtype=np.int64)
    k = kernels()
    k.shortest_all(bits, outputs, exps)
    end = k.format_rows(table, bits, outputs, exps, buf)
    return buf[:end]


#: Tables with more numbers than this are formatted in parallel blocks of rows (JIT kernels only:
#: the ahead-of-time module holds the GIL).
PARALLEL_MIN_NUMBERS = 200_000


def _blocks(table: np.ndarray, workers: int | None) -> list[np.ndarray]:
    table = np.ascontiguousarray(table, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"table: expected a 2-D array, got shape {table.shape}")
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if workers <= 1 or table.size < PARALLEL_MIN_NUMBERS or kernels().source != "jit":
        return [_format_block(table)]
    from concurrent.futures import ThreadPoolExecutor

    _format_block(table[:1])  # load the compiled code once, in this thread
    bounds = np.linspace(0, table.shape[0], workers + 1).astype(int)
    parts = [table[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_format_block, parts))


def format_table(table: np.ndarray, workers: int | None = None) -> bytes:
    """The rows of ``table`` (shape (m, k), float) as CSV text: ``repr`` of each number, ``,`` between
    numbers, ``\n`` after each row.

    With the JIT kernels, large tables are cut into blocks of rows formatted on ``workers``
    threads (default: the CPUs available); the text does not depend on it.
    """
    return b"".join(block.tobytes() for block in _blocks(table, workers))


def write_csv(path: str | Path, names: list[str], table: np.ndarray) -> None:
    """Write ``names`` as the header line and ``table`` (shape (m, len(names))) as rows.

    Same layout as ``numpy.savetxt(path, table, delimiter=",", header=",".join(names),
    comments="")``; numbers in shortest round-trip form (they read back bit for bit).
    """
    table = np.asarray(table, dtype=np.float64)
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"table: expected shape (m, {len(names)}), got {table.shape}")
    blocks = _blocks(table, None)
    with open(path, "wb") as fh:
        fh.write((",".join(names) + "\n").encode())
        for block in blocks:
            fh.write(memoryview(block))
