"""Time the result-table writers on a 20 001 × 55 table (paper-tracking's LADRC: 20 s at 1 kHz, 6 joints).

Run: ``PYTHONPATH=src python benchmarks/csv_writers.py [--table real|random] [--repeat 5]``.
Prints, per writer, the best of ``--repeat`` wall times, the file size, and whether every
float64 reads back bit for bit (numpy.loadtxt for CSV, polars for Parquet). The numbers quoted
in docs/performance.md ("Writing results") come from this script.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def real_table() -> tuple[list[str], np.ndarray]:
    """The LADRC run of paper-tracking (compiled engine), as its CSV columns."""
    from ladrc.scenario import build, load_scenario, run_setup

    setup = build(load_scenario("paper-tracking"))
    r = run_setup(setup, controllers=["LADRC"], engine="compiled")["LADRC"]
    return r.columns()


def random_table(rows: int = 20001, cols: int = 55) -> tuple[list[str], np.ndarray]:
    rng = np.random.default_rng(0)
    return [f"c{i}" for i in range(cols)], rng.normal(size=(rows, cols)) * 10.0 ** rng.integers(-6, 6, cols)


def writers():
    import polars as pl

    from ladrc.simulation.csvio import write_table

    out = {"ladrc write_table csv": ("csv", lambda p, n, t: write_table(p, n, t, "csv")),
           "ladrc write_table parquet": ("parquet", lambda p, n, t: write_table(p, n, t, "parquet"))}

    def polars_csv(path, names, table):
        pl.DataFrame(table, schema=names, orient="row").write_csv(path)

    def polars_parquet(path, names, table):
        pl.DataFrame(table, schema=names, orient="row").write_parquet(path)

    def savetxt(path, names, table):
        np.savetxt(path, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

    out["polars write_csv"] = ("csv", polars_csv)
    out["polars write_parquet"] = ("parquet", polars_parquet)
    out["numpy savetxt %.17g"] = ("csv", savetxt)
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv

        def arrow_csv(path, names, table):
            pacsv.write_csv(pa.table({n: table[:, i] for i, n in enumerate(names)}), path)

        out["pyarrow.csv"] = ("csv", arrow_csv)
    except ImportError:
        pass
    return out


def read_back(kind: str, path: Path) -> np.ndarray:
    if kind == "csv":
        return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    import polars as pl

    return pl.read_parquet(path).to_numpy()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", choices=("real", "random"), default="real")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    names, table = real_table() if args.table == "real" else random_table()
    print(f"table {table.shape[0]} × {table.shape[1]} ({args.table}); load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        for label, (kind, write) in writers().items():
            path = Path(tmp) / f"t.{kind}"
            write(path, names, table)  # warm-up (loads compiled code)
            best = min(_timed(write, path, names, table) for _ in range(args.repeat))
            back = read_back(kind, path)
            exact = back.shape == table.shape and np.array_equal(back.view(np.int64), table.view(np.int64))
            print(f"{label:<26} {best:7.3f} s  {path.stat().st_size / 1e6:7.2f} MB  bit-exact {exact}")


def _timed(write, path, names, table) -> float:
    t0 = time.perf_counter()
    write(path, names, table)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
