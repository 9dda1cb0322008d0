"""Sweeps on bad input: damaged or foreign results files, bad scheduler addresses, bad options.

Every bad-input case asserts: exit status 2, exactly one line on stderr that names the culprit,
no traceback, no file written (or changed) outside the output folder, and the results file left
as it was. The positive cases: ``--restart`` keeps the old file aside, deleted rows are repaired,
a dropped ``meta`` never lets another study's rows be reused, workers are capped, exports.
"""

from __future__ import annotations

import os
import shutil
import socket
import sqlite3
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ladrc.cli.main import main
from ladrc.studies.runner import local_workers, run_sweep
from ladrc.studies.store import RESULTS_FILE, load_results
from ladrc.studies.sweep import load_study

from conftest import SHORT

SWEEP = textwrap.dedent("""
    [sweep]
    samples = 2
    seed = 3
    engine = "pinocchio"
    tolerance = { rms_error = 0.05 }
    [sweep.vary]
    "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
""")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A study file and the output folder of its complete sweep (read-only: copy it)."""
    root = tmp_path_factory.mktemp("recorded")
    (root / "study.toml").write_text(SHORT + SWEEP)
    run_sweep(load_study(root / "study.toml"), root / "out", workers=0)
    return root


@pytest.fixture
def work(tmp_path, recorded, monkeypatch) -> Path:
    """A private copy of :func:`recorded` as the working directory."""
    shutil.copy(recorded / "study.toml", tmp_path / "study.toml")
    shutil.copytree(recorded / "out", tmp_path / "out")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    return tmp_path


def _tree(root: Path, skip: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``root`` but not under ``skip``: relative path -> (size, mtime_ns)."""
    out = {}
    for p in root.rglob("*"):
        if p.is_file() and skip not in p.parents:
            st = p.stat()
            out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


def _sql(db: Path, *statements: str) -> None:
    conn = sqlite3.connect(db, isolation_level=None)
    for s in statements:
        conn.execute(s)
    conn.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------------------------------- damage

def _not_sqlite(db: Path) -> None:
    db.write_text("sample,controller\n1,LADRC\n")


def _directory(db: Path) -> None:
    db.unlink()
    db.mkdir()
    (db / "x").write_text("x")


