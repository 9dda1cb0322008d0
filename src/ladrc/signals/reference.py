"""Joint references ``q_ref(t)`` with their derivatives.

Every reference is an object with ``evaluate(t) -> (q, v, a)``, each of shape
(n,): angle (rad), velocity (rad/s) and acceleration (rad/s²). The derivatives
feed the tracking (feed-forward) law.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import MAX_CSV_BYTES, read_input_text


@dataclass(frozen=True)
class StepReference:
    """Step to ``value`` at ``t = 0``, optionally smoothed into a minimum-jerk move.

    With ``ramp_time = 0`` (default): ``q_ref = value`` from ``t = 0`` (v = a = 0).
    With ``ramp_time = T > 0``: ``q_ref`` moves from ``start`` to ``value`` along the
    quintic ``s(τ) = 10τ³ - 15τ⁴ + 6τ⁵``, ``τ = t/T`` (zero velocity and acceleration
    at both ends), then holds ``value``.

    Parameters
    ----------
    value : ndarray, shape (n,), rad
        Target.
    start : ndarray, shape (n,), rad, optional
        Where the move starts (the initial angle); needed when ``ramp_time > 0``.
    ramp_time : float, s
    """

    value: np.ndarray
    start: np.ndarray | None = None
    ramp_time: float = 0.0

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at time ``t`` (s): ``(q, v, a)``, each shape (n,)."""
        T = self.ramp_time
        if T <= 0.0 or t >= T:
            z = np.zeros_like(self.value)
            return self.value.copy(), z, z.copy()
        tau = max(t, 0.0) / T
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / T
        dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2
        delta = self.value - self.start
        return self.start + s * delta, ds * delta, dds * delta

    @property
    def target(self) -> np.ndarray:
        """The final value, shape (n,), rad."""
        return self.value

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s), bit for bit.

        Returns
        -------
        q, v, a : ndarray, shape (m, n) each (rad, rad/s, rad/s²)
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        m, n = times.size, self.value.size
        q = np.tile(self.value, (m, 1))
        v = np.zeros((m, n))
        a = np.zeros((m, n))
        T = self.ramp_time
        if T <= 0.0:
            return q, v, a
        moving = np.flatnonzero(times < T)
        if moving.size:
            # The polynomial in Python floats, exactly as evaluate() does (numpy's power differs in the last bit).
            s = np.empty(moving.size)
            ds = np.empty(moving.size)
            dds = np.empty(moving.size)
            for i, t in enumerate(times[moving].tolist()):
                tau = max(t, 0.0) / T
                s[i] = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
                ds[i] = 30.0 * tau**2 * (1.0 - tau) ** 2 / T
                dds[i] = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T**2
            delta = self.value - self.start
            q[moving] = self.start + s[:, None] * delta
            v[moving] = ds[:, None] * delta
            a[moving] = dds[:, None] * delta
        return q, v, a


@dataclass(frozen=True)
class SineReference:
    """``q_ref = offset + amplitude·sin(omega·t + phase)`` per joint.

    Parameters
    ----------
    offset, amplitude : ndarray, shape (n,), rad
    omega : ndarray, shape (n,), rad/s
    phase : ndarray, shape (n,), rad
    """

    offset: np.ndarray
    amplitude: np.ndarray
    omega: np.ndarray
    phase: np.ndarray

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at time ``t`` (s): ``(q, v, a)``, each shape (n,)."""
        arg = self.omega * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (self.offset + self.amplitude * s, self.amplitude * self.omega * c,
                -self.amplitude * self.omega**2 * s)

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s), bit for bit.

        Returns
        -------
        q, v, a : ndarray, shape (m, n) each (rad, rad/s, rad/s²)
        """
        times = np.asarray(times, dtype=float).reshape(-1, 1)
        arg = self.omega * times + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return (self.offset + self.amplitude * s, self.amplitude * self.omega * c,
                -self.amplitude * self.omega**2 * s)


def read_time_table(path: str | Path, n: int, field: str, prefix: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV of ``t, <prefix>_1..<prefix>_n`` (header row required).

    Parameters
    ----------
    path : str or Path
    n : int
        Number of joints expected.
    field : str
        Scenario field (for error messages), e.g. ``"reference.file"``.
    prefix : str
        Column prefix, ``"q"`` or ``"tau"``.

    Returns
    -------
    t : ndarray, shape (m,), s, strictly increasing
    values : ndarray, shape (m, n)
    """
    p = Path(path)
    text = read_input_text(p, field, MAX_CSV_BYTES)
    first, _, body = text.partition("\n")
    header = [h.strip() for h in first.strip().split(",")]
    expected = ["t"] + [f"{prefix}_{j}" for j in range(1, n + 1)]
    if header != expected:
        got = ",".join(header)
        got = got if len(got) <= 80 else f"{got[:80]}... ({len(first)} characters)"
        raise InputError(f"{field}: {str(p)!r} must have the header {','.join(expected)}, got {got}")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as exc:
        reason = " ".join(str(exc).split())
        raise InputError(f"{field}: {str(p)!r} is not a numeric CSV ({reason[:120]})") from None
    if data.shape[0] < 2 or data.shape[1] != n + 1:
        raise InputError(f"{field}: {str(p)!r} needs at least 2 rows of {n + 1} columns, got shape {data.shape}")
    t = data[:, 0]
    if not np.all(np.isfinite(data)):
        raise InputError(f"{field}: {str(p)!r} contains non-finite values")
    if np.any(np.diff(t) <= 0):
        raise InputError(f"{field}: {str(p)!r}: column t must be strictly increasing")
    return t, data[:, 1:]


class CsvReference:
    """A reference read from a CSV file ``t, q_1..q_n``, interpolated by a cubic spline.

    The spline (SciPy ``CubicSpline``, not-a-knot ends) gives continuous ``q``,
    ``v`` and ``a``. Outside the file's time range the end values are held
    (``v = a = 0``).

    Parameters
    ----------
    path : str or Path
    n : int
        Number of joints.
    """

    def __init__(self, path: str | Path, n: int, field: str = "reference.file") -> None:
        from scipy.interpolate import CubicSpline

        t, q = read_time_table(path, n, field, "q")
        self.path = str(path)
        self._t0, self._t1 = float(t[0]), float(t[-1])
        with np.errstate(all="ignore"):
            try:
                self._spline = CubicSpline(t, q, axis=0)
                finite = bool(np.all(np.isfinite(self._spline.c)))
            except ValueError:  # SciPy refuses slopes that overflow
                finite = False
        if not finite:
            raise InputError(f"{field}: {str(path)!r}: its values (largest |q| {np.abs(q).max():.3g} rad) change too "
                             f"fast over its time steps (shortest {np.diff(t).min():.3g} s): the spline's velocity or "
                             f"acceleration overflows")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at time ``t`` (s): ``(q, v, a)``, each shape (n,)."""
        if t < self._t0 or t > self._t1:
            q = self._spline(min(max(t, self._t0), self._t1))
            return q, np.zeros_like(q), np.zeros_like(q)
        return self._spline(t), self._d1(t), self._d2(t)

    def evaluate_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` at every time of ``times`` (shape (m,), s), bit for bit.

        Returns
        -------
        q, v, a : ndarray, shape (m, n) each (rad, rad/s, rad/s²)
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        outside = (times < self._t0) | (times > self._t1)
        q = np.asarray(self._spline(np.clip(times, self._t0, self._t1)))
        v = np.asarray(self._d1(times))
        a = np.asarray(self._d2(times))
        v[outside] = 0.0
        a[outside] = 0.0
        return q, v, a
