"""Running every controller of a built scenario."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

from ..errors import InputError
from ..simulation import SimulationResult, simulate
from .build import Setup

#: Where a scenario's closed loops run: the compiled kernel (``ladrc.compiled``) or the Python loop on Pinocchio.
Engine = Literal["compiled", "pinocchio"]


def run_setup(setup: Setup, *, controllers: list[str] | None = None, on_divergence: str = "return",
              progress: Callable[[str, float], None] | None = None, engine: Engine = "pinocchio",
              notify: Callable[[str], None] | None = None) -> dict[str, SimulationResult]:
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
    engine : {"pinocchio", "compiled"}
        ``"pinocchio"`` (default): :func:`ladrc.simulation.simulate`, the reference.
        ``"compiled"``: :func:`ladrc.compiled.run_setup_compiled`, the same results from one
        compiled kernel per controller; a controller it cannot run goes to the Pinocchio path
        and ``notify`` is told which and why.
    notify : callable, optional
        ``notify(message)`` for such notes (compiled engine only).

    Returns
    -------
    dict of str to SimulationResult, in the scenario's controller order
    """
    if engine == "compiled":
        from ..compiled import run_setup_compiled

        return run_setup_compiled(setup, controllers=controllers, on_divergence=on_divergence, progress=progress,
                                  notify=notify)
    if engine != "pinocchio":
        raise InputError(f"engine: expected 'compiled' or 'pinocchio', got {engine!r}")
    sc = setup.scenario
    out: dict[str, SimulationResult] = {}
    for name in (list(sc.controllers) if controllers is None else controllers):
        if name not in sc.controllers:
            raise KeyError(f"no controller named {name!r} in scenario {sc.name!r}")
        cb = None if progress is None else (lambda frac, _n=name: progress(_n, frac))
        out[name] = simulate(setup.plant, setup.make_controller(name), setup.reference, setup.disturbance,
                             setup.q0, setup.v0, sc.duration, sc.sample_time, name=name,
                             reference_kind=sc.reference.kind, sensor=setup.sensor,
                             substeps=sc.simulation.substeps,
                             max_speed=sc.simulation.max_speed, on_divergence=on_divergence, progress=cb)
    return out
