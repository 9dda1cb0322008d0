"""Running a study's samples: in this process on every core by default, or on Dask (a local cluster or a
running one).

* Default (no scheduler, ``workers`` not given): no Dask; the samples run in
  this process on one thread per core (:mod:`.batch`: the kernels release the
  GIL, what the samples share is prepared once), recorded chunk by chunk by this
  process.
* ``workers=0``: the same in one thread, one sample after another (for
  debugging and profiling).
* ``workers=N >= 1``: ``distributed.LocalCluster(n_workers=N, threads_per_worker=1,
  processes=True)`` started inside this process and closed at the end; more
  workers than the cores available are capped (with a note).
* ``scheduler="tcp://host:8786"`` (or the standard ``DASK_SCHEDULER_ADDRESS``
  environment variable): ``distributed.Client(address)`` on a cluster started
  elsewhere (``dask scheduler`` + ``dask worker``); the workers need this package
  installed and the study's files (a URDF given by path) at the same paths. The
  address is checked first (:func:`check_scheduler_address`); a scheduler that does
  not answer fails after :data:`CONNECT_TIMEOUT_S`.

On Dask, the samples still to run (those not yet in the results database) are sent in
chunks (:func:`.batch.run_chunk` is the Dask task); results come back with
``as_completed`` and the client process is the only writer. A chunk that fails
as a whole (a worker process died) is not recorded: running the same command
again runs it. A failed sample (one whose controller raised) is recorded with
status ``error``, counted (:attr:`SweepRun.errors`, the run is not
:attr:`~SweepRun.complete`) and run again by the next run.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


from ..compiled.batch import available_cores
from ..files import same_file, write_output
from ..compiled.layout import LANES
from .batch import iter_chunks, run_chunk, use_lanes
from .store import ResultStore, set_aside
from .sweep import SampleOutcome, Study, StudyError, engine_runner, run_samples, sample_table

#: Name of the copy of the study file written next to the results.
STUDY_COPY = "study.toml"

#: ``progress(done, total, diverged, errors)``: samples finished so far in this run.
ProgressFn = Callable[[int, int, int, int], None]
#: Seconds to wait for a scheduler given by address to answer.
CONNECT_TIMEOUT_S = 5.0
#: Seconds to wait for the workers of such a scheduler to join.
WORKER_TIMEOUT_S = 60.0
#: How long a scheduler that accepted the TCP connection has to send its handshake (s).
ANSWER_TIMEOUT_S = 10.0
#: Address schemes of Dask's communication layer.
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
_ADDRESS = re.compile(r"^(?:(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*)://)?"
                      r"(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_][A-Za-z0-9_.-]*):(?P<port>[0-9]{1,5})$")


@dataclass(frozen=True)
class SweepRun:
    """What one invocation of :func:`run_sweep` did.

    Attributes
    ----------
    total : int
        Samples in the study.
    reused : int
        Samples already recorded before this run (not run again).
    ran : int
        Samples run and recorded by this run.
    lost : int
        Samples whose chunk failed as a whole (not recorded; a rerun retries them).
    wall_s : float
        Wall time of this run, cluster start included (s).
    compute_s : float
        Wall time from the first chunk sent to the last one received (s).
    workers : int
        Worker processes, or with ``where = "in-process"`` the threads of this process.
    where : str
        ``"LocalCluster"``, the scheduler's address, or ``"in-process"``.
    engine : str
        The simulator path used (``"compiled"`` or ``"pinocchio"``).
    busy_cores : float or None
        Worker CPU time over ``compute_s``: how many cores the workers kept busy.
    diverged, errors : int
        Samples of this run with at least one diverged (failed) controller. Failed samples are
        recorded with status ``error`` and run again by the next run.
    lost_reason : str or None
    first_error : str or None
        The message of one failed sample (``"sample S, CONTROLLER: ..."``), when there was one.
    """

    total: int
    reused: int
    ran: int
    lost: int
    wall_s: float
    compute_s: float
    workers: int
    where: str
    engine: str
    busy_cores: float | None
    diverged: int
    errors: int
    lost_reason: str | None = None
    first_error: str | None = None

    @property
    def samples_per_s(self) -> float:
        """Samples of this run per second of wall time (``nan`` when none ran)."""
        return self.ran / self.wall_s if self.ran and self.wall_s > 0 else math.nan

    @property
    def complete(self) -> bool:
        """True when every sample of the study is recorded and none failed."""
        return self.lost == 0 and self.errors == 0


def local_workers(workers: int | None, notify: Callable[[str], None] | None = None) -> int:
    """Worker processes of a local cluster: ``workers`` (default: the cores), at most the cores available
    (``notify`` is told when it caps)."""
    cores = available_cores()
    if workers is None:
        return cores
    if workers > cores:
        if notify is not None:
            notify(f"--workers {workers}: capped at the {cores} core(s) available")
        return cores
    return workers


def check_scheduler_address(address: str, source: str = "scheduler") -> str:
    """``address`` if it reads as a Dask scheduler address (``[scheme://]host:port``, the scheme one of
    :data:`SCHEDULER_SCHEMES`, the port 1..65535), else ``StudyError`` naming ``source`` and the value."""
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    ok = (m is not None and (m.group("scheme") or "tcp").lower() in SCHEDULER_SCHEMES
          and 1 <= int(m.group("port")) <= 65535)
    if not ok:
        raise StudyError(f"{source}: expected a Dask scheduler address such as tcp://10.0.0.5:8786 "
                         f"(schemes: {', '.join(SCHEDULER_SCHEMES)}), got {address!r}")
    return address.strip()


def scheduler_address(scheduler: str | None) -> str | None:
    """The scheduler to use: ``scheduler``, else ``DASK_SCHEDULER_ADDRESS`` (Dask's own setting), else ``None``;
    checked by :func:`check_scheduler_address` (the message names where the address came from)."""
    if scheduler is not None:
        return check_scheduler_address(scheduler, "--scheduler")
    env = os.environ.get("DASK_SCHEDULER_ADDRESS")
    if env:
        return check_scheduler_address(env, "DASK_SCHEDULER_ADDRESS")
    try:
        import dask

        configured = dask.config.get("scheduler-address", None) or None
    except ImportError:  # pragma: no cover
        return None
    return None if configured is None else check_scheduler_address(configured, "dask config scheduler-address")


def _check_answers(address: str, timeout_s: float = ANSWER_TIMEOUT_S) -> None:
    """For a ``tcp://`` address: a scheduler sends its handshake as soon as it accepts a connection;
    ``StudyError`` when one accepts and sends nothing within ``timeout_s`` (Dask's own connect then
    waits without a limit). Refused or unreachable addresses are left to Dask's message."""
    import socket

    m = _ADDRESS.match(address)
    if m is None or (m.group("scheme") or "tcp").lower() != "tcp":
        return
    host = m.group("host").strip("[]")
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, int(m.group("port"))), timeout=timeout_s)
    except OSError:
        return
    try:
        sock.settimeout(max(0.1, deadline - time.monotonic()))
        sock.recv(1)
    except socket.timeout:
        raise StudyError(f"scheduler {address!r}: accepted the connection but did not answer within "
                         f"{timeout_s:g} s (not a Dask scheduler, or a stuck one)") from None
    except OSError:
        return
    finally:
        sock.close()


