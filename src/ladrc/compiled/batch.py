"""Many closed-loop runs in one call, on all cores: :func:`simulate_batch`.

A batch is a list of :class:`BatchCase` (one per run: plant, controller,
reference, ..., exactly the arguments of :func:`ladrc.engines.simulate`).
Variants of one scenario are made with :func:`dataclasses.replace` on the cases
:func:`setup_cases` returns, e.g. other gains::

    from dataclasses import replace
    from ladrc import LADRC, build, load_scenario
    from ladrc.compiled import setup_cases, simulate_batch

    setup = build(load_scenario("paper-tracking"))
    base = setup_cases(setup, ["LADRC"])[0]
    cases = [replace(base, name=f"wc={wc}", controller=LADRC(1e-3, [wc] * 6, setup.b0["LADRC"]))
             for wc in (5.0, 10.0, 20.0)]
    results = simulate_batch(cases)          # list of SimulationResult, in case order

The kernel releases the GIL, so the runs go to a pool of threads (one per core
by default); each run's result is the same as running it alone.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..errors import DivergenceError
from ..simulation.result import SimulationResult
from ..simulation.sensors import SensorSpec
from ..simulation.simulate import DEFAULT_MAX_SPEED, simulate_reference
from .simulate import UnsupportedByCompiled, finish, prepare, restore_controller, unsupported_reason, with_steps


@dataclass(frozen=True)
class BatchCase:
    """One run of a batch: the arguments of :func:`ladrc.engines.simulate`.

    ``on_divergence`` defaults to ``"return"`` here: a diverged run comes back
    with ``result.diverged`` set and does not stop the batch.
    """

    plant: object
    controller: object
    reference: object
    disturbance: object
    q0: np.ndarray
    v0: np.ndarray
    duration: float
    sample_time: float
    name: str = "controller"
    reference_kind: str = "step"
    sensor: SensorSpec | None = None
    substeps: int | Literal["auto"] = "auto"
    max_speed: float = DEFAULT_MAX_SPEED
    on_divergence: Literal["raise", "return"] = "return"
    decimate: int = 1


def available_cores() -> int:
    """The CPU cores this process may run on (the default thread count of batches and studies)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1  # pragma: no cover


def setup_cases(setup, controllers: Sequence[str] | None = None, *, decimate: int = 1) -> list[BatchCase]:
    """The runs :func:`ladrc.scenario.run_setup` makes for ``setup``, as cases (scenario order), their
    timing the setup's (:attr:`~ladrc.scenario.Setup.timing`: ``substeps`` resolved)."""
    sc = setup.scenario
    timing = setup.timing.with_decimate(decimate)
    names = list(sc.controllers) if controllers is None else list(controllers)
    cases = []
    for name in names:
        if name not in sc.controllers:
            raise KeyError(f"no controller named {name!r} in scenario {sc.name!r}")
        cases.append(BatchCase(setup.plant, setup.make_controller(name), setup.reference, setup.disturbance,
                               setup.q0, setup.v0, sc.duration, timing.sample_time, name=name,
                               reference_kind=sc.reference.kind, sensor=setup.sensor,
                               substeps=timing.substeps, max_speed=sc.simulation.max_speed,
                               decimate=timing.decimate))
    return cases


def fallback_reasons(setup, controllers: Sequence[str] | None = None) -> dict[str, str]:
    """The controllers of ``setup`` that the compiled engine would hand to the Pinocchio path, and why
    (an empty dict when every run compiles)."""
    out = {}
    for c in setup_cases(setup, controllers):
        reason = unsupported_reason(c.plant, c.controller, c.reference, c.disturbance)
        if reason is not None:
            out[c.name] = reason
    return out


def _prepare(case: BatchCase):
    return prepare(case.plant, case.controller, case.reference, case.disturbance, case.q0, case.v0, case.duration,
                   case.sample_time, name=case.name, reference_kind=case.reference_kind, sensor=case.sensor,
                   substeps=case.substeps, max_speed=case.max_speed, decimate=case.decimate)


def _warm_up(loop, args: tuple) -> None:
    """Load (or compile) ``loop`` in this thread with a one-row run of ``args``' types."""
    loop(*with_steps(args, 0))


