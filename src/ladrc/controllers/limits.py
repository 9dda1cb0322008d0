"""Actuator limits applied by a controller's output stage: torque rate, then torque magnitude.

    tau(k) = clip(tau(k-1) + clip(tau_cmd(k) - tau(k-1), ±rate·h), ±limit)

with ``tau(-1) = 0`` (the drive starts unpowered). The controller feeds the
*applied* ``tau(k)`` back to its own state (anti-windup), and the plant receives
exactly ``tau(k)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._subset import numba_subset

#: Rows of the ``limits`` array (shape (2, n)) the per-sample functions take.
TORQUE_LIMIT, RATE_LIMIT = 0, 1


@numba_subset
def limit_torque(j: int, cmd: float, prev: float, limits: np.ndarray, h: float) -> float:
    """The output stage of joint ``j``: rate limit, then saturation (N·m; NaN passes through).

    ``cmd``: the law's command, ``prev``: the torque applied at the previous sample,
    ``limits``: shape (2, n) (rows :data:`TORQUE_LIMIT`, :data:`RATE_LIMIT`; ``inf``: none),
    ``h``: sample time (s).
    """
    step = limits[RATE_LIMIT, j] * h
    d = cmd - prev
    if d < -step:
        d = -step
    elif d > step:
        d = step
    t = prev + d
    lim = limits[TORQUE_LIMIT, j]
    if t < -lim:
        t = -lim
    elif t > lim:
        t = lim
    return t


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
        lim = self.as_array()
        cmd = np.asarray(tau_cmd, dtype=float)
        prev = np.asarray(tau_prev, dtype=float)
        return np.array([limit_torque(j, float(cmd[j]), float(prev[j]), lim, float(sample_time))
                         for j in range(cmd.size)])

    def as_array(self) -> np.ndarray:
        """The limits as the array :func:`limit_torque` takes, shape (2, n)."""
        return np.stack([self.torque_limit, self.rate_limit]).astype(float)


def limits_array(limits: "TorqueLimits | None", n: int) -> np.ndarray:
    """``limits.as_array()``, or an array of ``inf`` (no limit) for ``None``; shape (2, n)."""
    return np.full((2, n), np.inf) if limits is None else limits.as_array()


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
