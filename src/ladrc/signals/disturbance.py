"""External disturbance torques ``tau_d(t)`` on each joint.

The plant adds ``tau_d`` to the joint torque:
``D(q) q̈ + B(q, v) v + G(q) + F_v v = tau + tau_d`` (so the paper's
generalized disturbance is ``ω = -tau_d``). Every disturbance is an object with
``evaluate(t) -> ndarray, shape (n,), N·m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .reference import read_time_table


@dataclass(frozen=True)
class ConstantDisturbance:
    """``tau_d = value`` at all times (``value`` zero gives the ``none`` disturbance).

    Parameters
    ----------
    value : ndarray, shape (n,), N·m
    """

    value: np.ndarray

    def evaluate(self, t: float) -> np.ndarray:
        """Disturbance torque at ``t`` (s), shape (n,), N·m."""
        return self.value.copy()

    def evaluate_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s): shape (m, n), N·m."""
        return np.tile(self.value, (np.asarray(times).size, 1)).astype(float)


@dataclass(frozen=True)
class StepDisturbance:
    """``tau_d = 0`` before ``time``, ``value`` from ``time`` on.

    Parameters
    ----------
    value : ndarray, shape (n,), N·m
    time : ndarray, shape (n,), s
    """

    value: np.ndarray
    time: np.ndarray

    def evaluate(self, t: float) -> np.ndarray:
        """Disturbance torque at ``t`` (s), shape (n,), N·m."""
        return np.where(t >= self.time, self.value, 0.0)

    def evaluate_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s): shape (m, n), N·m."""
        times = np.asarray(times, dtype=float).reshape(-1, 1)
        return np.where(times >= self.time, self.value, 0.0)


@dataclass(frozen=True)
class SineDisturbance:
    """``tau_d = offset + amplitude·sin(omega·t + phase)`` per joint.

    Parameters
    ----------
    offset, amplitude : ndarray, shape (n,), N·m
    omega : ndarray, shape (n,), rad/s
    phase : ndarray, shape (n,), rad
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def evaluate(self, t: float) -> np.ndarray:
        """Disturbance torque at ``t`` (s), shape (n,), N·m."""
        return self.offset + self.amplitude * np.sin(self.omega * t + self.phase)

    def evaluate_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s), bit for bit: shape (m, n), N·m."""
        times = np.asarray(times, dtype=float).reshape(-1, 1)
        return self.offset + self.amplitude * np.sin(self.omega * times + self.phase)


class CsvDisturbance:
    """A disturbance read from a CSV file ``t, tau_1..tau_n``, linearly interpolated.

    Linear (not spline) interpolation keeps steps in the file as steps. Outside
    the file's range the end values are held.

    Parameters
    ----------
    path : str or Path
    n : int
    """

    def __init__(self, path: str | Path, n: int, field: str = "disturbance.file") -> None:
        self.path = str(path)
        self._t, self._values = read_time_table(path, n, field, "tau")

    def evaluate(self, t: float) -> np.ndarray:
        """Disturbance torque at ``t`` (s), shape (n,), N·m."""
        tt = self._t
        k = int(np.searchsorted(tt, t, side="right")) - 1
        if k < 0:
            return self._values[0].copy()
        if k >= tt.size - 1:
            return self._values[-1].copy()
        w = (t - tt[k]) / (tt[k + 1] - tt[k])
        return (1.0 - w) * self._values[k] + w * self._values[k + 1]

    def evaluate_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s), bit for bit: shape (m, n), N·m."""
        times = np.asarray(times, dtype=float).reshape(-1)
        tt, vals = self._t, self._values
        k = np.searchsorted(tt, times, side="right") - 1
        out = np.empty((times.size, vals.shape[1]))
        low = k < 0
        high = k >= tt.size - 1
        mid = ~(low | high)
        out[low] = vals[0]
        out[high] = vals[-1]
        km = k[mid]
        w = ((times[mid] - tt[km]) / (tt[km + 1] - tt[km]))[:, None]
        out[mid] = (1.0 - w) * vals[km] + w * vals[km + 1]
        return out
