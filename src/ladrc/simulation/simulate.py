"""Sampled-data closed-loop simulation.

The controller runs every ``sample_time`` h (the controller's own: it owns the
sample time) on the sensor's reading; its torque
is held (zero-order hold) until the next sample. Between samples the plant
(:class:`~.plant.Plant`: links, rigid or flexible drives, friction) is
integrated with classical RK4 using ``substeps`` equal steps per sample (the
disturbance is evaluated at each RK4 stage time). ``substeps="auto"`` picks the
number from the plant's fastest local rate (:func:`~.plant.auto_substeps`): 1
for a rigid arm without stiff friction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Literal, Protocol

import numpy as np

from ..controllers.registry import controller_type
from ..errors import DivergenceError, InputError
from ..robot import Robot
from .integrate import (Q, RK4_STAGES, STAGE_MID, STAGE_START, STATE_ROWS, THETA, V, W, first_diverged,
                        rigid_motor_rows, rk4_steps)
from .plant import FLEXIBLE, Drives, Plant
from .result import SimulationResult
from .sensors import CHANNELS, Sensor, SensorSpec, initial_deflection, initial_measurement, true_channels
from .timing import Timing, logged_rows, run_timing

class Controller(Protocol):
    """What the simulator needs of a controller."""

    def reset(self, q0: np.ndarray, v0: np.ndarray) -> None: ...

    def update(self, t: float, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray,
               a_ref: np.ndarray) -> np.ndarray: ...


class Reference(Protocol):
    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


class Disturbance(Protocol):
    def evaluate(self, t: float) -> np.ndarray: ...


#: Default bound on |v| (rad/s) beyond which a run counts as diverged.
DEFAULT_MAX_SPEED = 100.0


def as_plant(system: Robot | Plant) -> Plant:
    """A :class:`Plant` for ``system``: a Robot becomes a rigid plant with its own armature and friction."""
    if isinstance(system, Plant):
        return system
    return Plant(system, Drives.rigid(system))


def initial_state(n: int, q0, v0) -> tuple[np.ndarray, np.ndarray]:
    """``q0``, ``v0`` as float vectors of exactly ``n`` values (rad, rad/s).

    Raises
    ------
    InputError (a ValueError)
        Naming ``q0`` or ``v0``, the expected and the given length.
    """
    out = []
    for label, value in (("q0", q0), ("v0", v0)):
        arr = np.array(value, dtype=float).reshape(-1) if value is not None else None
        if arr is None or arr.size != n:
            got = "None" if arr is None else f"{arr.size} values"
            raise InputError(f"{label}: expected {n} values (one per joint of the plant), got {got}")
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{label}: values must be finite, got {arr.tolist()}")
        out.append(arr.copy())
    return out[0], out[1]


def _reference_derivative(ctx, xs, c, kprev, s, stage, out):
    """The reference engine's ``deriv`` of :func:`~.integrate.rk4_steps`: the derivative at state ``xs``
    into ``out`` (:meth:`~.plant.Plant.derivative`, the right-hand side on Pinocchio), at stage ``stage``
    of RK4 step ``s`` (``c``, ``kprev``: unused). ``ctx`` is ``[plant, disturbance, hs, tau, t0]`` with ``t0`` the
    interval's start time (s)."""
    plant, disturbance, hs, tau, t0 = ctx
    ts = t0 + s * hs
    t = ts if stage == STAGE_START else (ts + 0.5 * hs if stage == STAGE_MID else ts + hs)
    plant.derivative(xs, tau, disturbance.evaluate(t), out)


def rk4_interval(plant: Plant | Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray, disturbance: Disturbance,
                 t: float, h: float, substeps: int, a0: np.ndarray | None = None,
                 theta: np.ndarray | None = None, w: np.ndarray | None = None,
                 alpha0: np.ndarray | None = None):
    """Integrate the plant over one control interval with torque ``tau`` held
    (the RK4 loop of :mod:`.integrate` on Pinocchio's dynamics).

    Parameters
    ----------
    plant : Plant or Robot
    q, v : ndarray, shape (n,)
        Link state at ``t`` (rad, rad/s).
    tau : ndarray, shape (n,), N·m
    t, h : float, s
        Interval start and length.
    substeps : int
        RK4 steps per interval.
    a0, alpha0 : ndarray, shape (n,), optional
        Link and motor accelerations at ``t`` if already known (saves one evaluation).
    theta, w : ndarray, shape (n,), optional
        Motor state (link side); required for a plant with flexible joints.

    Returns
    -------
    (q, v) for a rigid plant, or (q, v, theta, w) for a flexible one; each shape (n,).
    """
    plant = as_plant(plant)
    flex = plant.any_flexible
    x = np.zeros((STATE_ROWS, plant.n))
    x[Q], x[V] = q, v
    x[THETA] = q if theta is None else theta
    x[W] = v if w is None else w
    ks = np.zeros((RK4_STAGES,) + x.shape)
    xs = np.zeros_like(x)
    ctx = [plant, disturbance, h / substeps, np.asarray(tau, dtype=float), float(t)]
    if a0 is not None:
        ks[0, Q], ks[0, V], ks[0, THETA] = x[V], a0, x[W]
        ks[0, W] = a0 if alpha0 is None else alpha0
    else:
        _reference_derivative(ctx, x, 0.0, ks[0], 0, STAGE_START, ks[0])
    rk4_steps(_reference_derivative, ctx, x, ks, xs, substeps, h / substeps, 4 if flex else 2)
    if not flex:
        return x[Q].copy(), x[V].copy()
    rigid_motor_rows(plant.drive_array[FLEXIBLE], x)
    return x[Q].copy(), x[V].copy(), x[THETA].copy(), x[W].copy()


