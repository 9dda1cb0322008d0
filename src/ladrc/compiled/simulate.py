"""The compiled engine's entry point: :func:`simulate_compiled`, a drop-in for
:func:`ladrc.engines.simulate`.

What happens in Python (once per run, vectorized): the plant's arrays are
extracted from its Pinocchio model, the reference and the disturbance are
tabulated at every sample and RK4 stage time, the sensor noise table is made
(:func:`~ladrc.simulation.sensors.sensor_noise`, the one the reference engine reads), the
result arrays are allocated. Then one call of the compiled kernel
(:func:`.kernel.closed_loop`) runs the whole loop with no Python in it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from ..controllers.registry import controller_type
from ..errors import DivergenceError, InputError
from ..robot import Robot
from ..signals import ConstantDisturbance
from ..simulation.integrate import Q, STATE_ROWS, THETA, V, W
from ..simulation.plant import Plant
from ..simulation.result import SimulationResult
from ..simulation.sensors import SensorSpec, initial_deflection, initial_measurement, sensor_noise
from ..simulation.simulate import DEFAULT_MAX_SPEED, as_plant, initial_state
from ..simulation.timing import Timing, logged_rows, run_timing
from .dispatch import frozen_types
from .layout import DIVERGED, ControllerArrays, Inputs, Logs, Outcome, PlantArrays, RunSpec, SensorArrays
from .model import CHAIN_COLS, ChainModel, chain_array, chain_from_pinocchio, unsupported_model_reason


class UnsupportedByCompiled(InputError):
    """The compiled engine cannot run this combination; the message says which part and why.
    ``ladrc.simulation.simulate_reference`` (the Pinocchio path) can."""


def unsupported_reason(plant: Plant | Robot, controller: object, reference: object = None,
                       disturbance: object = None) -> str | None:
    """Why :func:`simulate_compiled` cannot run this plant and controller (``None``: it can).

    The compiled path runs the registered controller types (:mod:`ladrc.controllers.registry`, exactly
    those classes, every option; those registered when the kernels were first loaded,
    :func:`.dispatch.kernel_types`; a controller with a nominal model if its type declares
    ``model_stages``) on a
    :class:`~ladrc.simulation.Plant` or :class:`~ladrc.robot.Robot` whose model
    is a serial chain of revolute joints (Pinocchio ``JointModelRX/RY/RZ`` or
    ``RevoluteUnaligned``), rigid or flexible, with any friction, sensor and
    limits. References and disturbances of any kind work: they are tabulated
    (objects with ``evaluate(t)``).
    """
    ctype = controller_type(controller)
    if ctype is None:
        return (f"controller of type {type(controller).__name__} (the compiled engine runs the registered "
                "controller types; other controllers run on the Pinocchio path)")
    frozen = frozen_types()
    if frozen is not None and ctype not in frozen:
        return (f"controller type {ctype.name!r} was registered after the compiled kernels were loaded "
                f"(they run {', '.join(t.name for t in frozen)})")
    nominal = controller.nominal
    if nominal is not None and ctype.model_stages is None:
        return f"a {ctype.name!r} controller with a nominal model (its type declares no model_stages)"
    if nominal is not None and unsupported_model_reason(nominal.model) is not None:
        return f"the controller's nominal model: {unsupported_model_reason(nominal.model)}"
    if not isinstance(plant, (Plant, Robot)) or (isinstance(plant, Plant) and type(plant) is not Plant):
        return f"plant of type {type(plant).__name__} (the compiled engine runs ladrc's Plant and Robot)"
    p = as_plant(plant)
    reason = unsupported_model_reason(p.robot.model)
    if reason is not None:
        return f"robot model: {reason}"
    for what, obj in (("reference", reference), ("disturbance", disturbance)):
        if obj is not None and not callable(getattr(obj, "evaluate", None)):
            return f"{what} of type {type(obj).__name__} has no evaluate(t)"
    return None


def _own_method(obj: object, name: str) -> bool:
    """True when ``type(obj)`` defines ``name`` in the same class as ``evaluate`` (so a subclass that
    overrides ``evaluate`` is tabulated through ``evaluate`` itself)."""
    cls = type(obj)
    for klass in cls.__mro__:
        if "evaluate" in vars(klass):
            return name in vars(klass)
    return False


def reference_table(reference, times: np.ndarray, n: int) -> np.ndarray:
    """``(q_ref, v_ref, a_ref)`` at ``times`` (shape (m,)), as an array of shape (m, 3, n)."""
    out = np.empty((times.size, 3, n))
    if _own_method(reference, "evaluate_many"):
        q, v, a = reference.evaluate_many(times)
        out[:, 0], out[:, 1], out[:, 2] = q, v, a
        return out
    for k, t in enumerate(times.tolist()):
        q, v, a = reference.evaluate(t)
        out[k, 0], out[k, 1], out[k, 2] = q, v, a
    return out


def disturbance_table(disturbance, times: np.ndarray, n: int) -> np.ndarray:
    """``tau_d`` at ``times`` (any shape ``s``), as an array of shape ``s + (n,)``."""
    flat = np.asarray(times, dtype=float).reshape(-1)
    if _own_method(disturbance, "evaluate_many"):
        table = np.asarray(disturbance.evaluate_many(flat), dtype=float)
    else:
        table = np.empty((flat.size, n))
        for k, t in enumerate(flat.tolist()):
            table[k] = disturbance.evaluate(t)
    return np.ascontiguousarray(table.reshape(np.shape(times) + (n,)))


def stage_times(steps: int, sample_time: float, substeps: int) -> np.ndarray:
    """The times at which :func:`~ladrc.simulation.rk4_interval` evaluates the disturbance, shape
    (steps, substeps, 3): ``t_s = k h + s h_s``, ``t_s + h_s/2`` and ``t_s + h_s``, computed as it does."""
    h = float(sample_time)
    hs = h / substeps
    t = (np.arange(steps) * h)[:, None]
    ts = t + np.arange(substeps) * hs
    return np.stack([ts, ts + 0.5 * hs, ts + hs], axis=-1)


def plant_arrays(plant: Plant, chain: ChainModel | None = None) -> PlantArrays:
    """The plant as the kernel takes it."""
    d = plant.drives
    chain_t = chain_array(chain if chain is not None else chain_from_pinocchio(plant.robot.model))
    return PlantArrays(chain_t, np.ascontiguousarray(plant.drive_array), float(d.friction_smoothing),
                       bool(d.viscous_only), d.friction_side == "motor", bool(plant.any_flexible))


def controller_arrays(controller, n: int) -> ControllerArrays:
    """The controller as the kernel takes it, after ``controller.reset`` (its state arrays are copied)."""
    if controller.n != n:
        raise InputError(f"controller: has {controller.n} joints, the plant {n}")
    nominal = controller.nominal
    if nominal is None:
        chain, viscous = np.zeros((1, CHAIN_COLS)), np.zeros(n)
    else:
        chain, viscous = chain_array(chain_from_pinocchio(nominal.model)), np.array(nominal.viscous_friction)
    return ControllerArrays(int(controller_type(controller).code),
                            np.array(controller.working_params, dtype=float, order="C"),
                            np.ascontiguousarray(controller.limits_array), controller.limits is not None,
                            controller._state.copy(), np.zeros_like(controller._state), np.zeros(n), np.zeros(n),
                            chain, viscous, np.zeros(n))


def prepare(plant: Plant | Robot, controller, reference, disturbance, q0, v0, duration: float,
            sample_time: float | None = None, *, name: str = "controller", reference_kind: str = "step",
            sensor: SensorSpec | None = None, substeps: int | Literal["auto"] = "auto",
            max_speed: float = DEFAULT_MAX_SPEED, chain: ChainModel | None = None,
            decimate: int | None = None, tables: tuple[Inputs, np.ndarray] | None = None,
            timing: Timing | None = None) -> tuple[tuple, SimulationResult]:
    """Everything one kernel call needs: ``(args, result)``, where ``args`` are the kernel's six
    structures (:mod:`.layout`) and ``result`` the :class:`SimulationResult` whose arrays it fills.
    Resets ``controller`` to the measured initial state.

    The run's timing (``h``, samples, substeps, decimation, delay) is ``timing``, or the record
    :meth:`~ladrc.simulation.timing.Timing.resolve` makes of the other arguments (as
    :func:`ladrc.engines.simulate`); the kernel's :class:`~.layout.RunSpec` and the sensor's delay are
    read from it.

    ``tables``: ``(args[3], args[2].noise)`` of an earlier ``prepare`` with the same reference,
    disturbance, sensor seed, duration, sample time and substeps (the caller vouches for that; a
    study's samples share them), reused instead of tabulated again (read only: the kernel does not
    write them). Their row counts are checked."""
    reason = unsupported_reason(plant, controller, reference, disturbance)
    if reason is not None:
        raise UnsupportedByCompiled(f"{name}: the compiled engine cannot run this: {reason}")
    plant = as_plant(plant)
    n = plant.n
    q0, v0 = initial_state(n, q0, v0)
    timing = run_timing(timing, plant, controller, q0, v0, duration, sample_time=sample_time, substeps=substeps,
                        decimate=decimate, sensor=sensor)
    h, steps, rows, substeps, decimate = (timing.sample_time, timing.steps, timing.samples, timing.substeps,
                                          timing.decimate)
    spec = (sensor or SensorSpec()).for_plant(plant.any_flexible)
    x0 = np.zeros((STATE_ROWS, n))
    x0[Q], x0[V], x0[THETA], x0[W] = q0, v0, q0, v0
    controller.reset(initial_measurement(spec, plant.drive_array, x0), v0.copy())
    ctrl = controller_arrays(controller, n)
    times = timing.sample_times()
    if tables is not None:
        (ref, dist_const, dist), noise = tables
        want_noise = (rows if spec.noisy else 0, spec.channels, n)
        if (ref.shape != (rows, 3, n) or noise.shape != want_noise
                or dist.shape[0] != (1 if dist_const else rows + 3 * steps * substeps)):
            raise InputError(f"{name}: the reused tables do not fit this run ({rows} samples, {substeps} substeps)")
    else:
        ref = np.ascontiguousarray(reference_table(reference, times, n))
        noise = sensor_noise(spec, rows, n)
        if type(disturbance) is ConstantDisturbance:
            dist_const = True
            dist = np.ascontiguousarray(np.asarray(disturbance.value, dtype=float).reshape(1, n))
        else:
            dist_const = False
            dist = np.concatenate([disturbance_table(disturbance, times, n),
                                   disturbance_table(disturbance, stage_times(steps, h, substeps), n).reshape(-1, n)])
    q_step = spec.encoder_step
    ctype = controller_type(controller)
    limited = controller.limits is not None
    flex = plant.any_flexible
    observer = "z" in ctype.logs  # what the type declares it logs
    modeled = "tau_model" in ctype.logs and controller.model != "none"
    res = SimulationResult.allocate(name, ctype.name, timing.logged_times(), n, observer=observer,
                                    limited=limited, flexible=flex,
                                    b0=controller.b0 if "b0" in ctype.logs else None, reference_kind=reference_kind,
                                    substeps=substeps, decimate=decimate, modeled=modeled)
    none2 = np.empty((0, n))
    logs = Logs(res.q_ref, res.q, res.v, res.tau, res.z if observer else np.empty((0, 3, n)),
                res.f if observer else none2, res.tau_cmd if limited else none2,
                res.theta if flex else none2, res.tau_sensor if flex else none2,
                res.tau_model if modeled else none2)
    args = (plant_arrays(plant, chain), ctrl,
            SensorArrays(float(q_step), float(spec.noise_std), timing.delay_samples, noise,
                         int(spec.code), float(spec.second_step), float(spec.second_noise_std),
                         float(spec.filter_coefficient(h)),
                         np.ascontiguousarray(initial_deflection(spec, plant.drive_array, x0))),
            Inputs(ref, dist_const, dist),
            RunSpec(x0, h, steps, substeps, float(max_speed), decimate), logs)
    return args, res


def with_steps(args: tuple, steps: int) -> tuple:
    """The same kernel arguments for a run of ``steps`` intervals (e.g. 0, to load the kernel)."""
    run = args[4]._replace(steps=int(steps))
    return args[:4] + (run,) + args[5:]


def restore_controller(controller, args: tuple) -> None:
    """Leave ``controller`` in the state :func:`ladrc.engines.simulate` leaves it in: after its last
    update (the kernel updated a copy of its state arrays)."""
    ctrl = args[1]
    controller._state[:] = ctrl.state
    controller._tau[:] = ctrl.tau
    controller._tau_cmd[:] = ctrl.tau_cmd
    if "tau_model" in controller_type(controller).logs:
        controller._tau_model[:] = ctrl.tau_model
    if controller.working_params is not controller.params:  # a working copy the kernel may have written (b0)
        controller.working_params[:] = ctrl.params
    controller._started = True


def finish(res: SimulationResult, outcome: tuple, name: str, h: float, max_speed: float,
           on_divergence: str) -> SimulationResult:
    """Turn the kernel's outcome into the result (or the partial result and the error) of ``simulate``."""
    out = Outcome(*outcome)
    if out.status != DIVERGED:
        return res
    k = int(out.samples) - 1  # the interval at whose end the state left its bounds
    part = res.diverge(logged_rows(k, res.decimate), name, (k + 1) * h, int(out.joint), float(out.speed),
                       bool(out.finite), max_speed)
    if on_divergence == "return":
        return part
    raise DivergenceError(part.diverged, part.diverged_time, part.diverged_joint, part)


