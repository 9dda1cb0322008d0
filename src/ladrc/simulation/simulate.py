"""Sampled-data closed-loop simulation.

The controller runs every ``sample_time`` h on the sensor's reading; its torque
is held (zero-order hold) until the next sample. Between samples the plant
(:class:`~.plant.Plant`: links, rigid or flexible drives, friction) is
integrated with classical RK4 using ``substeps`` equal steps per sample (the
disturbance is evaluated at each RK4 stage time). ``substeps="auto"`` picks the
number from the plant's fastest local rate (:func:`~.plant.auto_substeps`): 1
for a rigid arm without stiff friction.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, Protocol

import numpy as np

from ..errors import DivergenceError, InputError
from ..robot import Robot
from .plant import Drives, Plant, auto_substeps
from .result import SimulationResult
from .sensors import Sensor, SensorSpec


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


def rk4_interval(plant: Plant | Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray, disturbance: Disturbance,
                 t: float, h: float, substeps: int, a0: np.ndarray | None = None,
                 theta: np.ndarray | None = None, w: np.ndarray | None = None,
                 alpha0: np.ndarray | None = None):
    """Integrate the plant over one control interval with torque ``tau`` held.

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
    if not flex:
        theta = w = np.zeros_like(q)
    hs = h / substeps
    for s in range(substeps):
        ts = t + s * hs
        if s == 0 and a0 is not None:
            k1a, k1b = a0, (alpha0 if alpha0 is not None else a0)
        else:
            k1a, k1b = plant.accelerations(q, v, theta, w, tau, disturbance.evaluate(ts))
        dmid = disturbance.evaluate(ts + 0.5 * hs)
        q2, v2, th2, w2 = q + 0.5 * hs * v, v + 0.5 * hs * k1a, theta + 0.5 * hs * w, w + 0.5 * hs * k1b
        k2a, k2b = plant.accelerations(q2, v2, th2, w2, tau, dmid)
        q3, v3, th3, w3 = q + 0.5 * hs * v2, v + 0.5 * hs * k2a, theta + 0.5 * hs * w2, w + 0.5 * hs * k2b
        k3a, k3b = plant.accelerations(q3, v3, th3, w3, tau, dmid)
        q4, v4, th4, w4 = q + hs * v3, v + hs * k3a, theta + hs * w3, w + hs * k3b
        k4a, k4b = plant.accelerations(q4, v4, th4, w4, tau, disturbance.evaluate(ts + hs))
        q = q + hs / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + hs / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        if flex:
            theta = theta + hs / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4)
            w = w + hs / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    if not flex:
        return q, v
    rigid = ~plant.flexible
    theta = np.where(rigid, q, theta)
    w = np.where(rigid, v, w)
    return q, v, theta, w


