"""The result-table writer: CSV and Parquet, every float64 back bit for bit, the column contract."""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from ladrc.simulation.csvio import TABLE_FORMATS, write_table

#: Values a text writer gets wrong first: signed zero, subnormals, the extremes, 17-digit values,
#: the switch points between fixed and exponent notation, and the non-finite values.
ADVERSARIAL = np.array([
    0.0, -0.0, 1.0, -1.0, 0.1, 0.2, 0.30000000000000004, 1 / 3, 2 / 3, math.pi, -math.e,
    5e-324, -5e-324, 2.0 ** -1074, 1e-323, 2.225073858507201e-308, 2.2250738585072014e-308, 1e-308,
    1e-300, 1.7976931348623157e308, -1.7976931348623157e308, 1e308, -1e308, 8.98846567431158e307,
    1e-5, 1e-4, 9.999999999999999e-5, 0.001, 1e15, 1e16, 9007199254740993.0, 123456789012345680.0,
    1e21, 1e22, 1e23, 5e-324 * 3, 0.1 + 0.7, 100.0, 4.35, 2.0 ** 53, 2.0 ** 63,
    np.nextafter(1.0, 2.0), np.nextafter(1.0, 0.0), np.nextafter(0.0, 1.0),
    np.inf, -np.inf, np.nan])


def _values(rng: np.random.Generator) -> np.ndarray:
    """The adversarial values, 100 000 random bit patterns (every exponent), and ordinary numbers."""
    bits = rng.integers(0, 2 ** 64 - 1, size=100_000, dtype=np.uint64, endpoint=True).view(np.float64)
    return np.concatenate([ADVERSARIAL, bits, rng.normal(size=1000), rng.uniform(-1e3, 1e3, 1000)])


def _same_doubles(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-identical, except that any NaN matches any NaN (text has no NaN payloads)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or not np.array_equal(np.isnan(a), np.isnan(b)):
        return False
    keep = ~np.isnan(a)
    return np.array_equal(a[keep].view(np.int64), b[keep].view(np.int64))


def _digits(text: str) -> int:
    """Significant digits of a decimal number's text (``1.2e-05`` → 2)."""
    mantissa = re.split("[eE]", text.lstrip("-"))[0].replace(".", "").lstrip("0").rstrip("0")
    return max(1, len(mantissa))


def test_csv_fields_are_the_shortest_text_that_reads_back_as_the_same_double(tmp_path):
    values = _values(np.random.default_rng(0)).reshape(-1, 1)
    path = tmp_path / "v.csv"
    write_table(path, ["x"], values)
    lines = path.read_text().split("\n")
    assert lines[0] == "x" and lines[-1] == "" and len(lines) == values.shape[0] + 2
    for x, field in zip(values[:, 0].tolist(), lines[1:-1]):
        back = float(field)                                     # Python's own parser, not the writer's
        if math.isnan(x):
            assert math.isnan(back), field
            continue
        assert back == x and math.copysign(1.0, back) == math.copysign(1.0, x), (x, field)
        if math.isfinite(x):                                    # no more digits than repr needs
            assert _digits(field) <= _digits(repr(x)), (x, field, repr(x))


@pytest.mark.parametrize("fmt", TABLE_FORMATS)
def test_every_float64_reads_back_bit_for_bit(tmp_path, fmt):
    rng = np.random.default_rng(1)
    table = _values(rng)[:100_000].reshape(-1, 5)
    names = ["t", "q_1", "v_1", "tau_1", "z3_1"]
    path = tmp_path / f"v.{fmt}"
    write_table(path, names, table, fmt)
    if fmt == "csv":
        back = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        with open(path) as fh:
            assert fh.readline() == ",".join(names) + "\n"
    else:
        import polars as pl

        frame = pl.read_parquet(path)
        assert frame.columns == names and all(dt == pl.Float64 for dt in frame.dtypes)
        back = frame.to_numpy()
    assert _same_doubles(back, table)


@pytest.mark.parametrize("fmt", TABLE_FORMATS)
def test_a_simulation_result_round_trips_with_its_columns(tmp_path, short_scenario, fmt):
    from ladrc.scenario import build, load_scenario, run_setup

    results = run_setup(build(load_scenario(short_scenario)), engine="pinocchio")
    for name, r in results.items():
        names, table = r.columns()
        assert names[:2] == ["t", "q_ref_1"] and table.shape == (r.t.size, len(names))
        path = tmp_path / f"{name}.{fmt}"
        write_table(path, names, table, fmt)
        if fmt == "csv":
            with open(path) as fh:
                header = fh.readline().rstrip("\n").split(",")
            back = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        else:
            import polars as pl

            frame = pl.read_parquet(path)
            header, back = frame.columns, frame.to_numpy()
            try:                                                 # an independent Parquet reader, where installed
                import pyarrow.parquet as pq
            except ImportError:
                pass
            else:
                other = pq.read_table(path)
                assert other.column_names == names
                assert np.array_equal(np.column_stack([c.to_numpy() for c in other.columns]).view(np.int64),
                                      table.view(np.int64))
        assert header == names
        assert np.array_equal(back.view(np.int64), table.view(np.int64))
        col = {c: i for i, c in enumerate(names)}
        assert np.array_equal(back[:, col["q_3"]], r.q[:, 2]) and np.array_equal(back[:, col["tau_6"]], r.tau[:, 5])


def test_parquet_is_smaller_than_csv_for_a_result_table(tmp_path, short_scenario):
    from ladrc.scenario import build, load_scenario, run_setup

    r = run_setup(build(load_scenario(short_scenario)), controllers=["LADRC"], engine="pinocchio")["LADRC"]
    for fmt in TABLE_FORMATS:
        write_table(tmp_path / f"r.{fmt}", *r.columns(), fmt)
    assert (tmp_path / "r.parquet").stat().st_size < 0.6 * (tmp_path / "r.csv").stat().st_size


@pytest.mark.slow
def test_the_reference_engine_writes_its_files_without_numba(tmp_path, short_scenario):
    code = ("import sys; from ladrc.scenario import build, load_scenario, run_setup; "
            f"rs = run_setup(build(load_scenario({str(short_scenario)!r})), engine='pinocchio'); "
            f"[r.to_csv({str(tmp_path)!r} + '/' + n + '.csv') for n, r in rs.items()]; "
            "print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
    assert (tmp_path / "LADRC.csv").is_file() and (tmp_path / "PID.csv").is_file()


def test_a_table_that_does_not_match_its_names_or_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"table: expected shape \(m, 2\), got \(3, 3\)"):
        write_table(tmp_path / "a.csv", ["a", "b"], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="names: expected distinct"):
        write_table(tmp_path / "a.csv", ["a", "a"], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="format: expected one of csv, parquet, got 'xlsx'"):
        write_table(tmp_path / "a.xlsx", ["a"], np.zeros((3, 1)), "xlsx")
    assert not any(tmp_path.iterdir())


def test_the_command_line_offers_the_writer_s_formats():
    from ladrc.cli.main import TABLE_FORMATS as CLI_FORMATS

    assert CLI_FORMATS == TABLE_FORMATS


@pytest.mark.parametrize("fmt", TABLE_FORMATS)
def test_ladrc_run_writes_the_chosen_format(tmp_path, short_scenario, fmt):
    from ladrc.cli.main import main

    out = tmp_path / "out"
    assert main(["run", str(short_scenario), "--out", str(out), "--no-plots", "--engine", "pinocchio",
                 "--format", fmt]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(["scenario.toml", "metrics.json", f"LADRC.{fmt}",
                                                            f"PID.{fmt}"])