def simulate_reference(plant: Plant | Robot, controller: Controller, reference: Reference,
                       disturbance: Disturbance, q0: np.ndarray, v0: np.ndarray, duration: float,
                       sample_time: float | None = None, *, name: str = "controller", reference_kind: str = "step",
                       sensor: SensorSpec | None = None, substeps: int | Literal["auto"] = "auto",
                       max_speed: float = DEFAULT_MAX_SPEED, on_divergence: Literal["raise", "return"] = "raise",
                       progress: Callable[[float], None] | None = None, decimate: int | None = None,
                       timing: Timing | None = None) -> SimulationResult:
    """:func:`simulate` with ``engine="pinocchio"``: the Python loop around Pinocchio's dynamics, running
    the same per-sample functions (controller, sensor, plant right-hand side, RK4) as the compiled engine.

    The run's timing is ``timing`` (a :class:`~.timing.Timing`, e.g. a scenario's ``Setup.timing``) or,
    without one, the record :meth:`~.timing.Timing.resolve` makes of ``sample_time``, ``substeps``,
    ``decimate`` (default 1) and the sensor's delay; those given beside ``timing`` must agree with it.

    What it logs besides ``q_ref, q, v, tau`` is what the controller's registered type declares (its
    ``logs``; ``tau_cmd`` when its ``limits`` are set); a controller of no registered type (only the
    :class:`Controller` protocol) logs nothing else."""
    plant = as_plant(plant)
    n = plant.n
    q0, v0 = initial_state(n, q0, v0)
    timing = run_timing(timing, plant, controller, q0, v0, duration, sample_time=sample_time, substeps=substeps,
                        decimate=decimate, sensor=sensor)
    h, steps, rows, substeps, decimate = (timing.sample_time, timing.steps, timing.samples, timing.substeps,
                                          timing.decimate)
    spec = replace(sensor or SensorSpec(), delay_samples=timing.delay_samples).for_plant(plant.any_flexible)
    reader = Sensor(spec, n, plant.drive_array, h, reads=rows)
    flex = plant.any_flexible
    meas = Q if spec.measure == "link" else THETA  # the coordinate whose acceleration the logged f uses
    chan = np.zeros((CHANNELS, n))
    ctype = controller_type(controller)
    logs = ctype.logs if ctype is not None else ()  # what the type declares it logs (none: unregistered)
    observer = "z" in logs
    z_rows = [ctype.state_rows.index(r) for r in ctype.z_rows] if observer else []  # the declared rows of z
    limited = ctype is not None and controller.limits is not None  # (the class contract: limits, tau_cmd)
    modeled = "tau_model" in logs and controller.model != "none"
    res = SimulationResult.allocate(name, ctype.name if ctype is not None else type(controller).__name__,
                                    timing.logged_times(), n, observer=observer, limited=limited,
                                    flexible=flex, b0=np.array(controller.b0) if "b0" in logs else None,
                                    reference_kind=reference_kind, substeps=substeps, decimate=decimate,
                                    modeled=modeled)
    x = np.zeros((STATE_ROWS, n))
    x[Q], x[V], x[THETA], x[W] = q0, v0, q0, v0
    ks = np.zeros((RK4_STAGES,) + x.shape)
    xs = np.zeros_like(x)
    k1 = ks[0]
    tau = np.zeros(n)
    hs = h / substeps
    ctx = [plant, disturbance, hs, tau, 0.0]
    state_rows = 4 if flex else 2
    flexible = plant.drive_array[FLEXIBLE]
    true_channels(spec.code, plant.drive_array, x, chan)
    reader.reset(chan[:spec.channels].copy(), initial_deflection(spec, plant.drive_array, x))
    controller.reset(initial_measurement(spec, plant.drive_array, x), x[V].copy())
    every = max(1, rows // 100)
    for k in range(rows):
        t = k * h
        ctx[4] = t
        q_ref, v_ref, a_ref = reference.evaluate(t)
        true_channels(spec.code, plant.drive_array, x, chan)
        y = reader.read(chan[:spec.channels])
        tau[:] = controller.update(t, y, q_ref, v_ref, a_ref)
        _reference_derivative(ctx, x, 0.0, k1, 0, STAGE_START, k1)
        if k % decimate == 0:
            i = k // decimate
            res.log_row(i, q_ref, x[Q], x[V], tau)
            if limited:
                res.tau_cmd[i] = controller.tau_cmd
            if flex:
                res.theta[i] = x[THETA]
                res.tau_sensor[i] = plant.sensor_torque(x[Q], x[V], x[THETA], x[W], tau, k1[V])
            if observer:
                res.z[i] = controller._state[z_rows]
                ctype.total_disturbance(controller.working_params, k1[W] if meas == THETA else k1[V], tau,
                                        controller._state, res.f[i])
            if modeled:
                res.tau_model[i] = controller.tau_model
        if progress is not None and k % every == 0:
            progress(k / rows)
        if k == steps:
            break
        rk4_steps(_reference_derivative, ctx, x, ks, xs, substeps, hs, state_rows)
        if flex:
            rigid_motor_rows(flexible, x)
        j, speed, finite = first_diverged(x, flex, max_speed)
        if j >= 0:
            part = res.diverge(logged_rows(k, decimate), name, (k + 1) * h, j + 1, speed, finite, max_speed)
            if on_divergence == "return":
                return part
            raise DivergenceError(part.diverged, part.diverged_time, part.diverged_joint, part)
    if progress is not None:
        progress(1.0)
    return res