def simulate(plant: Plant | Robot, controller: Controller, reference: Reference, disturbance: Disturbance,
             q0: np.ndarray, v0: np.ndarray, duration: float, sample_time: float, *, name: str = "controller",
             reference_kind: str = "step", sensor: SensorSpec | None = None,
             substeps: int | Literal["auto"] = "auto", max_speed: float = DEFAULT_MAX_SPEED,
             on_divergence: Literal["raise", "return"] = "raise",
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Simulate one controller on a plant.

    Parameters
    ----------
    plant : Plant or Robot
        A :class:`Robot` is simulated as a rigid arm (its armature and viscous friction).
    controller : LADRC or PID (anything with ``reset``/``update``)
    reference : object with ``evaluate(t) -> (q, v, a)``
    disturbance : object with ``evaluate(t) -> tau_d`` (N·m, shape (n,))
    q0, v0 : ndarray, shape (n,)
        Initial state (rad, rad/s); motors start with ``theta = q0``, ``w = v0``
        (relaxed transmissions). The controller is reset to the measured ``q0``.
    duration : float, s
        Rows are logged at ``t = k·sample_time`` for ``k = 0 .. round(duration/sample_time)``.
    sample_time : float, s
    sensor : SensorSpec, optional
        Default: an ideal link encoder.
    substeps : int or "auto"
        RK4 steps per control interval (default ``"auto"``, see :func:`~.plant.auto_substeps`).
    max_speed : float, rad/s
        ``|v_j|`` (or ``|w_j|``) beyond this, or a non-finite state, stops the run as diverged.
    on_divergence : {"raise", "return"}
        ``"raise"``: raise :class:`DivergenceError` carrying the partial result in
        ``.result``; ``"return"``: return the partial result with ``diverged`` set.
    progress : callable, optional
        Called with the completed fraction (0..1) about a hundred times.

    Returns
    -------
    SimulationResult
    """
    plant = as_plant(plant)
    n = plant.n
    h = float(sample_time)
    steps = int(round(duration / h))
    rows = steps + 1
    if substeps == "auto":
        substeps = auto_substeps(plant, q0, h, v0, duration)
    if not (isinstance(substeps, int) and substeps >= 1):
        raise InputError(f"simulation.substeps: expected a positive integer or 'auto', got {substeps!r}")
    spec = (sensor or SensorSpec()).for_plant(plant.any_flexible)
    reader = Sensor(spec, n)
    flex = plant.any_flexible
    motor_measured = spec.measure == "motor"
    q = np.array(q0, dtype=float).copy()
    v = np.array(v0, dtype=float).copy()
    theta, w = q.copy(), v.copy()
    is_ladrc = hasattr(controller, "b0") and hasattr(controller, "z")
    limited = getattr(controller, "limits", None) is not None
    b0 = np.array(controller.b0) if is_ladrc else None
    empty = lambda: np.empty((rows, n))  # noqa: E731
    res = SimulationResult(
        controller=name, kind="ladrc" if is_ladrc else "pid", t=np.arange(rows) * h,
        q_ref=empty(), q=empty(), v=empty(), tau=empty(),
        z=np.empty((rows, 3, n)) if is_ladrc else None, f=empty() if is_ladrc else None,
        b0=b0, reference_kind=reference_kind, tau_cmd=empty() if limited else None,
        theta=empty() if flex else None, tau_sensor=empty() if flex else None, substeps=substeps)
    reader.reset(theta if motor_measured else q)
    controller.reset(theta.copy() if motor_measured else q.copy(), v.copy())
    every = max(1, rows // 100)
    for k in range(rows):
        t = k * h
        q_ref, v_ref, a_ref = reference.evaluate(t)
        y = reader.read(theta if motor_measured else q)
        tau = np.array(controller.update(t, y, q_ref, v_ref, a_ref), dtype=float)
        a, alpha = plant.accelerations(q, v, theta, w, tau, disturbance.evaluate(t))
        res.q_ref[k] = q_ref
        res.q[k] = q
        res.v[k] = v
        res.tau[k] = tau
        if limited:
            res.tau_cmd[k] = controller.tau_cmd
        if flex:
            res.theta[k] = theta
            res.tau_sensor[k] = plant.sensor_torque(q, v, theta, w, tau, a)
        if is_ladrc:
            res.z[k] = controller.z
            res.f[k] = (alpha if motor_measured else a) - b0 * tau
        if progress is not None and k % every == 0:
            progress(k / rows)
        if k == steps:
            break
        if flex:
            q, v, theta, w = rk4_interval(plant, q, v, tau, disturbance, t, h, substeps, a0=a, theta=theta, w=w,
                                          alpha0=alpha)
            speed = np.maximum(np.abs(v), np.abs(w))
            finite = np.isfinite(q) & np.isfinite(v) & np.isfinite(theta) & np.isfinite(w)
        else:
            q, v = rk4_interval(plant, q, v, tau, disturbance, t, h, substeps, a0=a)
            speed = np.abs(v)
            finite = np.isfinite(q) & np.isfinite(v)
        bad = ~finite | (speed > max_speed)
        if bad.any():
            j = int(np.argmax(bad)) + 1
            tb = (k + 1) * h
            what = ("non-finite state" if not finite[j - 1]
                    else f"|v| = {speed[j - 1]:.3g} rad/s > max_speed {max_speed:g}")
            msg = f"{name}: simulation diverged at t = {tb:.6g} s, joint {j}: {what}"
            res.diverged = msg
            part = res.truncated(k + 1)
            if on_divergence == "return":
                return part
            raise DivergenceError(msg, tb, j, part)
    if progress is not None:
        progress(1.0)
    return res
