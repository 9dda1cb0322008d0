"""The compiled engine's entry point: :func:`simulate_compiled`, a drop-in for
:func:`ladrc.simulation.simulate`.

What happens in Python (once per run, vectorized): the plant's arrays are
extracted from its Pinocchio model, the reference and the disturbance are
tabulated at every sample and RK4 stage time, the sensor noise is drawn, the
result arrays are allocated. Then one call of the compiled kernel
(:func:`.kernel.closed_loop`) runs the whole loop with no Python in it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

from ..controllers import LADRC, PID
from ..errors import DivergenceError, InputError
from ..robot import Robot
from ..signals import ConstantDisturbance
from ..simulation.plant import Plant, auto_substeps
from ..simulation.result import SimulationResult
from ..simulation.sensors import SensorSpec
from ..simulation.simulate import DEFAULT_MAX_SPEED, as_plant
from .layout import V0_ARG
from .model import ChainModel, chain_array, chain_from_pinocchio, unsupported_model_reason


class UnsupportedByCompiled(InputError):
    """The compiled engine cannot run this combination; the message says which part and why.
    ``ladrc.simulation.simulate`` (the Pinocchio path) can."""


def unsupported_reason(plant: Plant | Robot, controller: object, reference: object = None,
                       disturbance: object = None) -> str | None:
    """Why :func:`simulate_compiled` cannot run this plant and controller (``None``: it can).

    The compiled path runs :class:`~ladrc.controllers.LADRC` and
    :class:`~ladrc.controllers.PID` (exactly those classes, every option) on a
    :class:`~ladrc.simulation.Plant` or :class:`~ladrc.robot.Robot` whose model
    is a serial chain of revolute joints (Pinocchio ``JointModelRX/RY/RZ`` or
    ``RevoluteUnaligned``), rigid or flexible, with any friction, sensor and
    limits. References and disturbances of any kind work: they are tabulated
    (objects with ``evaluate(t)``).
    """
    if type(controller) not in (LADRC, PID):
        return (f"controller of type {type(controller).__name__} (the compiled engine runs LADRC and PID; "
                "other controllers run on the Pinocchio path)")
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


def sensor_noise(spec: SensorSpec, rows: int, n: int) -> np.ndarray:
    """The noise draws :class:`~ladrc.simulation.Sensor` makes, one row per sample, shape (rows, n)
    (``(0, n)`` without noise): ``default_rng(seed).standard_normal(n)`` per read, in order."""
    if spec.noise_std > 0:
        return np.random.default_rng(spec.seed).standard_normal((rows, n))
    return np.empty((0, n))


def drive_arrays(plant: Plant) -> tuple:
    """``(drives (8, n), eps, viscous_only, motor_side, any_flex)`` for the kernel."""
    d = plant.drives
    flex = plant.flexible
    arr = np.empty((8, plant.n))
    arr[0] = flex.astype(float)
    arr[1] = np.where(flex, d.stiffness, 0.0)
    arr[2] = d.damping
    arr[3] = d.rotor_inertia
    arr[4] = d.viscous
    arr[5] = d.coulomb
    arr[6] = d.stribeck
    arr[7] = d.stribeck_velocity
    return (arr, float(d.friction_smoothing), bool(d._viscous_only), d.friction_side == "motor",
            bool(plant.any_flexible))


def controller_arrays(controller: LADRC | PID, n: int) -> tuple:
    """``(kind, ctrl (8, n), feedforward, anti_windup, derivative_on_error, limited, limits (2, n))``."""
    from .layout import LADRC_KIND, PID_KIND

    if controller.n != n:
        raise InputError(f"controller: has {controller.n} joints, the plant {n}")
    ctrl = np.zeros((8, n))
    if isinstance(controller, LADRC):
        kind = LADRC_KIND
        ctrl[0:3] = controller.L
        ctrl[3] = controller.kp
        ctrl[4] = controller.kd
        ctrl[5] = controller.b0
        ctrl[6] = controller._g1
        ctrl[7] = controller._g2
        ff, aw, de = controller.feedforward, controller.anti_windup, True
    else:
        kind = PID_KIND
        ctrl[0] = controller.kp
        ctrl[1] = controller.ki
        ctrl[2] = controller.kd
        ctrl[3] = np.inf if controller._i_max is None else controller._i_max
        ff, aw, de = False, True, controller.derivative == "error"
    lim = controller.limits
    limits = np.full((2, n), np.inf)
    if lim is not None:
        limits[0] = lim.torque_limit
        limits[1] = lim.rate_limit
    return kind, ctrl, bool(ff), bool(aw), bool(de), lim is not None, limits


def prepare(plant: Plant | Robot, controller, reference, disturbance, q0, v0, duration: float,
            sample_time: float, *, name: str = "controller", reference_kind: str = "step",
            sensor: SensorSpec | None = None, substeps: int | Literal["auto"] = "auto",
            max_speed: float = DEFAULT_MAX_SPEED, chain: ChainModel | None = None):
    """Everything one kernel call needs: ``(args, result)``, where ``result`` is the
    :class:`SimulationResult` whose arrays the kernel fills."""
    reason = unsupported_reason(plant, controller, reference, disturbance)
    if reason is not None:
        raise UnsupportedByCompiled(f"{name}: the compiled engine cannot run this: {reason}")
    plant = as_plant(plant)
    n = plant.n
    h = float(sample_time)
    steps = int(round(duration / h))
    rows = steps + 1
    q0 = np.array(q0, dtype=float).reshape(-1).copy()
    v0 = np.array(v0, dtype=float).reshape(-1).copy()
    if q0.shape != (n,) or v0.shape != (n,):
        raise InputError(f"q0, v0: expected {n} values each, got {q0.size} and {v0.size}")
    if substeps == "auto":
        substeps = auto_substeps(plant, q0, h, v0, duration)
    if not (isinstance(substeps, int) and substeps >= 1):  # the same test as simulate()
        raise InputError(f"simulation.substeps: expected a positive integer or 'auto', got {substeps!r}")
    substeps = int(substeps)
    spec = (sensor or SensorSpec()).for_plant(plant.any_flexible)
    chain_t = chain_array(chain if chain is not None else chain_from_pinocchio(plant.robot.model))
    drives, eps, viscous_only, motor_side, any_flex = drive_arrays(plant)
    kind, ctrl, ff, aw, de, limited, limits = controller_arrays(controller, n)
    times = np.arange(rows) * h
    ref = np.ascontiguousarray(reference_table(reference, times, n))
    if type(disturbance) is ConstantDisturbance:
        dist_const = True
        dist = np.ascontiguousarray(np.asarray(disturbance.value, dtype=float).reshape(1, n))
    else:
        dist_const = False
        dist = np.concatenate([disturbance_table(disturbance, times, n),
                               disturbance_table(disturbance, stage_times(steps, h, substeps), n).reshape(-1, n)])
    q_step = 0.0 if spec.encoder_counts is None else 2.0 * np.pi / spec.encoder_counts
    noise = sensor_noise(spec, rows, n)
    is_ladrc = isinstance(controller, LADRC)
    flex = plant.any_flexible
    empty = lambda: np.empty((rows, n))  # noqa: E731
    none2 = np.empty((0, n))
    res = SimulationResult(
        controller=name, kind="ladrc" if is_ladrc else "pid", t=times.copy(),
        q_ref=empty(), q=empty(), v=empty(), tau=empty(),
        z=np.empty((rows, 3, n)) if is_ladrc else None, f=empty() if is_ladrc else None,
        b0=np.array(controller.b0) if is_ladrc else None, reference_kind=reference_kind,
        tau_cmd=empty() if limited else None,
        theta=empty() if flex else None, tau_sensor=empty() if flex else None, substeps=substeps)
    args = (chain_t, drives, eps, viscous_only, motor_side, any_flex,
            int(kind), ctrl, ff, aw, de, bool(limited), limits,
            float(q_step), float(spec.noise_std), int(spec.delay_samples), noise, spec.measure == "motor",
            ref, dist_const, dist,
            q0, v0, h, int(steps), substeps, float(max_speed),
            res.q_ref, res.q, res.v, res.tau,
            res.z if is_ladrc else np.empty((0, 3, n)), res.f if is_ladrc else none2,
            res.tau_cmd if limited else none2, res.theta if flex else none2,
            res.tau_sensor if flex else none2, np.zeros((6, n)))
    return args, res


def restore_controller(controller, args: tuple, res: SimulationResult, rows_written: int) -> None:
    """Leave ``controller`` in the state :func:`ladrc.simulation.simulate` leaves it in: after its last
    update (the kernel ran a copy of its equations; this copies the final state back)."""
    state = args[-1]
    n = state.shape[1]
    last = rows_written - 1
    tau = res.tau[last] if rows_written > 0 else np.zeros(n)
    if isinstance(controller, LADRC):
        controller._z[:] = state[0:3]
        controller._u_prev[:] = state[3]
    else:
        controller._integral[:] = state[3]
        controller._prev[:] = state[4]
        controller._v0[:] = args[V0_ARG]
    controller._tau[:] = tau
    controller._tau_cmd[:] = state[5]
    controller._started = rows_written > 0


def finish(res: SimulationResult, outcome: tuple, name: str, h: float, max_speed: float,
           on_divergence: str) -> SimulationResult:
    """Turn the kernel's outcome into the result (or the partial result and the error) of ``simulate``."""
    from .layout import DIVERGED

    status, rows_written, joint, speed, finite = outcome
    if status != DIVERGED:
        return res
    tb = rows_written * h
    what = "non-finite state" if not finite else f"|v| = {speed:.3g} rad/s > max_speed {max_speed:g}"
    msg = f"{name}: simulation diverged at t = {tb:.6g} s, joint {joint}: {what}"
    res.diverged = msg
    part = res.truncated(rows_written)
    if on_divergence == "return":
        return part
    raise DivergenceError(msg, tb, int(joint), part)


