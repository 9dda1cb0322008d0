"""A study's samples at the speed of the kernel: one process, every core, no per-sample set-up of what
the samples share.

What the samples of a study share is prepared once per process (:class:`Template`): the arm loaded
from its URDF, and per controller and substep count the tabulated reference, disturbance and sensor
noise. What a sample varies is applied to that: its scenario dict (:func:`.sweep.variant`) is built on
the loaded arm (:func:`ladrc.scenario.build` with ``links=``: payload, friction, drives, link masses,
controller gains and ``b0``), its kernel arguments reuse the shared tables
(:func:`ladrc.compiled.simulate.prepare` with ``tables=``). Then the single-run kernel
(:func:`ladrc.compiled.kernel.closed_loop`, JIT, GIL released) runs it on one of ``threads`` threads, so
one process keeps every core busy; the metrics are :func:`~ladrc.analysis.compute_metrics` of each run,
as before.

Why threads over the single-run kernel, not a kernel with the samples as its innermost axis: the
per-sample functions (sensor, controller, plant, RK4) each loop over the joints of *one* sample, on
arrays of shape (rows, n); a sample-innermost layout (rows, n, samples) would need each of them
written again for that layout, i.e. a second definition of the closed loop. Calling the same
functions keeps one definition, and gives results bit-identical to single runs (the same kernel on
the same arrays; ``tests/test_study_batch.py`` checks every study variable, a diverging sample
included). The price is one SIMD lane per sample.

Data flows one way: study → :func:`iter_chunks` (samples in order, in chunks) → outcomes per chunk
(:class:`~.sweep.SampleOutcome`, the rows of :mod:`.store`).
"""

from __future__ import annotations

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
        links = load_urdf(rob["urdf"]) if "urdf" in rob else load_builtin(rob.get("model", "paper-arm"))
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


def _run_one(setup: Setup, name: str, tmpl: Template, closed_loop, chain: list):
    """One controller of ``setup`` on the single-run kernel (the template's tables reused), or ``None``
    when the compiled engine cannot run it. ``chain``: a list holding the sample's chain model once the
    first controller has extracted it (every controller of a sample runs on the same plant)."""
    from ..compiled.batch import setup_cases
    from ..compiled.simulate import finish, prepare, restore_controller, unsupported_reason
    from ..simulation.plant import auto_substeps
    from ..simulation.simulate import as_plant, initial_state

    c = setup_cases(setup, [name])[0]
    if unsupported_reason(c.plant, c.controller, c.reference, c.disturbance) is not None:
        return None
    substeps = c.substeps
    if substeps == "auto":  # resolved here as prepare() would, so that it names the tables' key
        q0, v0 = initial_state(setup.n, c.q0, c.v0)
        substeps = auto_substeps(as_plant(c.plant), q0, c.sample_time, v0, c.duration)
    if not chain:
        from ..compiled.model import chain_from_pinocchio

        chain.append(chain_from_pinocchio(as_plant(c.plant).robot.model))
    key = (name, substeps)
    shared = tmpl.tables.get(key) if tmpl.share_tables else None
    args, res = prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration, c.sample_time,
                        name=name, reference_kind=c.reference_kind, sensor=c.sensor, substeps=substeps,
                        max_speed=c.max_speed, chain=chain[0], tables=shared)
    if tmpl.share_tables and shared is None:
        with tmpl.lock:
            tmpl.tables.setdefault(key, (args[3], args[2].noise))
    outcome = closed_loop(*args)
    restore_controller(c.controller, args)
    return finish(res, outcome, name, float(c.sample_time), float(c.max_speed), "return")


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


