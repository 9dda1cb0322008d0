"""Sweep results on disk: one SQLite database per output folder, ``DIR/results.sqlite``.

Table ``results``, one row per sample, controller and joint::

    sample INTEGER, "<varied key>" REAL ..., controller TEXT, joint INTEGER (1-based),
    rms_error REAL, ..., rms_torque REAL (NULL where undefined, diverged or failed),
    diverged INTEGER (0/1), status TEXT ('ok' | 'diverged' | 'error'), message TEXT,
    PRIMARY KEY (sample, controller, joint)

The rows of one chunk of samples are written in one transaction (a sample is
either wholly there or absent) and the primary key makes every
``(sample, controller, joint)`` unique, so a killed run leaves only complete
samples and a rerun adds only the missing ones; a transaction that cannot be
committed (a full disk) is :class:`RecordError`, rolled back. A new database is
created whole (:func:`ladrc.files.write_output`). The journal is SQLite's WAL: a
reader (pandas, polars, ``sqlite3``) can open the file while a sweep writes.
Table ``meta`` holds the study's fingerprint, its file and what the report needs;
it is created in the same transaction as ``results``, and every reopening checks
it (and the file) before any row is trusted:

* a file that is not SQLite, fails SQLite's integrity check, has ``results`` rows
  but no fingerprint (``meta`` dropped), unreadable ``meta`` JSON, foreign columns or a
  value its column cannot hold (text in a metric, :func:`_check_rows`), or that (or one of
  its side files, :data:`DATABASE_FILES`) is a link, FIFO or folder, is refused
  (:class:`StudyError`, one line ending with what to do: ``--restart``, which sets the
  file aside with :func:`set_aside`);
* a ``(sample, controller)`` pair counts as recorded only with one row per joint and
  no ``error`` status: deleted rows are run again, and failed samples are retried
  (their ``error`` rows replaced).

Reading it elsewhere::

    import sqlite3, pandas as pd
    df = pd.read_sql("SELECT * FROM results", sqlite3.connect("DIR/results.sqlite"))
"""

from __future__ import annotations

import json
import os
import sqlite3
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import METRIC_NAMES
from ..escaping import csv_header
from ..errors import LadrcError
from ..files import output_problem, write_output
from ..simulation.csvio import TABLE_FORMATS, TableFormat
from .sweep import SampleOutcome, Study, StudyError

#: The database's file name inside a sweep's output folder.
RESULTS_FILE = "results.sqlite"
#: Layout version of the database.
STORE_FORMAT = "ladrc-sweep-1"
#: What to do with a results file this study cannot use (the end of every such message).
RESTART_HINT = (f"run the sweep again with --restart to start over (the old file is kept as "
                f"{RESULTS_FILE}.bak-<n>), or give another --out")
_SQLITE_MAGIC = b"SQLite format 3\x00"
_SIDE_FILES = ("-wal", "-shm")
#: Every file SQLite writes for the database (the database, its WAL, shared memory and rollback journal).
DATABASE_FILES = tuple(RESULTS_FILE + side for side in ("", *_SIDE_FILES, "-journal"))


class RecordError(LadrcError, RuntimeError):
    """Rows could not be recorded (the disk is full, a file size limit, an I/O error): the chunk's
    transaction is rolled back, what was committed before stays, and a rerun resumes."""


def _q(name: str) -> str:
    """A quoted SQL identifier."""
    return '"' + name.replace('"', '""') + '"'


def _columns(parameters: Iterable[str]) -> list[str]:
    """The ``results`` table's columns, in order."""
    return ["sample", *parameters, "controller", "joint", *METRIC_NAMES, "diverged", "status", "message"]


def _unusable(path: Path, why: str) -> StudyError:
    return StudyError(f"{path}: {why}; {RESTART_HINT}")


def _check_file(path: Path) -> None:
    """Refuse a results path that is not a regular file holding an SQLite database (empty is fine)."""
    if not path.is_file():
        raise _unusable(path, "not a regular file")
    with open(path, "rb") as fh:
        head = fh.read(len(_SQLITE_MAGIC))
    if head and head != _SQLITE_MAGIC:
        raise _unusable(path, "not an SQLite database")


