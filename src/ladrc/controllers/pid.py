"""Per-joint discrete PID, the paper's comparison controller.

With ``e = q_ref - q`` sampled every ``h``:

    I(k)   = I(k-1) + h e(k)                     (clamped, see ``integral_limit``)
    D(k)   = (e(k) - e(k-1)) / h                 (derivative of the error, the default)
           or -(q(k) - q(k-1)) / h               (``derivative="measurement"``)
    tau(k) = K_p e(k) + K_i I(k) + K_d D(k)

With torque limits (see :mod:`.limits`) the integral is frozen at a sample whose
command is limited in the direction the error pushes (conditional integration,
the PID's anti-windup).

At the first sample after ``reset(q0, v0)`` there is no previous sample; the
derivative then uses the known initial velocity: ``v_ref(0) - v0`` (error) or
``-v0`` (measurement), so the first torque has no derivative kick.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..errors import InputError
from ._arrays import joint_vector
from .limits import make_limits

Derivative = Literal["error", "measurement"]


class PID:
    """Per-joint discrete PID.

    Parameters
    ----------
    sample_time : float, s
    kp : array_like, shape (n,), N·m/rad
        Proportional gains (the length fixes ``n``).
    ki : array_like, shape (n,), N·m/(rad·s)
        Integral gains (default 0).
    kd : array_like, shape (n,), N·m·s/rad
        Derivative gains (default 0).
    derivative : {"error", "measurement"}
        What the D term differentiates (default ``"error"``, the paper's structure).
    integral_limit : array_like, shape (n,), N·m, optional
        Bound on ``|K_i I|``, the integral term's torque (anti-windup clamp).
    torque_limit : array_like, shape (n,), N·m, optional
        Output saturation.
    torque_rate_limit : array_like, shape (n,), N·m/s, optional
        Output rate limit.
    """

    def __init__(self, sample_time: float, kp, ki=0.0, kd=0.0, derivative: Derivative = "error",
                 integral_limit=None, torque_limit=None, torque_rate_limit=None) -> None:
        if not (np.isfinite(sample_time) and sample_time > 0):
            raise InputError(f"sample_time: must be > 0, got {sample_time!r}")
        if derivative not in ("error", "measurement"):
            raise InputError(f"derivative: expected 'error' or 'measurement', got {derivative!r}")
        self.sample_time = float(sample_time)
        self.kp = joint_vector(kp, None, "kp", nonnegative=True)
        n = self.kp.size
        self.ki = joint_vector(ki, n, "ki", nonnegative=True)
        self.kd = joint_vector(kd, n, "kd", nonnegative=True)
        self.derivative: Derivative = derivative
        self.integral_limit = (None if integral_limit is None
                               else joint_vector(integral_limit, n, "integral_limit", nonnegative=True))
        with np.errstate(divide="ignore"):
            self._i_max = (None if self.integral_limit is None
                           else np.where(self.ki > 0, self.integral_limit / np.where(self.ki > 0, self.ki, 1.0), np.inf))
        self.limits = make_limits(n, torque_limit, torque_rate_limit)
        self._tau = np.zeros(n)
        self._tau_cmd = np.zeros(n)
        self._integral = np.zeros(n)
        self._prev = np.zeros(n)
        self._v0 = np.zeros(n)
        self._started = False

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.kp.size

    @property
    def integral(self) -> np.ndarray:
        """Integral of the error, shape (n,), rad·s (a copy)."""
        return self._integral.copy()

    @property
    def tau_cmd(self) -> np.ndarray:
        """Torque the PID law asked for at the last update, before limits, shape (n,), N·m."""
        return self._tau_cmd.copy()

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Clear the integral; remember ``v0`` (rad/s) for the first derivative.

        Parameters
        ----------
        q0 : ndarray, shape (n,), rad
        v0 : ndarray, shape (n,), rad/s, optional (default zero)
        """
        joint_vector(q0, self.n, "q0")
        self._v0[:] = 0.0 if v0 is None else joint_vector(v0, self.n, "v0")
        self._integral[:] = 0.0
        self._tau[:] = 0.0
        self._tau_cmd[:] = 0.0
        self._started = False

    def update(self, t: float, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray | None = None,
               a_ref: np.ndarray | None = None) -> np.ndarray:
        """One controller sample.

        Parameters
        ----------
        t : float, s
        q : ndarray, shape (n,), rad (measured)
        q_ref : ndarray, shape (n,), rad
        v_ref : ndarray, shape (n,), rad/s, optional
            Used only at the first sample (derivative of the error).
        a_ref : ndarray, shape (n,), optional
            Unused (part of the controller contract).

        Returns
        -------
        tau : ndarray, shape (n,), N·m
        """
        h = self.sample_time
        q = np.asarray(q, dtype=float)
        e = np.asarray(q_ref, dtype=float) - q
        signal = e if self.derivative == "error" else -q
        if self._started:
            d = (signal - self._prev) / h
        elif self.derivative == "error":
            d = (np.zeros(self.n) if v_ref is None else np.asarray(v_ref, dtype=float)) - self._v0
        else:
            d = -self._v0
        self._started = True
        self._prev[:] = signal
        previous = self._integral.copy()
        self._integral += h * e
        if self._i_max is not None:
            np.clip(self._integral, -self._i_max, self._i_max, out=self._integral)
        tau_cmd = self.kp * e + self.ki * self._integral + self.kd * d
        if self.limits is None:
            tau = tau_cmd
        else:
            tau = self.limits.apply(tau_cmd, self._tau, h)
            windup = (tau != tau_cmd) & (np.sign(e) == np.sign(tau_cmd - tau))
            if windup.any():
                self._integral[windup] = previous[windup]
                tau_cmd = self.kp * e + self.ki * self._integral + self.kd * d
                tau = self.limits.apply(tau_cmd, self._tau, h)
        self._tau_cmd[:] = tau_cmd
        self._tau[:] = tau
        return tau
