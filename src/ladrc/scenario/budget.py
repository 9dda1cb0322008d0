"""What a run will cost, estimated before it starts, and the limits past which it is refused.

A scenario's run holds every controller's log in memory (one row of ``t, q_ref, q, v,
tau`` and, as the controller and plant have them, ``z1..z3, f, tau_model`` (what the controller's type
declares it logs), ``tau_cmd, theta, tau_sensor`` per logged sample), tabulates the reference and disturbance once per
sample (compiled engine) and writes each log as CSV text (about 25 bytes a number, one
file at a time). Its work is ``samples × substeps`` RK4 steps per controller.
:func:`run_budget` estimates both; :func:`check_budget` refuses a run past
:data:`MAX_MEMORY_BYTES` or :data:`MAX_RK4_STEPS` with a message saying what to change.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ScenarioError
from ..controllers import type_of_spec
from ..limits import MAX_DECIMATE
from .build import Setup

#: The largest estimated peak memory of a run's logs, tables and CSV text, bytes (4 GiB).
MAX_MEMORY_BYTES = 4 << 30
#: The most RK4 steps (samples × substeps) one controller's run may take.
MAX_RK4_STEPS = 200_000_000
#: Bytes of CSV text per logged number (the writer's buffer; shortest round-trip text).
CSV_BYTES_PER_NUMBER = 25


@dataclass(frozen=True)
class RunBudget:
    """The estimated cost of running every controller of a scenario.

    Attributes
    ----------
    samples : int
        Controller samples per run (``duration / sample_time``).
    substeps : int
        RK4 steps per sample.
    logged_rows : int
        Rows of each log (every ``decimate``-th sample, and the first).
    memory_bytes : int
        Estimated peak memory of the logs, tables and CSV text.
    rk4_steps : int
        ``samples × substeps``, per controller.
    """

    samples: int
    substeps: int
    logged_rows: int
    memory_bytes: int
    rk4_steps: int


def log_columns(setup: Setup, name: str) -> int:
    """Numbers per logged row of controller ``name`` (``t`` included)."""
    n = setup.n
    spec = setup.controller_specs[name]
    ctype = type_of_spec(spec)
    cols = 1 + 4 * n + ctype.log_columns(n, ctype.model_terms(spec) != "none")  # the type's own (z1..z3, f, ...)
    if setup.torque_limit is not None:
        cols += n  # tau_cmd
    if setup.plant is not None and setup.plant.any_flexible:
        cols += 2 * n  # theta, tau_sensor
    return cols


def run_budget(setup: Setup, decimate: int = 1, substeps: int | None = None) -> RunBudget:
    """Estimate the memory and work of running ``setup``'s controllers.

    Parameters
    ----------
    setup : Setup
    decimate : int
        Log every ``decimate``-th sample (>= 1).
    substeps : int, optional
        RK4 steps per sample (default: the run's, :attr:`Setup.timing <ladrc.scenario.Setup.timing>`).

    Raises
    ------
    ScenarioError
        ``substeps = "auto"`` asks for more than the cap (see :func:`ladrc.simulation.auto_substeps`).
    """
    sc = setup.scenario
    timing = (setup.timing if substeps is None else setup.timing_for(substeps)).with_decimate(decimate)
    samples, substeps, rows = timing.steps, timing.substeps, timing.logged_rows()
    n = setup.n
    logs = [rows * log_columns(setup, name) * 8 for name in sc.controllers]
    tables = (samples + 1) * n * 3  # reference q, v, a
    if sc.sensors.noise_std > 0:
        tables += (samples + 1) * n
    if sc.disturbance.kind != "none" and sc.disturbance.kind != "constant":
        tables += (samples + 1) * n * (1 + 3 * substeps)  # the sample and RK4 stage times
    memory = sum(logs) + 8 * tables + max(logs) // 8 * CSV_BYTES_PER_NUMBER
    return RunBudget(samples, int(substeps), rows, int(memory), samples * int(substeps))


def _gib(nbytes: int) -> str:
    return f"{nbytes / (1 << 30):.3g} GiB"


def check_budget(setup: Setup, decimate: int = 1) -> RunBudget:
    """:func:`run_budget`, refused past :data:`MAX_MEMORY_BYTES` or :data:`MAX_RK4_STEPS`.

    Raises
    ------
    ScenarioError
        One line with the estimate, the limit and what to change.
    """
    sc = setup.scenario
    if not 1 <= decimate <= MAX_DECIMATE:
        raise ScenarioError(f"--decimate: expected an integer from 1 to {MAX_DECIMATE}, got {decimate}")
    for b in (run_budget(setup, decimate, substeps=1), run_budget(setup, decimate)):  # cheap bound first
        _refuse_past_limits(b, sc)
    return b


def _refuse_past_limits(b: RunBudget, sc) -> None:
    if b.rk4_steps > MAX_RK4_STEPS:
        raise ScenarioError(
            f"duration: {sc.duration:g} s at sample_time {sc.sample_time:g} s with {b.substeps} substep(s) is "
            f"{b.rk4_steps:.3g} RK4 steps per controller, more than the limit {MAX_RK4_STEPS:.0e}: shorten "
            f"duration or raise sample_time")
    if b.memory_bytes > MAX_MEMORY_BYTES:
        raise ScenarioError(
            f"duration: {sc.duration:g} s at sample_time {sc.sample_time:g} s needs about {_gib(b.memory_bytes)} "
            f"of memory ({b.logged_rows} logged rows per controller), more than the limit "
            f"{_gib(MAX_MEMORY_BYTES)}: log every N-th sample with --decimate N, shorten duration or raise "
            f"sample_time")