def open_client(workers: int | None = None, scheduler: str | None = None, *,
                timeout_s: float = WORKER_TIMEOUT_S, notify: Callable[[str], None] | None = None):
    """A Dask client and, for the default local cluster, the cluster it owns.

    Parameters
    ----------
    workers : int, optional
        Worker processes of the local cluster (default and at most: the cores available,
        :func:`local_workers`). With a scheduler, the number of workers to wait for (default 1).
    scheduler : str, optional
        Address of a running scheduler (default: ``DASK_SCHEDULER_ADDRESS`` if set).
    timeout_s : float, s
        How long to wait for the workers of a scheduler to join (connecting waits
        :data:`CONNECT_TIMEOUT_S`).
    notify : callable, optional
        ``notify(message)`` for notes (workers capped).

    Returns
    -------
    (client, cluster_or_None, where)

    Raises
    ------
    StudyError
        A malformed scheduler address, a scheduler that does not answer, no worker joining.
    """
    address = scheduler_address(scheduler)
    from distributed import Client, LocalCluster

    if address:
        _check_answers(address)
        try:
            client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
        except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, or ValueError from the comm layer
            raise StudyError(f"scheduler {address!r}: cannot connect within {CONNECT_TIMEOUT_S:g} s "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
        try:
            client.wait_for_workers(max(1, workers or 1), timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise StudyError(f"scheduler {address!r}: no worker joined within {timeout_s:g} s ({exc})") from None
        return client, None, address
    n = local_workers(workers, notify)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    client = Client(cluster)
    return client, cluster, "LocalCluster"


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def default_chunk_size(todo: int, workers: int) -> int:
    """Samples per task: at least 8 tasks per worker, at most 10 samples a task."""
    return int(min(10, max(1, todo // max(1, 8 * workers))))


def default_threads(remaining: int) -> int:
    """Threads for an in-process study of ``remaining`` samples: one per core available (both kernels,
    ahead-of-time or JIT, release the GIL), one for a single sample or a single core."""
    cores = available_cores()
    return 1 if cores == 1 or remaining < 2 else cores


def pending_samples(study: Study, store: ResultStore) -> list[int]:
    """Samples with at least one selected controller not yet recorded, in order."""
    done = store.done()
    return [s for s in range(study.total) if any((s, c) not in done for c in study.controllers)]


def run_sweep(study: Study, out_dir: Path, *, workers: int | None = None, scheduler: str | None = None,
              chunk_size: int | None = None, progress: ProgressFn | None = None, restart: bool = False,
              notify: Callable[[str], None] | None = None) -> SweepRun:
    """Run every sample of ``study`` not yet recorded in ``out_dir``, recording each chunk as it finishes.

    Parameters
    ----------
    study : Study
    out_dir : Path
        Output folder: ``results.sqlite`` (:mod:`.store`) and a copy of the study file.
    workers : int, optional
        Default: this process, one thread per core available (:mod:`.batch`); ``0``: this process, one
        thread; ``N >= 1``: a local Dask cluster of ``N`` worker processes (at most the cores
        available). With a scheduler: the number of workers to wait for before starting (default 1).
    scheduler : str, optional
        A running Dask scheduler (default: ``DASK_SCHEDULER_ADDRESS`` if set, else none: ``workers``
        decides).
    chunk_size : int, optional
        Samples per task (default :func:`default_chunk_size`).
    progress : callable, optional
        ``progress(done, total, diverged, errors)``: once before the first chunk, then after each
        chunk's rows are committed.
    restart : bool
        Set an existing ``results.sqlite`` aside (:func:`~.store.set_aside`) and start over.
    notify : callable, optional
        ``notify(message)`` for notes (the file set aside, workers capped).

    Raises
    ------
    StudyError
        ``out_dir`` holds another study's results or an unusable results file (the message
        says to use ``restart``), or the scheduler cannot be used.

    Returns
    -------
    SweepRun
    """
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    address = None if workers == 0 else scheduler_address(scheduler)  # a bad address fails before anything
    if restart:
        try:
            moved = set_aside(out_dir)
        except OSError as exc:
            raise StudyError(f"{out_dir}: cannot set the old results aside ({exc.strerror or exc})") from None
        if moved is not None and notify is not None:
            notify(f"--restart: the old results are kept as {moved}")
    store = ResultStore.open(out_dir, study)
    try:
        copy = out_dir / STUDY_COPY
        try:  # the study run from its own copy (DIR/study.toml, or a link to it) leaves it as it is
            if study.source.startswith("builtin:") or not same_file(study.source, copy):
                write_output(copy, study.text)
        except OSError as exc:
            raise StudyError(f"{out_dir / STUDY_COPY}: cannot write the copy of the study file "
                             f"({exc.strerror or exc})") from None
        _, engine = engine_runner(study.engine)
        todo = pending_samples(study, store)
        reused = study.total - len(todo)
        counts = {"done": 0, "diverged": 0, "errors": 0}
        first_error: list[str] = []

        def record(outcomes: list[SampleOutcome], n_samples: int) -> None:
            store.write(outcomes)
            by_sample: dict[int, set[str]] = {}
            for o in outcomes:
                by_sample.setdefault(o.sample, set()).add(o.status)
                if o.status == "error" and not first_error:
                    first_error.append(f"sample {o.sample}, {o.controller}: {o.message}")
            counts["done"] += n_samples
            counts["diverged"] += sum("diverged" in s for s in by_sample.values())
            counts["errors"] += sum("error" in s for s in by_sample.values())
            if progress is not None:
                progress(counts["done"], len(todo), counts["diverged"], counts["errors"])

        if not todo:
            return SweepRun(study.total, reused, 0, 0, time.perf_counter() - t0, 0.0, 0, "nothing to run", engine,
                            None, 0, 0)
        values = sample_table(study, todo)
        if workers == 0 or (workers is None and address is None):
            if progress is not None:
                progress(0, len(todo), 0, 0)
            t1, c1 = time.perf_counter(), _cpu_seconds()
            threads = 1
            if study.engine == "pinocchio":
                size = chunk_size or 1
                for i in range(0, len(todo), size):
                    record(run_samples(study, todo[i:i + size], values[i:i + size]), len(todo[i:i + size]))
            else:
                lanes = use_lanes(study, len(todo))
                threads = 1 if workers == 0 else default_threads(len(todo))
                size = chunk_size or (LANES if lanes else 1 if threads == 1
                                      else default_chunk_size(len(todo), threads))
                for outcomes, count in iter_chunks(study, todo, values, threads=threads,
                                                   chunk_size=size, lanes=lanes):
                    record(outcomes, count)
            compute = time.perf_counter() - t1
            busy = (_cpu_seconds() - c1) / compute if compute > 0 else None
            return SweepRun(study.total, reused, counts["done"], 0, time.perf_counter() - t0, compute, threads,
                            "in-process", engine, busy, counts["diverged"], counts["errors"], None,
                            (first_error or [None])[0])
        run = _run_on_dask(study, todo, values, reused, counts, record, t0, engine, workers, address,
                           chunk_size, progress, notify)
        return dataclasses.replace(run, first_error=(first_error or [None])[0])
    finally:
        store.close()


def _run_on_dask(study, todo, values, reused, counts, record, t0, engine, workers, scheduler, chunk_size, progress,
                 notify):
    from distributed import as_completed

    client, cluster, where = open_client(workers, scheduler, notify=notify)
    lost, reason = 0, None
    try:
        n_workers = len(client.nthreads())
        size = chunk_size or (LANES if use_lanes(study, len(todo)) else default_chunk_size(len(todo), n_workers))
        study_f = client.scatter(study, broadcast=True, hash=False)
        cpu0 = client.run(_cpu_seconds)
        if progress is not None:  # the bar starts once the cluster is up
            progress(0, len(todo), 0, 0)
        t1 = time.perf_counter()
        tag = f"ladrc-sweep-{study.fingerprint[:12]}-{os.getpid()}-{time.monotonic_ns()}"
        chunks, futures = {}, []
        for i in range(0, len(todo), size):
            idx = todo[i:i + size]
            fut = client.submit(run_chunk, study_f, idx, values[i:i + size], pure=False,
                                key=f"{tag}-{idx[0]}")
            chunks[fut.key] = len(idx)
            futures.append(fut)
        for fut in as_completed(futures):
            n = chunks[fut.key]
            try:
                outcomes = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost chunk is retried by the next run
                lost += n
                reason = f"{type(exc).__name__}: {exc}"
                fut.release()
                continue
            record(outcomes, n)
            fut.release()
        compute = time.perf_counter() - t1
        cpu1 = client.run(_cpu_seconds)
        busy = sum(cpu1[w] - cpu0[w] for w in cpu1 if w in cpu0) / compute if compute > 0 else None
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return SweepRun(study.total, reused, counts["done"], lost, time.perf_counter() - t0, compute, n_workers, where,
                    engine, busy, counts["diverged"], counts["errors"], reason)


def summary_line(run: SweepRun) -> str:
    """The closing note: wall time, samples per second, where and how it ran."""
    if run.ran == 0 and run.lost == 0:
        return f"all {run.total} samples were already recorded; nothing to run"
    busy = "" if run.busy_cores is None else f", workers busy {run.busy_cores:.2f} cores"
    where = {"in-process": f"this process, {run.workers} thread(s)",
             "LocalCluster": f"LocalCluster, {run.workers} worker process(es)"}.get(
        run.where, f"scheduler {run.where}, {run.workers} worker(s)")
    text = (f"{run.ran} samples in {run.wall_s:.1f} s ({run.samples_per_s:.2f} samples/s; "
            f"{run.compute_s:.1f} s computing) on {where}, engine {run.engine}{busy}; "
            f"{run.reused} already recorded, {run.diverged} with a divergence, {run.errors} with an error")
    if run.lost:
        text += f"; {run.lost} samples LOST ({run.lost_reason}): run the same command again to run them"
    if run.errors:
        text += f"; {run.errors} samples FAILED (recorded as errors; the next run retries them)"
    return text
