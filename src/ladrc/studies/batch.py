"""A study's samples at the speed of the kernel: one process, every core, many samples per instruction.

What the samples of a study share is prepared once per process (:class:`Template`): the arm loaded
from its URDF, and per controller and substep count the tabulated reference, disturbance and sensor
noise. What a sample varies is applied to that: its scenario dict (:func:`.sweep.variant`) is built on
the loaded arm (:func:`ladrc.scenario.build` with ``links=``: payload, friction, drives, link masses,
controller gains and ``b0``), its kernel arguments reuse the shared tables
(:func:`ladrc.compiled.simulate.prepare` with ``tables=``).

Then the runs of a block of :data:`~ladrc.compiled.layout.LANES` consecutive samples that can share a
call (same controller type and law, timing, sensor constants, friction options:
:func:`ladrc.compiled.lanes_pack.lane_key`) go to the batch kernel
(:func:`ladrc.compiled.lanes_kernel.closed_loop_lanes`) together, the samples as the innermost axis of
every array, so that each instruction advances several samples. It calls the single-run kernel's own
per-sample functions and the lane versions of the dynamics generated from the single-run source
(:mod:`ladrc.compiled.lanes`): each lane gives its single run's rows bit for bit
(``tests/test_lanes.py``). The metrics of a call are summed in the kernel as it runs, no rows logged
(:func:`ladrc.compiled.lanes_pack.sums_metrics`: :func:`~ladrc.analysis.compute_metrics`' values bit for
bit), or, for a step reference or a one-joint arm, computed from the logged rows of all its lanes at
once. A run the lanes cannot take (a LADRC with a model, a block less than half full) runs on the
single-run kernel. The blocks go to one thread per core, one task per block and controller (the kernels
release the GIL).

Data flows one way: study → :func:`iter_chunks` (samples in order, in chunks of blocks) → outcomes per
chunk (:class:`~.sweep.SampleOutcome`, the rows of :mod:`.store`).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..analysis import METRIC_NAMES, compute_metrics
from ..robot import Robot, load_builtin, load_urdf
from ..scenario import build, parse_scenario
from ..scenario.build import Setup
from ..scenario.load import LoadedScenario
from .sweep import SampleOutcome, Study, _with_link_masses, engine_runner, variant

#: Sections whose variation changes the tables the samples share (reference, initial state, sensor):
#: studies that vary them tabulate per sample.
PER_SAMPLE_TABLES = ("initial", "sensors")


@dataclass
class Template:
    """What every sample of one study shares, prepared once per process.

    Attributes
    ----------
    links : Robot
        The arm ``[robot]`` loads (``model`` or ``urdf``), before payload, friction and drives.
    share_tables : bool
        False when the study varies :data:`PER_SAMPLE_TABLES` (each sample tabulates its own).
    tables : dict
        ``(controller, substeps) -> (Inputs, noise)``: the kernel's reference, disturbance and noise
        tables (:func:`ladrc.compiled.simulate.prepare`'s ``tables``), filled by the first sample of each
        key (under ``lock``).
    """

    links: Robot
    share_tables: bool
    tables: dict = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)


_TEMPLATES: dict[str, Template] = {}


def template(study: Study) -> Template:
    """The :class:`Template` of ``study`` in this process (made at the first call)."""
    t = _TEMPLATES.get(study.fingerprint)
    if t is None:
        rob = study.nominal["robot"]
        kw = {"controlled": rob.get("controlled"), "locked": rob.get("locked")}
        links = load_urdf(rob["urdf"], **kw) if "urdf" in rob else load_builtin(rob.get("model", "paper-arm"), **kw)
        share = not any(p.section in PER_SAMPLE_TABLES for p in study.parameters)
        t = _TEMPLATES[study.fingerprint] = Template(links, share)
    return t


def sample_setup(study: Study, values: Sequence[float], tmpl: Template | None = None) -> Setup:
    """:func:`.sweep.build_sample` on the template's arm (the same :func:`~ladrc.scenario.build`, without
    loading the URDF again)."""
    tmpl = template(study) if tmpl is None else tmpl
    d, masses = variant(study, values)
    setup = build(LoadedScenario(parse_scenario(d, f"{study.source} (sample)"), study.base_dir, study.source),
                  links=tmpl.links)
    return setup if masses is None else _with_link_masses(setup, masses)


def _nan(study: Study) -> np.ndarray:
    return np.full((len(METRIC_NAMES), study.n), np.nan)


def _prepare_one(setup: Setup, name: str, tmpl: Template, chain: list):
    """The kernel arguments of one controller of ``setup`` (the template's tables reused):
    ``(args, result, case)``, or ``None`` when the compiled engine cannot run it. ``chain``: a list holding
    the sample's chain model once the first controller has extracted it (every controller of a sample
    runs on the same plant)."""
    from ..compiled.batch import setup_cases
    from ..compiled.simulate import prepare, unsupported_reason
    from ..simulation.simulate import as_plant

    c = setup_cases(setup, [name])[0]
    if unsupported_reason(c.plant, c.controller, c.reference, c.disturbance) is not None:
        return None
    timing = setup.timing  # the run's (its substeps key the tables)
    if not chain:
        from ..compiled.model import chain_from_pinocchio

        chain.append(chain_from_pinocchio(as_plant(c.plant).robot.model))
    key = (name, timing.substeps)
    shared = tmpl.tables.get(key) if tmpl.share_tables else None
    args, res = prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration, name=name,
                        reference_kind=c.reference_kind, sensor=c.sensor, max_speed=c.max_speed, chain=chain[0],
                        tables=shared, timing=timing)
    if tmpl.share_tables and shared is None:
        with tmpl.lock:
            tmpl.tables.setdefault(key, (args[3], args[2].noise))
    return args, res, c


def _finish(prepared, outcome):
    from ..compiled.simulate import finish, restore_controller

    args, res, c = prepared
    restore_controller(c.controller, args)
    return finish(res, outcome, c.name, float(c.sample_time), float(c.max_speed), "return")


def _run_one(setup: Setup, name: str, tmpl: Template, closed_loop, chain: list):
    """One controller of ``setup`` on the single-run kernel, or ``None`` when the compiled engine cannot
    run it (:func:`_prepare_one`)."""
    prepared = _prepare_one(setup, name, tmpl, chain)
    return None if prepared is None else _finish(prepared, closed_loop(*prepared[0]))


@dataclass(frozen=True)
class RunOutcome:
    """What a study keeps of one run: the divergence message, or the metrics (shape
    (len(METRIC_NAMES), n), :data:`~ladrc.analysis.METRIC_NAMES` order)."""

    diverged: str | None
    metrics: np.ndarray | None


def outcome_of(result) -> RunOutcome:
    """The :class:`RunOutcome` of a :class:`~ladrc.simulation.SimulationResult`."""
    if result.diverged:
        return RunOutcome(str(result.diverged), None)
    m = compute_metrics(result)
    return RunOutcome(None, np.array([getattr(m, k) for k in METRIC_NAMES], dtype=float))


def _lane_metrics(res, lanes: tuple, diverged: np.ndarray) -> np.ndarray:
    """:func:`~ladrc.analysis.compute_metrics` of every lane at once (the lanes' logs as the columns of one
    result): shape (len(METRIC_NAMES), n, LANES). The logs of the ``diverged`` lanes (bool, shape
    (LANES,)) are zeroed first: they have no metrics, and their values may overflow."""
    from ..compiled.layout import LANES

    logs = lanes[5]
    for a in (logs.q, logs.q_ref, logs.tau):
        a.reshape(a.shape[0], -1, LANES)[:, :, diverged] = 0.0
    m = compute_metrics(dataclasses.replace(res, q=logs.q, q_ref=logs.q_ref, tau=logs.tau))
    return np.array([getattr(m, k) for k in METRIC_NAMES], dtype=float).reshape(len(METRIC_NAMES), -1, LANES)


def run_lanes(prepared: Sequence[tuple], closed_loop, closed_loop_lanes, *, results: bool = False) -> list:
    """Several prepared runs (:func:`_prepare_one`'s triples), in order: those that can share a call of
    the batch kernel (:func:`ladrc.compiled.lanes_pack.lane_key`) ``LANES`` at a time, a group too small
    to fill half the lanes, and any run the lanes cannot take, on the single-run kernel.

    Returns one :class:`RunOutcome` per run (the metrics of a batch-kernel call summed in the kernel,
    :func:`~ladrc.compiled.lanes_pack.sums_supported`, else computed on all its lanes' rows at once), or
    with ``results`` its :class:`~ladrc.simulation.SimulationResult` (the lanes' logs copied
    out)."""
    from ..analysis.metrics import steady_state_rows
    from ..compiled.lanes_kernel import STATUS, STATUS_COLS, SUMS_ROWS
    from ..compiled.lanes_pack import (METRIC_LOGS, lane_key, lane_outcome, pack, sums_metrics, sums_supported,
                                       unpack, unsupported_lane_reason)
    from ..compiled.layout import LANES, OK

    out: list = [None] * len(prepared)
    loop = [closed_loop]

    def single(i: int) -> None:
        if loop[0] is None:  # (the batch path loads the single-run kernel only when it needs it)
            loop[0] = _kernel(2)
        r = _finish(prepared[i], loop[0](*prepared[i][0]))
        out[i] = r if results else outcome_of(r)

    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(prepared):
        if closed_loop_lanes is None or unsupported_lane_reason(p[0]) is not None:
            single(i)
        else:
            groups.setdefault(lane_key(p[0]), []).append(i)
    for idx in groups.values():
        for a in range(0, len(idx), LANES):
            block = idx[a:a + LANES]
            if 2 * len(block) < LANES:
                for i in block:
                    single(i)
                continue
            runs = [prepared[i][0] for i in block]
            res0 = prepared[block[0]][1]
            rows = res0.t.size
            summed = not results and sums_supported(res0.reference_kind)
            lanes = pack(runs, None if results else () if summed else METRIC_LOGS)
            status = np.zeros((LANES, STATUS_COLS))
            sums = np.zeros((SUMS_ROWS if summed else 0, lanes[4].x0.shape[1]))
            closed_loop_lanes(*lanes, status, sums, rows - steady_state_rows(rows))
            outcomes = [lane_outcome(status, lane) for lane in range(len(block))]
            if results:
                unpack(lanes, runs)
                for i, outcome in zip(block, outcomes):
                    out[i] = _finish(prepared[i], outcome)
                continue
            if summed:
                metrics = sums_metrics(sums, rows).reshape(-1, res0.n, LANES)
            else:
                metrics = _lane_metrics(res0, lanes, status[:, STATUS] != OK)
            for lane, (i, outcome) in enumerate(zip(block, outcomes)):
                if outcome[0] == OK:
                    out[i] = RunOutcome(None, metrics[:, :, lane].copy())
                else:  # the message of the divergence (the rows are not needed)
                    out[i] = RunOutcome(_finish(prepared[i], outcome).diverged, None)
    return out


def sample_results(study: Study, values: Sequence[float], closed_loop=None) -> dict:
    """Every selected controller's :class:`~ladrc.simulation.SimulationResult` on the sample of ``values``,
    as :func:`run_sample` computes them (a divergence returned in ``result.diverged``).

    Raises
    ------
    ScenarioError, RobotModelError, InputError
        The values do not make a valid sample, or a controller raised.
    """
    closed_loop = _kernel(1) if closed_loop is None else closed_loop
    tmpl = template(study)
    setup = sample_setup(study, values, tmpl)
    out, chain = {}, []
    for c in study.controllers:
        result = None if study.engine == "pinocchio" else _run_one(setup, c, tmpl, closed_loop, chain)
        out[c] = engine_runner(study.engine)[0](setup, c) if result is None else result
    return out


class BlockBuild:
    """The samples of one block, built on the template once for every task that runs one of its
    controllers (:func:`run_block` with ``built``): the first task to ask builds them, the others wait.

    :meth:`get` returns ``(values, setups, failed, chains)``: each sample's values (tuples), its
    :class:`~ladrc.scenario.build.Setup` (sample → setup), the message of each sample that could not be
    built (sample → message), and per sample a list that holds its chain model once extracted."""

    def __init__(self, study: Study, samples: Sequence[int], values: np.ndarray) -> None:
        self._args = (study, list(samples), values)
        self._lock = threading.Lock()
        self._built: tuple | None = None

    def get(self) -> tuple:
        with self._lock:
            if self._built is None:
                study, samples, values = self._args
                tmpl = template(study)
                vals = [tuple(float(v) for v in row) for row in np.asarray(values, dtype=float)]
                setups: dict[int, Setup] = {}
                failed: dict[int, str] = {}
                for s, v in zip(samples, vals):
                    try:
                        setups[s] = sample_setup(study, v, tmpl)
                    except Exception as exc:  # noqa: BLE001 - a failing sample is data
                        failed[s] = f"{type(exc).__name__}: {exc}"
                self._built = (vals, setups, failed, {s: [] for s in setups})
            return self._built


class _Builder:
    """A thread that builds :class:`BlockBuild` s in the order they are put (:meth:`put`), each once
    (a task that asks for a block first builds it itself; :meth:`BlockBuild.get` is locked); :meth:`stop`
    ends it after the block in hand."""

    def __init__(self) -> None:
        import queue

        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="ladrc-block-builder", daemon=True)
        self._thread.start()

    def put(self, built: BlockBuild) -> None:
        self._queue.put(built)

    def _run(self) -> None:
        while True:
            built = self._queue.get()
            if built is None or self._stopped:
                return
            built.get()  # (a sample that fails to build is recorded there, never raised)

    def stop(self) -> None:
        self._stopped = True
        self._queue.put(None)
        self._thread.join()


def run_block(study: Study, samples: Sequence[int], values: np.ndarray, closed_loop,
              closed_loop_lanes=None, *, controllers: Sequence[str] | None = None,
              built: BlockBuild | None = None) -> list[SampleOutcome]:
    """Every selected controller (or those of ``controllers``) on a few samples
    (:func:`.sweep._run_sample`'s outcomes, the same numbers, per sample in order, controllers in the
    study's order): built on the template (or taken from ``built``, shared by the tasks of one block),
    run together on the batch kernel ``closed_loop_lanes`` where they can (:func:`run_lanes`), else on
    the single-run kernel ``closed_loop`` (``None``: loaded when needed); a controller the compiled
    engine cannot run goes to :func:`.sweep.engine_runner`'s path. Exceptions and divergences are
    recorded, never raised."""
    tmpl = template(study)
    names = list(study.controllers) if controllers is None else [c for c in study.controllers if c in controllers]
    vals, setups, failed, chains = (built or BlockBuild(study, samples, values)).get()
    outcome: dict[tuple[int, str], SampleOutcome] = {}
    for s, v in zip(samples, vals):
        if s in failed:
            outcome.update({(s, c): SampleOutcome(s, v, c, "error", failed[s], _nan(study)) for c in names})

    def record(s: int, v: tuple, c: str, run: RunOutcome) -> None:
        if run.diverged:
            outcome[s, c] = SampleOutcome(s, v, c, "diverged", run.diverged, _nan(study))
        else:
            outcome[s, c] = SampleOutcome(s, v, c, "ok", None, run.metrics)

    def error(s: int, v: tuple, c: str, exc: Exception) -> None:
        outcome[s, c] = SampleOutcome(s, v, c, "error", f"{type(exc).__name__}: {exc}", _nan(study))

    for c in names:
        ready: list[tuple[int, tuple, tuple]] = []
        for s, v in zip(samples, vals):
            if s not in setups:
                continue
            try:
                prepared = None if study.engine == "pinocchio" else _prepare_one(setups[s], c, tmpl, chains[s])
                if prepared is None:
                    record(s, v, c, outcome_of(engine_runner(study.engine)[0](setups[s], c)))
                else:
                    ready.append((s, v, prepared))
            except Exception as exc:  # noqa: BLE001
                error(s, v, c, exc)
        try:
            results = run_lanes([r[2] for r in ready], closed_loop, closed_loop_lanes)
        except Exception as exc:  # noqa: BLE001 - recorded for every sample of the call
            for s, v, _ in ready:
                error(s, v, c, exc)
            continue
        for (s, v, _), result in zip(ready, results):
            record(s, v, c, result)
    return [outcome[s, c] for s in samples for c in names]


def run_sample(study: Study, sample: int, values: Sequence[float], closed_loop) -> list[SampleOutcome]:
    """:func:`run_block` of one sample, on the single-run kernel ``closed_loop``."""
    return run_block(study, [sample], np.asarray(values, dtype=float).reshape(1, -1), closed_loop)


def lanes_kernel():
    """The batch kernel (:func:`ladrc.compiled.lanes_kernel.closed_loop_lanes`): the ahead-of-time module's
    when it is built, else the JIT one (:func:`ladrc.compiled.engine.lanes_kernel`; both release the
    GIL)."""
    from ..compiled.engine import lanes_kernel as batch_kernel

    return batch_kernel()


def _kernel(threads: int):
    """The single-run kernel (the ahead-of-time module's or the JIT one, whichever loads fastest; both
    release the GIL, so ``threads`` does not choose)."""
    from ..compiled.engine import kernels

    return kernels().closed_loop


def use_lanes(study: Study, samples: int) -> bool:
    """Whether ``samples`` samples of ``study`` go to the batch kernel: on the compiled engine, when they
    fill at least half of its lanes (below that, the single runs cost less than the padded lanes). A
    study whose batch kernel is not in the cache yet compiles it (its first compilation, ~15–30 s on 2
    cores, instead of the single-run kernel's, which a study on the lanes does not load unless a run
    cannot take the lanes, :func:`run_block`)."""
    from ..compiled.layout import LANES

    return study.engine != "pinocchio" and 2 * samples >= LANES


def run_chunk(study: Study, samples: Sequence[int], values: np.ndarray, threads: int = 1) -> list[SampleOutcome]:
    """A chunk of samples on ``threads`` threads (the task a Dask worker runs: ``threads = 1``), on the
    batch kernel when :func:`use_lanes`.

    Returns
    -------
    list of SampleOutcome
        One per sample and selected controller, in order.
    """
    if study.engine == "pinocchio":
        from .sweep import run_samples

        return run_samples(study, samples, values)
    lanes = use_lanes(study, len(samples))
    closed_loop = None if lanes else _kernel(threads)
    out: list[SampleOutcome] = []
    for part in iter_chunks(study, samples, values, threads=threads, chunk_size=len(samples) or 1,
                            closed_loop=closed_loop, lanes=lanes):
        out.extend(part[0])
    return out


def iter_chunks(study: Study, samples: Sequence[int], values: np.ndarray, *, threads: int, chunk_size: int,
                closed_loop=None, lanes: bool = False) -> Iterator[tuple[list[SampleOutcome], int]]:
    """Run ``samples`` on ``threads`` threads, yielding ``(outcomes, count)`` for each chunk of
    ``chunk_size`` consecutive samples, in order, as soon as its last sample is done.

    A task is one sample, or with ``lanes`` one controller on a block of up to
    :data:`~ladrc.compiled.layout.LANES` consecutive samples of a chunk (one call of the batch kernel,
    :func:`run_block`; the block's samples built once for all its controllers, :class:`BlockBuild`), so
    that the last round of tasks is short. The threads take the tasks one by one from the start to the
    end (no thread waits for a chunk to be recorded), so every core stays busy until the last task; at
    most ``4 × threads`` chunks ahead of the one being yielded are in flight. With ``lanes`` one more
    thread builds the blocks' samples ahead, in order (Python, under the GIL, while the kernel threads
    run without it), so that a block's tasks find its samples built instead of all waiting for one of
    them to build them.
    """
    from ..compiled.layout import LANES

    samples = [int(s) for s in samples]
    values = np.asarray(values, dtype=float).reshape(len(samples), -1)
    if closed_loop is None and not lanes:
        closed_loop = _kernel(threads)
    batch = lanes_kernel() if lanes else None
    block = LANES if lanes else 1
    chunks = [(i, min(i + chunk_size, len(samples))) for i in range(0, len(samples), chunk_size)]

    def tasks(a: int, b: int) -> list[tuple[int, int]]:
        return [(k, min(k + block, b)) for k in range(a, b, block)]

    if threads <= 1:
        for a, b in chunks:
            part = []
            for u, w in tasks(a, b):
                part.extend(run_block(study, samples[u:w], values[u:w], closed_loop, batch))
            yield part, b - a
        return
    template(study)  # made once, before the threads start
    builder = _Builder() if lanes else None
    with ThreadPoolExecutor(max_workers=threads) as pool:
        ahead = max(1, 4 * threads)
        futures: list[list] = []
        submitted = 0

        split = [[c] for c in study.controllers] if lanes and len(study.controllers) > 1 else [None]

        def submit_next() -> None:
            nonlocal submitted
            a, b = chunks[submitted]
            blocks = []
            for u, w in tasks(a, b):
                built = BlockBuild(study, samples[u:w], values[u:w]) if lanes else None
                if builder is not None:
                    builder.put(built)
                blocks.append([pool.submit(run_block, study, samples[u:w], values[u:w], closed_loop, batch,
                                           controllers=names, built=built) for names in split])
            futures.append(blocks)
            submitted += 1

        try:
            while submitted < min(ahead, len(chunks)):
                submit_next()
            for c in range(len(chunks)):
                part = []
                for fs in futures[c]:  # a block's outcomes per controller, back in (sample, controller) order
                    per_controller = [f.result() for f in fs]
                    part.extend(o for row in zip(*per_controller) for o in row)
                futures[c] = None
                if submitted < len(chunks):
                    submit_next()
                yield part, chunks[c][1] - chunks[c][0]
        finally:
            if builder is not None:
                builder.stop()
            for blocks in futures:
                for fs in blocks or ():
                    for f in fs:
                        f.cancel()