def _connect(path: Path, *, read_only: bool = False) -> sqlite3.Connection:
    """Open the database and run SQLite's quick integrity check (``StudyError`` if it fails); nothing
    is written (:func:`_use_wal` switches the journal once the file is known to be ours)."""
    try:
        if read_only:
            conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=30.0, isolation_level=None)
        else:
            conn = sqlite3.connect(str(path), timeout=30.0, isolation_level=None)
        check = conn.execute("PRAGMA quick_check").fetchall()
    except sqlite3.DatabaseError as exc:
        raise _unusable(path, f"cannot be read as SQLite ({exc})") from None
    if check != [("ok",)]:
        conn.close()
        raise _unusable(path, f"damaged (SQLite's integrity check: {check[0][0]})")
    return conn


def _use_wal(conn: sqlite3.Connection) -> None:
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a committed chunk survives a killed process


def _tables(conn: sqlite3.Connection) -> set[str]:
    return {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def _meta(conn: sqlite3.Connection) -> dict[str, str]:
    return dict(conn.execute("SELECT key, value FROM meta").fetchall())


def _meta_json(meta: dict[str, str], key: str, path: Path) -> object:
    """``meta[key]`` parsed as JSON (``StudyError`` naming the key if absent or not JSON)."""
    if key not in meta:
        raise _unusable(path, f"meta.{key} is missing")
    try:
        return json.loads(meta[key])
    except (TypeError, ValueError):
        raise _unusable(path, f"meta.{key} is not valid JSON ({str(meta[key])[:40]!r})") from None


def _check_rows(conn: sqlite3.Connection, path: Path, keys: list[str]) -> None:
    """Refuse a ``results`` table holding a value its column cannot hold (text in a metric, a varied value
    that is not a number, a status that is not one of the three), naming the first one found."""
    bad = [(k, f"typeof({_q(k)}) NOT IN ('real', 'integer')") for k in keys]
    bad += [(m, f"typeof({_q(m)}) NOT IN ('real', 'integer', 'null')") for m in METRIC_NAMES]
    bad += [("sample", "typeof(sample) != 'integer'"), ("joint", "typeof(joint) != 'integer' OR joint < 1"),
            ("controller", "typeof(controller) != 'text'"), ("diverged", "diverged IS NOT 0 AND diverged IS NOT 1"),
            ("status", "status IS NULL OR status NOT IN ('ok', 'diverged', 'error')"),
            ("message", "typeof(message) NOT IN ('text', 'null')")]
    which = "CASE " + " ".join(f"WHEN {cond} THEN {i}" for i, (_, cond) in enumerate(bad)) + " END"
    value = "CASE " + " ".join(f"WHEN {cond} THEN quote({_q(c)})" for c, cond in bad) + " END"
    row = conn.execute(f"SELECT {which}, {value}, quote(sample), quote(controller), quote(joint) FROM results "
                       f"WHERE {' OR '.join(f'({cond})' for _, cond in bad)} LIMIT 1").fetchone()
    if row is not None:
        short = [v if len(v) <= 40 else v[:40] + "..." for v in row[1:]]
        raise _unusable(path, f"the results table is damaged: column {bad[row[0]][0]!r} holds {short[0]} (sample "
                        f"{short[1]}, controller {short[2]}, joint {short[3]})")


def _check_layout(conn: sqlite3.Connection, path: Path) -> tuple[dict[str, str], list[str]]:
    """The ``meta`` of an existing sweep database and its varied keys; ``StudyError`` where they or the
    ``results`` table's columns are missing or do not fit together."""
    tables = _tables(conn)
    if "meta" not in tables and "results" not in tables:
        raise _unusable(path, f"not a ladrc sweep database (tables: {', '.join(sorted(tables)) or 'none'})")
    if "meta" not in tables:
        raise _unusable(path, "no meta table (the study's fingerprint): cannot tell which study its rows belong to")
    meta = _meta(conn)
    if meta.get("format") != STORE_FORMAT:
        raise _unusable(path, f"not a ladrc sweep database (meta.format {meta.get('format')!r}, "
                        f"expected {STORE_FORMAT!r})")
    if not meta.get("fingerprint"):
        raise _unusable(path, "meta.fingerprint is missing: cannot tell which study its rows belong to")
    keys = _meta_json(meta, "parameters", path)
    if not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
        raise _unusable(path, f"meta.parameters: expected a list of names, got {keys!r}")
    if "study" in meta and not isinstance(_meta_json(meta, "study", path), dict):
        raise _unusable(path, "meta.study: expected a JSON object")
    if "results" in tables:
        cols, expected = [r[1] for r in conn.execute("PRAGMA table_info(results)")], _columns(keys)
        if cols != expected:
            missing, extra = [c for c in expected if c not in cols], [c for c in cols if c not in expected]
            raise _unusable(path, f"the results table's columns are not those of its study (missing {missing}, "
                            f"unexpected {extra})")
        _check_rows(conn, path, keys)
    return meta, keys


def set_aside(out_dir: Path) -> Path | None:
    """Move ``out_dir/results.sqlite`` (and its WAL, shared-memory and journal files) to
    ``results.sqlite.bak-<n>``, ``n`` the first unused number; returns the new path, or ``None`` when
    there was none of them. Each is renamed as it is (a link stays a link): nothing is written."""
    path = Path(out_dir) / RESULTS_FILE
    sides = [name[len(RESULTS_FILE):] for name in DATABASE_FILES]
    if not any(os.path.lexists(f"{path}{side}") for side in sides):
        return None
    n = 1
    while any(os.path.lexists(f"{path}.bak-{n}{side}") for side in sides):
        n += 1
    dest = Path(f"{path}.bak-{n}")
    for side in sides:
        if os.path.lexists(f"{path}{side}"):
            os.replace(f"{path}{side}", f"{dest}{side}")
    return dest


def study_info(study: Study) -> dict:
    """What a report needs to know about a study (stored as ``meta.study``)."""
    return {"name": study.name, "source": study.source, "parameters": list(study.parameter_keys),
            "grid": [p.key for p in study.parameters if p.is_grid],
            "controllers": list(study.controllers), "tolerance": {k: list(v) for k, v in study.tolerance.items()},
            "samples": study.samples, "grid_points": study.grid_points, "total": study.total, "seed": study.seed,
            "n": study.n, "engine": study.engine}


class ResultStore:
    """The results database of one study (see the module docstring).

    Use :meth:`open` to create or reopen it for a study (it refuses the results of
    another study and a damaged file), :meth:`done` for what is recorded, :meth:`write`
    to add outcomes.
    """

    def __init__(self, path: Path, conn: sqlite3.Connection, parameters: tuple[str, ...], n: int) -> None:
        self.path = path
        self._conn = conn
        self.parameters = parameters
        self.n = n
        cols = _columns(parameters)
        self._insert = (f"INSERT OR IGNORE INTO results ({', '.join(_q(c) for c in cols)}) "
                        f"VALUES ({', '.join('?' * len(cols))})")

    @classmethod
    def open(cls, out_dir: Path, study: Study) -> "ResultStore":
        """Create ``out_dir/results.sqlite`` for ``study``, or reopen it.

        Raises
        ------
        StudyError
            The output folder cannot be created; the file holds the results of another
            study (another nominal scenario, other varied quantities or another seed); it
            is not a usable sweep database (see the module docstring). One line, ending
            with what to do.
        """
        out_dir = Path(out_dir)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StudyError(f"{out_dir}: cannot create the output folder ({exc.strerror or exc})") from None
        path = out_dir / RESULTS_FILE
        for name in DATABASE_FILES:  # SQLite writes these in place: never through a link or into a FIFO
            problem = output_problem(out_dir / name)
            if problem is not None:
                raise _unusable(out_dir / name, problem)
        if not (path.exists() or path.is_symlink()):
            try:  # created whole (tables and study): a new database appears complete, or not at all
                write_output(path, lambda tmp: cls._create(tmp, study), exclusive=True)
            except FileExistsError:
                pass  # another run created it meanwhile: opened and checked as any existing one
            except (OSError, sqlite3.DatabaseError) as exc:
                raise StudyError(f"{path}: cannot write ({getattr(exc, 'strerror', None) or exc})") from None
        _check_file(path)
        conn = _connect(path)
        try:
            if _tables(conn):  # an existing database: checked before anything is written to it
                _check_layout(conn, path)
            _use_wal(conn)
            cls._prepare(conn, path, study)
        except sqlite3.DatabaseError as exc:  # a read-only folder or file, a full disk
            conn.close()
            raise StudyError(f"{path}: cannot write ({exc})") from None
        except BaseException:
            conn.close()
            raise
        return cls(path, conn, study.parameter_keys, study.n)

    @classmethod
    def _create(cls, tmp: Path, study: Study) -> None:
        """A new database for ``study`` at ``tmp`` (an empty file): its tables and description."""
        conn = sqlite3.connect(str(tmp), timeout=30.0, isolation_level=None)
        try:
            cls._prepare(conn, tmp, study)
        finally:
            conn.close()

    @staticmethod
    def _prepare(conn: sqlite3.Connection, path: Path, study: Study) -> None:
        """Check or create ``meta`` and ``results`` in one transaction, and record the study's description."""
        keys = study.parameter_keys
        conn.execute("BEGIN IMMEDIATE")
        try:
            tables = _tables(conn)
            if not tables:
                conn.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
                conn.executemany("INSERT INTO meta VALUES (?, ?)", [
                    ("format", STORE_FORMAT), ("fingerprint", study.fingerprint),
                    ("created", time.strftime("%Y-%m-%dT%H:%M:%S")), ("parameters", json.dumps(list(keys))),
                    ("metrics", json.dumps(list(METRIC_NAMES)))])
            meta, stored_keys = _check_layout(conn, path)
            if meta["fingerprint"] != study.fingerprint or stored_keys != list(keys):
                raise StudyError(f"{path}: holds the results of another study (other scenario, varied quantities "
                                 f"or seed); {RESTART_HINT}")
            if "results" not in tables:  # created now, or dropped since: its rows are run again
                params = "".join(f"{_q(k)} REAL, " for k in keys)
                metrics = ", ".join(f"{_q(m)} REAL" for m in METRIC_NAMES)
                conn.execute(f"CREATE TABLE results (sample INTEGER NOT NULL, {params}"
                             f"controller TEXT NOT NULL, joint INTEGER NOT NULL, {metrics}, "
                             "diverged INTEGER NOT NULL, status TEXT NOT NULL, message TEXT, "
                             "PRIMARY KEY (sample, controller, joint))")
            info = study_info(study)
            old = json.loads(meta.get("study", "{}"))
            # controllers run over the study's life, in first-seen order
            info["controllers"] = list(dict.fromkeys(old.get("controllers", []) + info["controllers"]))
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('study', ?)", (json.dumps(info),))
            conn.execute("INSERT OR REPLACE INTO meta VALUES ('study_text', ?)", (study.text,))
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    def done(self) -> set[tuple[int, str]]:
        """The ``(sample, controller)`` pairs recorded whole: one row per joint, none of them ``error``."""
        return set(self._conn.execute(
            "SELECT sample, controller FROM results GROUP BY sample, controller "
            "HAVING COUNT(DISTINCT joint) = ? AND MIN(joint) = 1 AND MAX(joint) = ? "
            "AND SUM(status = 'error') = 0", (self.n, self.n)).fetchall())

    def write(self, outcomes: Iterable[SampleOutcome]) -> int:
        """Record outcomes in one transaction; returns the number of rows added.

        Rows already recorded are kept (duplicates are ignored), except the ``error`` rows of
        a pair that is written again: those are replaced (a failed sample is retried).

        Raises
        ------
        RecordError
            The transaction could not be committed (disk full, file size limit, I/O error): it is
            rolled back, the rows committed before stay.
        """
        outcomes = list(outcomes)
        rows = []
        for o in outcomes:
            for j in range(o.metrics.shape[1]):
                ms = [None if not np.isfinite(x) else float(x) for x in o.metrics[:, j]]
                rows.append((o.sample, *o.values, o.controller, j + 1, *ms, int(o.status == "diverged"), o.status,
                             o.message))
        pairs = sorted({(o.sample, o.controller) for o in outcomes})
        try:
            self._conn.execute("BEGIN IMMEDIATE")
            try:
                self._conn.executemany("DELETE FROM results WHERE sample = ? AND controller = ? "
                                       "AND status = 'error'", pairs)
                before = self._conn.total_changes
                self._conn.executemany(self._insert, rows)
                added = self._conn.total_changes - before
                self._conn.execute("COMMIT")
            except BaseException:
                if self._conn.in_transaction:
                    self._conn.execute("ROLLBACK")
                raise
        except sqlite3.OperationalError as exc:
            raise RecordError(f"{self.path}: cannot record samples ({exc}; the disk may be full or a file size "
                              f"limit reached)") from None
        return added

    def close(self) -> None:
        """Close the database."""
        self._conn.close()


@dataclass(frozen=True)
class SweepResults:
    """Every recorded row of a sweep, as arrays (``R`` rows), with the study's description.

    Attributes
    ----------
    info : dict
        :func:`study_info` of the last run (name, parameters, controllers, tolerance, ...).
    sample : ndarray, shape (R,), int
    values : ndarray, shape (R, P)
        The varied values, columns in ``info["parameters"]`` order.
    controller : ndarray, shape (R,), str
    joint : ndarray, shape (R,), int, 1-based
    metrics : ndarray, shape (R, len(METRIC_NAMES)), ``nan`` where NULL
    status : ndarray, shape (R,), str
    message : ndarray, shape (R,), object (str or None)
    """

    info: dict
    sample: np.ndarray
    values: np.ndarray
    controller: np.ndarray
    joint: np.ndarray
    metrics: np.ndarray
    status: np.ndarray
    message: np.ndarray

    @property
    def parameters(self) -> tuple[str, ...]:
        """The varied quantities' keys."""
        return tuple(self.info["parameters"])

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers present, in the study's order."""
        present = set(self.controller.tolist())
        return tuple(c for c in self.info["controllers"] if c in present)


def _read(out_dir: Path) -> tuple[dict, list[str], list[tuple]]:
    """``meta.study`` (parameters filled in), the varied keys and every row of ``results``, in key order."""
    path = Path(out_dir) / RESULTS_FILE
    if not (path.exists() or path.is_symlink()):
        raise StudyError(f"{out_dir}: no sweep results ({RESULTS_FILE} not found)")
    _check_file(path)
    try:  # a read-write connection cleans up the WAL files on close; read-only where it must
        conn = _connect(path)
    except StudyError:
        conn = _connect(path, read_only=True)
    try:
        meta, keys = _check_layout(conn, path)
        if "study" not in meta:
            raise _unusable(path, "meta.study is missing")
        info = json.loads(meta["study"])
        if "results" not in _tables(conn):
            raise _unusable(path, "no results table")
        rows = conn.execute(f"SELECT {', '.join(_q(c) for c in _columns(keys))} FROM results "
                            "ORDER BY sample, controller, joint").fetchall()
    except sqlite3.DatabaseError as exc:
        raise _unusable(path, f"cannot be read ({exc})") from None
    finally:
        conn.close()
    info["parameters"] = keys
    return info, keys, rows


def load_results(out_dir: Path) -> SweepResults:
    """Read ``out_dir/results.sqlite`` (see :class:`ResultStore`).

    Raises
    ------
    StudyError
        No sweep results in that folder, or a file that is not a usable sweep database.
    """
    info, keys, rows = _read(out_dir)
    P, M = len(keys), len(METRIC_NAMES)
    if rows:
        sample = np.array([r[0] for r in rows], dtype=np.int64)
        values = np.array([r[1:1 + P] for r in rows], dtype=float).reshape(len(rows), P)
        controller = np.array([r[1 + P] for r in rows], dtype=object)
        joint = np.array([r[2 + P] for r in rows], dtype=np.int64)
        metrics = np.array([[np.nan if x is None else x for x in r[3 + P:3 + P + M]] for r in rows], dtype=float)
        status = np.array([r[4 + P + M] for r in rows], dtype=object)
        message = np.array([r[5 + P + M] for r in rows], dtype=object)
    else:
        sample, joint = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        values, metrics = np.zeros((0, P)), np.zeros((0, M))
        controller = status = message = np.zeros(0, dtype=object)
    return SweepResults(info, sample, values, controller, joint, metrics, status, message)


def export_results(out_dir: Path, format: TableFormat, dest_dir: Path | None = None) -> Path:
    """Write the ``results`` table of ``out_dir`` as ``results.csv`` or ``results.parquet``.

    The columns are those of the database (module docstring), typed: ``sample``, ``joint`` and
    ``diverged`` integers, the varied values and metrics ``Float64`` (empty in CSV, null in
    Parquet where the database has ``NULL``), ``controller``, ``status`` and ``message`` strings.

    Parameters
    ----------
    out_dir : Path
        The sweep's output folder.
    format : {"csv", "parquet"}
    dest_dir : Path, optional
        Where to write (default ``out_dir``).

    Returns
    -------
    Path
        The file written.
    """
    import polars as pl

    if format not in TABLE_FORMATS:
        raise ValueError(f"format: expected one of {', '.join(TABLE_FORMATS)}, got {format!r}")
    _, keys, rows = _read(out_dir)
    cols = _columns(keys)
    types = {"sample": pl.Int64, "controller": pl.String, "joint": pl.Int64, "diverged": pl.Int64,
             "status": pl.String, "message": pl.String}
    schema = {c: types.get(c, pl.Float64) for c in cols}
    frame = pl.DataFrame(rows, schema=schema, orient="row")
    dest = (Path(out_dir) if dest_dir is None else Path(dest_dir)) / f"results.{format}"
    if format == "csv":
        def write(tmp: Path) -> None:
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write(csv_header(cols) + "\n")
                frame.write_csv(f, include_header=False)

        return write_output(dest, write)
    return write_output(dest, frame.write_parquet)