def simulate_compiled(plant: Plant | Robot, controller, reference, disturbance, q0: np.ndarray, v0: np.ndarray,
                      duration: float, sample_time: float | None = None, *, name: str = "controller",
                      reference_kind: str = "step", sensor: SensorSpec | None = None,
                      substeps: int | Literal["auto"] = "auto", max_speed: float = DEFAULT_MAX_SPEED,
                      on_divergence: Literal["raise", "return"] = "raise",
                      progress: Callable[[float], None] | None = None, decimate: int | None = None,
                      timing: Timing | None = None) -> SimulationResult:
    """:func:`ladrc.engines.simulate` with ``engine="compiled"``: same arguments, same
    :class:`SimulationResult`.

    The whole loop (sensor, controller, plant dynamics, RK4, logging, divergence
    test) runs in one Numba kernel; the results agree with the Pinocchio path to
    rounding (see ``docs/performance.md`` for the measured differences).

    Parameters
    ----------
    As :func:`ladrc.engines.simulate`. ``progress`` is called with 0.0 before
    and 1.0 after the run (the kernel does not call back into Python).

    Raises
    ------
    UnsupportedByCompiled
        The controller, plant or model is one the compiled engine does not run
        (:func:`unsupported_reason` says why); use ``engine="pinocchio"``.
    DivergenceError
        As ``simulate`` (with ``on_divergence="raise"``).
    """
    from .engine import kernels

    args, res = prepare(plant, controller, reference, disturbance, q0, v0, duration, sample_time, name=name,
                        reference_kind=reference_kind, sensor=sensor, substeps=substeps, max_speed=max_speed,
                        decimate=decimate, timing=timing)
    if progress is not None:
        progress(0.0)
    outcome = kernels().closed_loop(*args)
    restore_controller(controller, args)
    out = finish(res, outcome, name, args[4].h, float(max_speed), on_divergence)
    if progress is not None and out.diverged is None:
        progress(1.0)
    return out
