"""Sweep results on disk: one SQLite database per output folder, ``DIR/results.sqlite``.

Table ``results``, one row per sample, controller and joint::

    sample INTEGER, "<varied key>" REAL ..., controller TEXT, joint INTEGER (1-based),
    rms_error REAL, ..., rms_torque REAL (NULL where undefined, diverged or failed),
    diverged INTEGER (0/1), status TEXT ('ok' | 'diverged' | 'error'), message TEXT,
    PRIMARY KEY (sample, controller, joint)

The rows of one chunk of samples are written in one transaction (a sample is
either wholly there or absent) and the primary key makes every
``(sample, controller, joint)`` unique, so a killed run leaves only complete
samples and a rerun adds only the missing ones. The journal is SQLite's WAL: a
reader (pandas, polars, ``sqlite3``) can open the file while a sweep writes.
Table ``meta`` holds the study's fingerprint, its file and what the report needs.

Reading it elsewhere::

    import sqlite3, pandas as pd
    df = pd.read_sql("SELECT * FROM results", sqlite3.connect("DIR/results.sqlite"))
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import METRIC_NAMES
from .sweep import SampleOutcome, Study, StudyError

#: The database's file name inside a sweep's output folder.
RESULTS_FILE = "results.sqlite"
#: Layout version of the database.
STORE_FORMAT = "ladrc-sweep-1"


def _q(name: str) -> str:
    """A quoted SQL identifier."""
    return '"' + name.replace('"', '""') + '"'


def _connect(path: Path) -> sqlite3.Connection:
    conn = sqlite3.connect(str(path), timeout=30.0, isolation_level=None)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: a committed chunk survives a killed process
    return conn


def _meta(conn: sqlite3.Connection) -> dict[str, str]:
    return dict(conn.execute("SELECT key, value FROM meta").fetchall())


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
    another study), :meth:`done` for what is recorded, :meth:`write` to add outcomes.
    """

    def __init__(self, path: Path, conn: sqlite3.Connection, parameters: tuple[str, ...]) -> None:
        self.path = path
        self._conn = conn
        self.parameters = parameters
        cols = ["sample", *parameters, "controller", "joint", *METRIC_NAMES, "diverged", "status", "message"]
        self._insert = (f"INSERT OR IGNORE INTO results ({', '.join(_q(c) for c in cols)}) "
                        f"VALUES ({', '.join('?' * len(cols))})")

    @classmethod
    def open(cls, out_dir: Path, study: Study) -> "ResultStore":
        """Create ``out_dir/results.sqlite`` for ``study``, or reopen it.

        Raises
        ------
        StudyError
            The folder holds the results of another study (another nominal scenario,
            other varied quantities or another seed).
        """
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / RESULTS_FILE
        conn = _connect(path)
        conn.execute("CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
        meta = _meta(conn)
        keys = study.parameter_keys
        if meta:
            if meta.get("format") != STORE_FORMAT or meta.get("fingerprint") != study.fingerprint:
                conn.close()
                raise StudyError(f"{path}: holds the results of another study (other scenario, varied quantities, "
                                 "seed or format); give another --out folder, or delete this one")
        else:
            cols = ", ".join([f"{_q(k)} REAL" for k in keys])
            metrics = ", ".join(f"{_q(m)} REAL" for m in METRIC_NAMES)
            conn.execute("BEGIN IMMEDIATE")
            conn.execute(f"CREATE TABLE IF NOT EXISTS results (sample INTEGER NOT NULL, {cols + ', ' if cols else ''}"
                         f"controller TEXT NOT NULL, joint INTEGER NOT NULL, {metrics}, "
                         "diverged INTEGER NOT NULL, status TEXT NOT NULL, message TEXT, "
                         "PRIMARY KEY (sample, controller, joint))")
            conn.executemany("INSERT OR IGNORE INTO meta VALUES (?, ?)", [
                ("format", STORE_FORMAT), ("fingerprint", study.fingerprint), ("created", time.strftime("%Y-%m-%dT%H:%M:%S")),
                ("parameters", json.dumps(list(keys))), ("metrics", json.dumps(list(METRIC_NAMES)))])
            conn.execute("COMMIT")
        info = study_info(study)
        old = json.loads(_meta(conn).get("study", "{}"))
        # controllers run over the study's life, in first-seen order
        info["controllers"] = list(dict.fromkeys(old.get("controllers", []) + info["controllers"]))
        conn.execute("INSERT OR REPLACE INTO meta VALUES ('study', ?)", (json.dumps(info),))
        conn.execute("INSERT OR REPLACE INTO meta VALUES ('study_text', ?)", (study.text,))
        return cls(path, conn, keys)

    def done(self) -> set[tuple[int, str]]:
        """The ``(sample, controller)`` pairs already recorded."""
        return set(self._conn.execute("SELECT DISTINCT sample, controller FROM results").fetchall())

    def write(self, outcomes: Iterable[SampleOutcome]) -> int:
        """Record outcomes in one transaction; returns the number of rows added (duplicates are ignored)."""
        rows = []
        for o in outcomes:
            for j in range(o.metrics.shape[1]):
                ms = [None if not np.isfinite(x) else float(x) for x in o.metrics[:, j]]
                rows.append((o.sample, *o.values, o.controller, j + 1, *ms, int(o.status == "diverged"), o.status,
                             o.message))
        before = self._conn.total_changes
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.executemany(self._insert, rows)
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        return self._conn.total_changes - before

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


def load_results(out_dir: Path) -> SweepResults:
    """Read ``out_dir/results.sqlite`` (see :class:`ResultStore`).

    Raises
    ------
    StudyError
        No sweep results in that folder.
    """
    path = Path(out_dir) / RESULTS_FILE
    if not path.is_file():
        raise StudyError(f"{out_dir}: no sweep results ({RESULTS_FILE} not found)")
    try:  # a read-write connection cleans up the WAL files on close; read-only where it must
        conn = sqlite3.connect(str(path), timeout=30.0)
        conn.execute("SELECT 1 FROM meta LIMIT 1")
    except sqlite3.OperationalError:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=30.0)
    try:
        meta = _meta(conn)
        if meta.get("format") != STORE_FORMAT or "study" not in meta:
            raise StudyError(f"{path}: not a ladrc sweep database (format {meta.get('format')!r})")
        info = json.loads(meta["study"])
        keys = json.loads(meta["parameters"])
        cols = ["sample", *keys, "controller", "joint", *METRIC_NAMES, "status", "message"]
        rows = conn.execute(f"SELECT {', '.join(_q(c) for c in cols)} FROM results "
                            "ORDER BY sample, controller, joint").fetchall()
    except sqlite3.DatabaseError as exc:
        raise StudyError(f"{path}: cannot read ({exc})") from None
    finally:
        conn.close()
    P, M = len(keys), len(METRIC_NAMES)
    if rows:
        sample = np.array([r[0] for r in rows], dtype=np.int64)
        values = np.array([r[1:1 + P] for r in rows], dtype=float).reshape(len(rows), P)
        controller = np.array([r[1 + P] for r in rows], dtype=object)
        joint = np.array([r[2 + P] for r in rows], dtype=np.int64)
        metrics = np.array([[np.nan if x is None else x for x in r[3 + P:3 + P + M]] for r in rows], dtype=float)
        status = np.array([r[3 + P + M] for r in rows], dtype=object)
        message = np.array([r[4 + P + M] for r in rows], dtype=object)
    else:
        sample, joint = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        values, metrics = np.zeros((0, P)), np.zeros((0, M))
        controller = status = message = np.zeros(0, dtype=object)
    info["parameters"] = keys
    return SweepResults(info, sample, values, controller, joint, metrics, status, message)
