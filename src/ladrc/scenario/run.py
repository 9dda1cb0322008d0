"""Running every controller of a built scenario."""

from __future__ import annotations

from collections.abc import Callable

from ..errors import InputError
from ..engines import ENGINES, Engine
from ..simulation import SimulationResult, simulate_reference
from .build import Setup

__all__ = ["run_setup", "Engine"]


def run_setup(setup: Setup, *, controllers: list[str] | None = None, on_divergence: str = "return",
              progress: Callable[[str, float], None] | None = None, engine: Engine = "compiled",
              notify: Callable[[str], None] | None = None, decimate: int = 1) -> dict[str, SimulationResult]:
    """Simulate each controller of the scenario on the same plant and reference.

    Parameters
    ----------
    setup : Setup
    controllers : list of str, optional
        Names of the controllers to run (default: all, in scenario order).
    on_divergence : {"return", "raise"}
        ``"return"`` (default) keeps going with the other controllers and marks
        the diverged result (``result.diverged``); ``"raise"`` stops at the first.
    progress : callable, optional
        ``progress(controller_name, fraction)``.
    engine : {"compiled", "pinocchio"}
        ``"compiled"`` (default): :func:`ladrc.compiled.run_setup_compiled`, one compiled kernel per
        controller; a controller it cannot run goes to the Pinocchio loop and ``notify`` is told which
        and why. ``"pinocchio"``: :func:`ladrc.simulation.simulate_reference`, the reference.
    notify : callable, optional
        ``notify(message)`` for such notes (compiled engine only).
    decimate : int
        Log every ``decimate``-th sample (default 1: every sample).

    Returns
    -------
    dict of str to SimulationResult, in the scenario's controller order
    """
    if engine not in ENGINES:
        raise InputError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    timing = setup.timing.with_decimate(decimate)  # the run's resolved timing (checks decimate)
    if engine == "compiled":
        from ..compiled import run_setup_compiled

        return run_setup_compiled(setup, controllers=controllers, on_divergence=on_divergence, progress=progress,
                                  notify=notify, decimate=decimate)
    sc = setup.scenario
    out: dict[str, SimulationResult] = {}
    for name in (list(sc.controllers) if controllers is None else controllers):
        if name not in sc.controllers:
            raise KeyError(f"no controller named {name!r} in scenario {sc.name!r}")
        cb = None if progress is None else (lambda frac, _n=name: progress(_n, frac))
        out[name] = simulate_reference(setup.plant, setup.make_controller(name), setup.reference,
                                       setup.disturbance, setup.q0, setup.v0, sc.duration, name=name,
                                       reference_kind=sc.reference.kind, sensor=setup.sensor, timing=timing,
                                       max_speed=sc.simulation.max_speed, on_divergence=on_divergence,
                                       progress=cb)
    return out
