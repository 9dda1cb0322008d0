"""Running every controller of a built scenario."""

from __future__ import annotations

from collections.abc import Callable

from ..simulation import SimulationResult, simulate
from .build import Setup


def run_setup(setup: Setup, *, controllers: list[str] | None = None, on_divergence: str = "return",
              progress: Callable[[str, float], None] | None = None) -> dict[str, SimulationResult]:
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

    Returns
    -------
    dict of str to SimulationResult, in the scenario's controller order
    """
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
