"""Actuator limits applied by a controller's output stage: torque rate, then torque magnitude.

    tau(k) = clip(tau(k-1) + clip(tau_cmd(k) - tau(k-1), ±rate·h), ±limit)

with ``tau(-1) = 0`` (the drive starts unpowered). The controller feeds the
*applied* ``tau(k)`` back to its own state (anti-windup), and the plant receives
exactly ``tau(k)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TorqueLimits:
    """Per-joint torque saturation and rate limit.

    Attributes
    ----------
    torque_limit : ndarray, shape (n,), N·m
        ``|tau| <= torque_limit`` (``inf``: none).
    rate_limit : ndarray, shape (n,), N·m/s
        ``|tau(k) - tau(k-1)| <= rate_limit · h`` (``inf``: none).
    """

    torque_limit: np.ndarray
    rate_limit: np.ndarray

    @property
    def active(self) -> bool:
        """True when any limit is finite."""
        return bool(np.isfinite(self.torque_limit).any() or np.isfinite(self.rate_limit).any())

    def apply(self, tau_cmd: np.ndarray, tau_prev: np.ndarray, sample_time: float) -> np.ndarray:
        """The applied torque for command ``tau_cmd`` after ``tau_prev`` (both shape (n,), N·m)."""
        step = self.rate_limit * sample_time
        tau = tau_prev + np.clip(tau_cmd - tau_prev, -step, step)
        return np.clip(tau, -self.torque_limit, self.torque_limit)


def make_limits(n: int, torque_limit=None, torque_rate_limit=None) -> TorqueLimits | None:
    """Build :class:`TorqueLimits` from optional per-joint values (``None`` when neither is given)."""
    from ._arrays import joint_vector

    if torque_limit is None and torque_rate_limit is None:
        return None
    lim = np.full(n, np.inf) if torque_limit is None else np.array(
        joint_vector(torque_limit, n, "torque_limit", positive=True, allow_inf=True))
    rate = np.full(n, np.inf) if torque_rate_limit is None else np.array(
        joint_vector(torque_rate_limit, n, "torque_rate_limit", positive=True, allow_inf=True))
    return TorqueLimits(lim, rate)
