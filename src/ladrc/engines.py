"""Which engine runs a closed loop: the entry point :func:`simulate`.

The two engines are :func:`ladrc.simulation.simulate_reference` (the Python loop around Pinocchio's
dynamics, the reference) and :func:`ladrc.compiled.simulate_compiled` (one compiled kernel). This
module sits above both (``simulation/`` does not import ``compiled/``), so the packages' import graph
has no circle (``tests/test_import_graph.py``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Literal

import numpy as np

from .robot import Robot
from .simulation.plant import Plant
from .simulation.result import SimulationResult
from .simulation.sensors import SensorSpec
from .simulation.simulate import (DEFAULT_MAX_SPEED, Controller, Disturbance, Reference, as_plant, initial_state,
                                  simulate_reference)
from .simulation.timing import Timing, run_timing
from .errors import InputError

#: Which engine runs a closed loop: ``"compiled"`` (:mod:`ladrc.compiled`, one compiled kernel, the
#: default everywhere) or ``"pinocchio"`` (:func:`~ladrc.simulation.simulate_reference`, the Python loop on
#: Pinocchio, the reference).
Engine = Literal["compiled", "pinocchio"]
ENGINES: tuple[str, ...] = ("compiled", "pinocchio")


def simulate(plant: Plant | Robot, controller: Controller, reference: Reference, disturbance: Disturbance,
             q0: np.ndarray, v0: np.ndarray, duration: float, sample_time: float | None = None, *,
             engine: Engine = "compiled", name: str = "controller", reference_kind: str = "step",
             sensor: SensorSpec | None = None, substeps: int | Literal["auto"] = "auto",
             max_speed: float = DEFAULT_MAX_SPEED, on_divergence: Literal["raise", "return"] = "raise",
             progress: Callable[[float], None] | None = None, decimate: int | None = None,
             timing: Timing | None = None) -> SimulationResult:
    """Simulate one controller on a plant.

    Parameters
    ----------
    plant : Plant or Robot
        A :class:`Robot` is simulated as a rigid arm (its armature and viscous friction).
    controller : any registered controller type (or anything with ``reset``/``update`` and ``sample_time``)
    reference : object with ``evaluate(t) -> (q, v, a)``
    disturbance : object with ``evaluate(t) -> tau_d`` (N·m, shape (n,))
    q0, v0 : ndarray, shape (n,)
        Initial state (rad, rad/s); motors start with ``theta = q0``, ``w = v0``
        (relaxed transmissions). The controller is reset to the measured ``q0``.
    duration : float, s
        Samples at ``t = k·h`` for ``k = 0 .. round(duration/h)``.
    sample_time : float, s, optional
        The controller owns the sample time ``h``; leave this out. When given it must equal
        ``controller.sample_time`` (else ``ValueError``).
    engine : {"compiled", "pinocchio"}
        ``"compiled"`` (default): :func:`ladrc.compiled.simulate_compiled`; a controller or plant it
        cannot run goes to the Pinocchio loop with a ``RuntimeWarning`` saying why.
        ``"pinocchio"``: the Python loop on Pinocchio, the reference.
    sensor : SensorSpec, optional
        Default: an ideal link encoder.
    substeps : int or "auto"
        RK4 steps per control interval (default ``"auto"``, see :func:`ladrc.simulation.auto_substeps`).
    max_speed : float, rad/s
        ``|v_j|`` (or ``|w_j|``) beyond this, or a non-finite state, stops the run as diverged.
    on_divergence : {"raise", "return"}
        ``"raise"``: raise :class:`DivergenceError` carrying the partial result in
        ``.result``; ``"return"``: return the partial result with ``diverged`` set.
    progress : callable, optional
        Called with the completed fraction (0..1).
    decimate : int, optional
        Log every ``decimate``-th sample (``t = 0, N h, 2N h, ...``; default 1: every sample). The
        simulation itself is unchanged; only the rows kept are fewer.
    timing : Timing, optional
        The run's resolved timing (:class:`ladrc.simulation.timing.Timing`: ``h``, samples, substeps,
        decimation, delay; a scenario's is ``Setup.timing``). Default: the record
        :meth:`Timing.resolve <ladrc.simulation.timing.Timing.resolve>` makes of ``sample_time``,
        ``substeps``, ``decimate`` and the sensor's delay, once, for the engine that runs. Given, those
        arguments may be left out; any passed must agree with it.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        ``sample_time`` differs from the controller's, ``q0``/``v0`` of the wrong length, bad options
        (one line naming the argument or scenario field, :class:`~ladrc.errors.InputError`).
    """
    plant = as_plant(plant)
    q0, v0 = initial_state(plant.n, q0, v0)
    if engine not in ENGINES:
        raise InputError(f"engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    timing = run_timing(timing, plant, controller, q0, v0, duration, sample_time=sample_time, substeps=substeps,
                        decimate=decimate, sensor=sensor)
    kw = dict(name=name, reference_kind=reference_kind, sensor=sensor, max_speed=max_speed,
              on_divergence=on_divergence, progress=progress, timing=timing)
    if engine == "compiled":
        from .compiled.simulate import simulate_compiled, unsupported_reason  # (loads the compiled engine)

        reason = unsupported_reason(plant, controller, reference, disturbance)
        if reason is None:
            return simulate_compiled(plant, controller, reference, disturbance, q0, v0, duration, **kw)
        warnings.warn(f"{name}: runs on the Pinocchio engine ({reason})", RuntimeWarning, stacklevel=2)
    return simulate_reference(plant, controller, reference, disturbance, q0, v0, duration, **kw)
