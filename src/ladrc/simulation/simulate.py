"""Sampled-data closed-loop simulation.

The controller runs every ``sample_time`` h; its torque is held (zero-order
hold) until the next sample. Between samples the plant
``D(q) q̈ + B(q, v) v + G(q) + F_v v = tau + tau_d(t)`` is integrated with
classical RK4 using ``substeps`` equal steps per sample (the disturbance is
evaluated at each RK4 stage time).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, Protocol

import numpy as np

from ..errors import DivergenceError
from ..robot import Robot
from ..robot.dynamics import forward_dynamics
from .result import SimulationResult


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


def rk4_interval(robot: Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray, disturbance: Disturbance,
                 t: float, h: float, substeps: int, a0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the plant over one control interval with torque ``tau`` held.

    Parameters
    ----------
    q, v : ndarray, shape (n,)
        State at ``t`` (rad, rad/s).
    tau : ndarray, shape (n,), N·m
    t, h : float, s
        Interval start and length.
    substeps : int
        RK4 steps per interval.
    a0 : ndarray, shape (n,), optional
        Acceleration at ``(t, q, v)`` if already known (saves one evaluation).

    Returns
    -------
    q, v : ndarray, shape (n,)
        State at ``t + h``.
    """
    hs = h / substeps
    for s in range(substeps):
        ts = t + s * hs
        if s == 0 and a0 is not None:
            k1v = a0
        else:
            k1v = forward_dynamics(robot, q, v, tau + disturbance.evaluate(ts))
        k1q = v
        dmid = disturbance.evaluate(ts + 0.5 * hs)
        q2, v2 = q + 0.5 * hs * k1q, v + 0.5 * hs * k1v
        k2v = forward_dynamics(robot, q2, v2, tau + dmid)
        q3, v3 = q + 0.5 * hs * v2, v + 0.5 * hs * k2v
        k3v = forward_dynamics(robot, q3, v3, tau + dmid)
        q4, v4 = q + hs * v3, v + hs * k3v
        k4v = forward_dynamics(robot, q4, v4, tau + disturbance.evaluate(ts + hs))
        q = q + hs / 6.0 * (k1q + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + hs / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q, v


def simulate(robot: Robot, controller: Controller, reference: Reference, disturbance: Disturbance,
             q0: np.ndarray, v0: np.ndarray, duration: float, sample_time: float, *, name: str = "controller",
             reference_kind: str = "step", substeps: int = 1, max_speed: float = DEFAULT_MAX_SPEED,
             on_divergence: Literal["raise", "return"] = "raise",
             progress: Callable[[float], None] | None = None) -> SimulationResult:
    """Simulate one controller on the rigid arm.

    Parameters
    ----------
    robot : Robot
    controller : LADRC or PID (anything with ``reset``/``update``)
    reference : object with ``evaluate(t) -> (q, v, a)``
    disturbance : object with ``evaluate(t) -> tau_d`` (N·m, shape (n,))
    q0, v0 : ndarray, shape (n,)
        Initial state (rad, rad/s); the controller is reset to it.
    duration : float, s
        Rows are logged at ``t = k·sample_time`` for ``k = 0 .. round(duration/sample_time)``.
    sample_time : float, s
    substeps : int
        RK4 steps per control interval (default 1).
    max_speed : float, rad/s
        ``|v_j|`` beyond this (or a non-finite state) stops the run as diverged.
    on_divergence : {"raise", "return"}
        ``"raise"``: raise :class:`DivergenceError` carrying the partial result in
        ``.result``; ``"return"``: return the partial result with ``diverged`` set.
    progress : callable, optional
        Called with the completed fraction (0..1) about a hundred times.

    Returns
    -------
    SimulationResult
    """
    n = robot.n
    h = float(sample_time)
    steps = int(round(duration / h))
    rows = steps + 1
    q = np.array(q0, dtype=float).copy()
    v = np.array(v0, dtype=float).copy()
    is_ladrc = hasattr(controller, "b0") and hasattr(controller, "z")
    b0 = np.array(controller.b0) if is_ladrc else None
    res = SimulationResult(
        controller=name, kind="ladrc" if is_ladrc else "pid", t=np.arange(rows) * h,
        q_ref=np.empty((rows, n)), q=np.empty((rows, n)), v=np.empty((rows, n)), tau=np.empty((rows, n)),
        z=np.empty((rows, 3, n)) if is_ladrc else None, f=np.empty((rows, n)) if is_ladrc else None,
        b0=b0, reference_kind=reference_kind)
    controller.reset(q.copy(), v.copy())
    every = max(1, rows // 100)
    for k in range(rows):
        t = k * h
        q_ref, v_ref, a_ref = reference.evaluate(t)
        tau = np.array(controller.update(t, q.copy(), q_ref, v_ref, a_ref), dtype=float)
        a = forward_dynamics(robot, q, v, tau + disturbance.evaluate(t))
        res.q_ref[k] = q_ref
        res.q[k] = q
        res.v[k] = v
        res.tau[k] = tau
        if is_ladrc:
            res.z[k] = controller.z
            res.f[k] = a - b0 * tau
        if progress is not None and k % every == 0:
            progress(k / rows)
        if k == steps:
            break
        q, v = rk4_interval(robot, q, v, tau, disturbance, t, h, substeps, a0=a)
        bad = ~np.isfinite(q) | ~np.isfinite(v) | (np.abs(v) > max_speed)
        if bad.any():
            j = int(np.argmax(bad)) + 1
            tb = (k + 1) * h
            what = ("non-finite state" if not (np.isfinite(q[j - 1]) and np.isfinite(v[j - 1]))
                    else f"|v| = {abs(v[j - 1]):.3g} rad/s > max_speed {max_speed:g}")
            msg = f"{name}: simulation diverged at t = {tb:.6g} s, joint {j}: {what}"
            res.diverged = msg
            part = res.truncated(k + 1)
            if on_divergence == "return":
                return part
            raise DivergenceError(msg, tb, j, part)
    if progress is not None:
        progress(1.0)
    return res