def simulate_batch(cases: Sequence[BatchCase], *, workers: int | None = None) -> list[SimulationResult]:
    """Run every case with the compiled engine, in parallel threads.

    Parameters
    ----------
    cases : sequence of BatchCase
    workers : int, optional
        Threads (default: the number of CPUs available to this process).

    Returns
    -------
    list of SimulationResult, in the order of ``cases``.

    Raises
    ------
    UnsupportedByCompiled
        Before anything runs, if a case cannot run compiled (its message names the case).
    DivergenceError
        For the first case (in order) with ``on_divergence="raise"`` that diverged.
    """
    from .engine import jit_kernels, kernels

    cases = list(cases)
    for i, c in enumerate(cases):
        reason = unsupported_reason(c.plant, c.controller, c.reference, c.disturbance)
        if reason is not None:
            raise UnsupportedByCompiled(f"case {i} ({c.name}): the compiled engine cannot run this: {reason}")
    if not cases:
        return []
    if workers is None:
        workers = available_cores()
    workers = max(1, min(int(workers), len(cases)))
    # Threads need the JIT kernel (it releases the GIL); one worker takes whichever loads fastest.
    closed_loop = (kernels() if workers == 1 else jit_kernels()).closed_loop
    first = _prepare(cases[0])
    if workers > 1:
        _warm_up(closed_loop, first[0])

    def run(i: int):
        args, res = first if i == 0 else _prepare(cases[i])
        outcome = closed_loop(*args)
        restore_controller(cases[i].controller, args)
        return res, outcome

    if workers == 1:
        raw = [run(i) for i in range(len(cases))]
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            raw = list(pool.map(run, range(len(cases))))
    out = []
    for c, (res, outcome) in zip(cases, raw):
        out.append(finish(res, outcome, c.name, float(c.sample_time), float(c.max_speed), "return"))
    for c, r in zip(cases, out):
        if r.diverged is not None and c.on_divergence == "raise":
            raise DivergenceError(r.diverged, r.diverged_time, r.diverged_joint, r)
    return out


def run_setup_compiled(setup, *, controllers: list[str] | None = None, on_divergence: str = "return",
                       progress: Callable[[str, float], None] | None = None,
                       notify: Callable[[str], None] | None = None,
                       workers: int | None = None, decimate: int = 1) -> dict[str, SimulationResult]:
    """:func:`ladrc.scenario.run_setup` on the compiled engine.

    Controllers the compiled engine cannot run go to the Pinocchio path, and
    ``notify`` is called with a line saying which controller and why. The
    others run through :func:`simulate_batch`: in one thread with the
    ahead-of-time kernel when it is loaded (it starts in milliseconds), else on
    ``workers`` threads (default: every CPU) with the JIT kernel.

    Returns
    -------
    dict of str to SimulationResult, in the scenario's controller order
    """
    cases = setup_cases(setup, controllers, decimate=decimate)
    compiled, fallback = [], []
    for c in cases:
        reason = unsupported_reason(c.plant, c.controller, c.reference, c.disturbance)
        (compiled if reason is None else fallback).append((c, reason))
    from .engine import kernels

    results: dict[str, SimulationResult] = {}
    if workers is None and kernels().source == "aot":
        workers = 1
    batch = simulate_batch([c for c, _ in compiled], workers=workers)
    done = {c.name: r for (c, _), r in zip(compiled, batch)}
    for c, reason in fallback:
        if notify is not None:
            notify(f"{c.name}: runs on the Pinocchio path ({reason})")
        cb = None if progress is None else (lambda frac, _n=c.name: progress(_n, frac))
        done[c.name] = simulate_reference(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration,
                                          c.sample_time, name=c.name, reference_kind=c.reference_kind,
                                          sensor=c.sensor, substeps=c.substeps, max_speed=c.max_speed,
                                          on_divergence="return", progress=cb, decimate=c.decimate)
    for c in cases:
        r = done[c.name]
        results[c.name] = r
        if progress is not None:
            progress(c.name, 1.0)
        if r.diverged is not None and on_divergence == "raise":
            raise DivergenceError(r.diverged, r.diverged_time, r.diverged_joint, r)
    return results