def run_sample(study: Study, sample: int, values: Sequence[float], closed_loop) -> list[SampleOutcome]:
    """Every selected controller on one sample (:func:`.sweep._run_sample`'s outcomes, the same numbers):
    built on the template, run on ``closed_loop``; a controller the compiled engine cannot run goes to
    :func:`.sweep.engine_runner`'s path. Exceptions and divergences are recorded, never raised."""
    vals = tuple(float(v) for v in values)
    tmpl = template(study)
    try:
        setup = sample_setup(study, vals, tmpl)
    except Exception as exc:  # noqa: BLE001 - a failing sample is data
        msg = f"{type(exc).__name__}: {exc}"
        return [SampleOutcome(sample, vals, c, "error", msg, _nan(study)) for c in study.controllers]
    out, chain = [], []
    for c in study.controllers:
        try:
            result = None if study.engine == "pinocchio" else _run_one(setup, c, tmpl, closed_loop, chain)
            if result is None:
                result = engine_runner(study.engine)[0](setup, c)
        except Exception as exc:  # noqa: BLE001
            out.append(SampleOutcome(sample, vals, c, "error", f"{type(exc).__name__}: {exc}", _nan(study)))
            continue
        if result.diverged:
            out.append(SampleOutcome(sample, vals, c, "diverged", str(result.diverged), _nan(study)))
            continue
        m = compute_metrics(result)
        out.append(SampleOutcome(sample, vals, c, "ok", None,
                                 np.array([getattr(m, k) for k in METRIC_NAMES], dtype=float)))
    return out


def _kernel(threads: int):
    """The single-run kernel: the JIT one on several threads (it releases the GIL), else whichever loads
    fastest."""
    from ..compiled.engine import jit_kernels, kernels

    return (jit_kernels() if threads > 1 else kernels()).closed_loop


def run_chunk(study: Study, samples: Sequence[int], values: np.ndarray, threads: int = 1) -> list[SampleOutcome]:
    """A chunk of samples on ``threads`` threads (the task a Dask worker runs: ``threads = 1``).

    Returns
    -------
    list of SampleOutcome
        One per sample and selected controller, in order.
    """
    if study.engine == "pinocchio":
        from .sweep import run_samples

        return run_samples(study, samples, values)
    closed_loop = _kernel(threads)
    out: list[SampleOutcome] = []
    for part in iter_chunks(study, samples, values, threads=threads, chunk_size=len(samples) or 1,
                            closed_loop=closed_loop):
        out.extend(part[0])
    return out


def iter_chunks(study: Study, samples: Sequence[int], values: np.ndarray, *, threads: int, chunk_size: int,
                closed_loop=None) -> Iterator[tuple[list[SampleOutcome], int]]:
    """Run ``samples`` on ``threads`` threads, yielding ``(outcomes, count)`` for each chunk of
    ``chunk_size`` consecutive samples, in order, as soon as its last sample is done.

    The threads take the samples one by one from the start to the end (no thread waits for a chunk to
    be recorded), so every core stays busy until the last sample; at most ``4 × threads`` chunks
    ahead of the one being yielded are in flight.
    """
    samples = [int(s) for s in samples]
    values = np.asarray(values, dtype=float)
    if closed_loop is None:
        closed_loop = _kernel(threads)
    if threads <= 1:
        for i in range(0, len(samples), chunk_size):
            part = []
            for s, v in zip(samples[i:i + chunk_size], values[i:i + chunk_size]):
                part.extend(run_sample(study, s, v, closed_loop))
            yield part, len(samples[i:i + chunk_size])
        return
    template(study)  # made once, before the threads start
    with ThreadPoolExecutor(max_workers=threads) as pool:
        ahead = max(1, 4 * threads)
        chunks = [(i, min(i + chunk_size, len(samples))) for i in range(0, len(samples), chunk_size)]
        futures: list[list] = []
        submitted = 0

        def submit_next() -> None:
            nonlocal submitted
            a, b = chunks[submitted]
            futures.append([pool.submit(run_sample, study, samples[k], values[k], closed_loop) for k in range(a, b)])
            submitted += 1

        try:
            while submitted < min(ahead, len(chunks)):
                submit_next()
            for c in range(len(chunks)):
                part = []
                for f in futures[c]:
                    part.extend(f.result())
                futures[c] = None
                if submitted < len(chunks):
                    submit_next()
                yield part, chunks[c][1] - chunks[c][0]
        finally:
            for fs in futures:
                for f in fs or ():
                    f.cancel()