def simulate_compiled(plant: Plant | Robot, controller, reference, disturbance, q0: np.ndarray, v0: np.ndarray,
                      duration: float, sample_time: float, *, name: str = "controller", reference_kind: str = "step",
                      sensor: SensorSpec | None = None, substeps: int | Literal["auto"] = "auto",
                      max_speed: float = DEFAULT_MAX_SPEED, on_divergence: Literal["raise", "return"] = "raise",
                      progress: Callable[[float], None] | None = None) -> SimulationResult:
    """:func:`ladrc.simulation.simulate`, compiled: same arguments, same :class:`SimulationResult`.

    The whole loop (sensor, controller, plant dynamics, RK4, logging, divergence
    test) runs in one Numba kernel; the results agree with the Pinocchio path to
    rounding (see ``docs/performance.md`` for the measured differences).

    Parameters
    ----------
    As :func:`ladrc.simulation.simulate`. ``progress`` is called with 0.0 before
    and 1.0 after the run (the kernel does not call back into Python).

    Raises
    ------
    UnsupportedByCompiled
        The controller, plant or model is one the compiled engine does not run
        (:func:`unsupported_reason` says why); use :func:`ladrc.simulation.simulate`.
    DivergenceError
        As ``simulate`` (with ``on_divergence="raise"``).
    """
    from .engine import kernels

    args, res = prepare(plant, controller, reference, disturbance, q0, v0, duration, sample_time, name=name,
                        reference_kind=reference_kind, sensor=sensor, substeps=substeps, max_speed=max_speed)
    if progress is not None:
        progress(0.0)
    outcome = kernels().closed_loop(*args)
    restore_controller(controller, args, res, int(outcome[1]))
    out = finish(res, outcome, name, float(sample_time), float(max_speed), on_divergence)
    if progress is not None and out.diverged is None:
        progress(1.0)
    return out