def _truncated(db: Path) -> None:
    data = db.read_bytes()
    db.write_bytes(data[:len(data) // 2 + 100])


def _corrupt(db: Path) -> None:
    data = bytearray(db.read_bytes())
    data[4096:8192] = bytes(range(256)) * 16          # the second page: garbage
    db.write_bytes(bytes(data))


def _header_only(db: Path) -> None:
    db.write_bytes(db.read_bytes()[:100])


def _other_study(db: Path) -> None:
    db.unlink()
    other = db.parent.parent / "other.toml"
    other.write_text(SHORT + SWEEP.replace("seed = 3", "seed = 4"))
    run_sweep(load_study(other), db.parent, workers=0)
    other.unlink()


DAMAGE = {
    "not-sqlite": (_not_sqlite, "not an SQLite database"),
    "a-directory": (_directory, "is a folder, where a file is to be written"),
    "truncated": (_truncated, "results.sqlite: "),
    "corrupt-page": (_corrupt, "results.sqlite: "),
    "header-only": (_header_only, "results.sqlite: "),
    "meta-dropped": (lambda db: _sql(db, "DROP TABLE meta"), "no meta table"),
    "meta-emptied": (lambda db: _sql(db, "DELETE FROM meta"), "not a ladrc sweep database"),
    "fingerprint-deleted": (lambda db: _sql(db, "DELETE FROM meta WHERE key = 'fingerprint'"),
                            "meta.fingerprint is missing"),
    "parameters-bad-json": (lambda db: _sql(db, "UPDATE meta SET value = '[\"robot.pay' WHERE key = 'parameters'"),
                            "meta.parameters is not valid JSON"),
    "study-bad-json": (lambda db: _sql(db, "UPDATE meta SET value = '{name: 1' WHERE key = 'study'"),
                       "meta.study is not valid JSON"),
    "format-foreign": (lambda db: _sql(db, "UPDATE meta SET value = 'other-tool-3' WHERE key = 'format'"),
                       "meta.format 'other-tool-3'"),
    "column-renamed": (lambda db: _sql(db, 'ALTER TABLE results RENAME COLUMN "rms_error" TO "rms"'),
                       "the results table's columns"),
    "foreign-sqlite": (lambda db: (_sql(db, "DROP TABLE meta", "DROP TABLE results", "CREATE TABLE t (x)")),
                       "not a ladrc sweep database (tables: t)"),
    "another-study": (_other_study, "holds the results of another study"),
}


def _expect_exit_2(work: Path, capsys, argv: list[str], culprit: str, out: Path | None = None) -> str:
    out = work / "out" if out is None else out
    before = _tree(work, out)
    db = out / RESULTS_FILE
    db_before = db.read_bytes() if db.is_file() else None
    code = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2, captured
    assert len(lines) == 1 and lines[0].startswith(("ladrc: error: ", "ladrc sweep: error: ")), captured.err
    assert culprit in lines[0], lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert _tree(work, out) == before                      # nothing written outside the output folder
    if db_before is not None:
        assert db.read_bytes() == db_before                # the damaged file is left as it was
    return lines[0]


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_or_foreign_results_file_is_exit_2_saying_what_to_do(work, capsys, case):
    damage, culprit = DAMAGE[case]
    damage(work / "out" / RESULTS_FILE)
    line = _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"],
                          culprit)
    assert str(Path("out") / RESULTS_FILE) in line and "--restart" in line


@pytest.mark.parametrize("case", ["not-sqlite", "truncated", "meta-dropped", "study-bad-json", "foreign-sqlite"])
def test_sweep_report_refuses_the_same_files(work, capsys, case):
    damage, culprit = DAMAGE[case]
    damage(work / "out" / RESULTS_FILE)
    _expect_exit_2(work, capsys, ["sweep-report", "out", "--no-plots"], culprit)
    assert not (work / "out" / "summary.md").exists()


# ---------------------------------------------------------------------------------------------- options

SCHEDULERS = {
    "not a url": "--scheduler: expected a Dask scheduler address",
    "tcp://127.0.0.1:99999": "got 'tcp://127.0.0.1:99999'",
    "ftp://10.0.0.5:8786": "got 'ftp://10.0.0.5:8786'",
    "tcp://": "got 'tcp://'",
    "10.0.0.5": "got '10.0.0.5'",
    "": "got ''",
}


@pytest.mark.parametrize("address", list(SCHEDULERS))
def test_a_malformed_scheduler_address_is_exit_2_naming_it(work, capsys, address):
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "new", "--scheduler", address], SCHEDULERS[address],
                   out=work / "new")
    assert not (work / "new").exists()


def test_a_malformed_dask_scheduler_address_variable_is_named(work, capsys, monkeypatch):
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "localhost-8786")
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "new"], "DASK_SCHEDULER_ADDRESS", out=work / "new")


@pytest.mark.slow
def test_a_scheduler_that_does_not_answer_is_exit_2(work, capsys):
    address = f"tcp://127.0.0.1:{_free_port()}"      # nothing listens there
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "new", "--scheduler", address, "--no-plots"],
                   f"scheduler {address!r}: cannot connect", out=work / "new")


def _bad_utf8(work: Path) -> str:
    (work / "latin1.toml").write_bytes((SHORT + SWEEP).replace("short", "caf\xe9").encode("latin-1"))
    return "latin1.toml"


def _directory_study(work: Path) -> str:
    (work / "folder.toml").mkdir()
    return "folder.toml"


OPTIONS = {
    "workers-negative": (["--workers", "-1"], "--workers: expected an integer from 0 to 1024, got '-1'"),
    "chunk-size-zero": (["--chunk-size", "0"], "--chunk-size: expected an integer from 1 to 1000000, got '0'"),
    "samples-zero": (["--samples", "0"], "--samples: expected an integer from 1 to 1000000, got '0'"),
    "controllers-empty": (["--controllers", ","], "--controllers: expected names"),
    "controllers-unknown": (["--controllers", "LADRC,LQR"], "no controller 'LQR'"),
}


@pytest.mark.parametrize("case", list(OPTIONS))
def test_a_bad_option_is_exit_2_naming_it(work, capsys, case):
    extra, culprit = OPTIONS[case]
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "new", *extra], culprit, out=work / "new")


@pytest.mark.parametrize("make, culprit", [(_bad_utf8, "is not UTF-8 text"),
                                           (_directory_study, "is not a regular file")])
def test_an_unreadable_study_file_is_exit_2_naming_it(work, capsys, make, culprit):
    name = make(work)
    line = _expect_exit_2(work, capsys, ["sweep", name, "--out", "new"], culprit, out=work / "new")
    assert f"study: '{name}'" in line


def test_an_output_folder_that_is_a_file_is_exit_2(work, capsys):
    (work / "taken").write_text("mine")
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "taken/sub", "--workers", "0"],
                   "--out: cannot create the folder", out=work / "taken" / "sub")
    _expect_exit_2(work, capsys, ["sweep-report", "out", "--out", "taken", "--no-plots"], "--out: 'taken' is a file",
                   out=work / "out")
    assert (work / "taken").read_text() == "mine"
    (work / "fresh" / "study.toml").mkdir(parents=True)   # the copy of the study file cannot be written
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "fresh", "--workers", "0"],
                   "study.toml' is a folder, where a file is to be written", out=work / "fresh")


# ---------------------------------------------------------------------------------------------- recovery

def _rows(out: Path) -> list[tuple]:
    with sqlite3.connect(out / RESULTS_FILE) as conn:
        return conn.execute("SELECT * FROM results ORDER BY sample, controller, joint").fetchall()


def test_restart_keeps_the_old_file_aside_and_starts_over(work, capsys):
    db = work / "out" / RESULTS_FILE
    good = _rows(work / "out")
    _not_sqlite(db)
    junk = db.read_bytes()
    argv = ["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots", "--restart"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"the old results are kept as {Path('out') / RESULTS_FILE}.bak-1" in err
    assert (work / "out" / f"{RESULTS_FILE}.bak-1").read_bytes() == junk
    assert _rows(work / "out") == good                       # the same study, run again from nothing
    assert main(argv) == 0 and (work / "out" / f"{RESULTS_FILE}.bak-2").is_file()
    assert (work / "out" / f"{RESULTS_FILE}.bak-1").read_bytes() == junk


def test_deleted_rows_are_run_again_and_only_they(work, capsys):
    out = work / "out"
    good = _rows(out)
    _sql(out / RESULTS_FILE, "DELETE FROM results WHERE sample = 1 AND controller = 'PID' AND joint = 3")
    assert len(_rows(out)) == len(good) - 1
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]) == 0
    assert "1 samples in" in capsys.readouterr().out
    assert _rows(out) == good


def test_a_dropped_results_table_is_rebuilt(work, capsys):
    out = work / "out"
    good = _rows(out)
    _sql(out / RESULTS_FILE, "DROP TABLE results")
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]) == 0
    assert "2 samples in" in capsys.readouterr().out and _rows(out) == good


def test_another_study_s_rows_are_never_reused_even_without_meta(work, capsys):
    # the folder holds seed 4's rows and its meta is dropped: the seed-3 study must not take them
    _other_study(work / "out" / RESULTS_FILE)
    _sql(work / "out" / RESULTS_FILE, "DROP TABLE meta")
    foreign = _rows(work / "out")
    _expect_exit_2(work, capsys, ["sweep", "study.toml", "--out", "out", "--workers", "0"], "no meta table")
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots", "--restart"]) == 0
    capsys.readouterr()
    fresh = _rows(work / "out")
    assert len(fresh) == len(foreign) and fresh != foreign


def test_workers_beyond_the_cores_are_capped_with_a_note():
    notes = []
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert local_workers(1000, notes.append) == cores
    assert notes == [f"--workers 1000: capped at the {cores} core(s) available"]
    assert local_workers(1, notes.append) == 1 and local_workers(None, notes.append) == cores and len(notes) == 1


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_the_results_table_exports_typed_with_its_nulls(work, capsys, fmt):
    import polars as pl

    out = work / "out"
    _sql(out / RESULTS_FILE, "UPDATE results SET settling_time = NULL WHERE sample = 0 AND joint = 2")
    assert main(["sweep-report", "out", "--no-plots", "--format", fmt]) == 0
    frame = pl.read_csv(out / "results.csv") if fmt == "csv" else pl.read_parquet(out / "results.parquet")
    rows = _rows(out)
    assert frame.height == len(rows) and frame.columns[:3] == ["sample", "robot.payload_mass", "controller"]
    assert frame["controller"].dtype == pl.String and frame["joint"].dtype == pl.Int64
    with sqlite3.connect(out / RESULTS_FILE) as conn:
        nulls = conn.execute("SELECT COUNT(*) FROM results WHERE settling_time IS NULL").fetchone()[0]
    assert frame["settling_time"].null_count() == nulls >= 2
    res = load_results(out)
    np.testing.assert_array_equal(frame["rms_error"].to_numpy(), res.metrics[:, 0])
