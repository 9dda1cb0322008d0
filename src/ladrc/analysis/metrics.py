"""Tracking metrics per controller and joint.

With ``e = q_ref - q`` sampled at the controller samples:

* ``rms_error``: ``sqrt(mean(e²))`` (rad)
* ``max_error``: ``max |e|`` (rad)
* ``iae``: ``∫|e| dt`` by the trapezoidal rule (rad·s)
* ``steady_state_error``: mean ``|e|`` over the last 10 % of the run (rad)
* ``settling_time`` (step references only): the earliest time after which
  ``|q - q_ref| <= 2 %`` of ``|q_ref - q(0)|`` holds to the end (s); ``None``
  (not settled) if it never does, if the band is entered only within the last
  10 % of the run (the window ``steady_state_error`` averages over: a response
  must stay in the band through all of it to count as settled), or if the step
  is zero
* ``overshoot_pct`` (step references only):
  ``100·max(0, max_t (q - q_ref)·sign(q_ref - q(0))) / |q_ref - q(0)|``

  In both, ``q_ref`` is the step's final target (the last sample of ``q_ref``),
  so a step smoothed by ``ramp_time`` is judged against where it ends, as a
  step-response test on hardware would be.
* ``max_torque``, ``rms_torque``: of the applied torque (N·m)
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..simulation import SimulationResult

#: Metric names, in the order of ``metrics.json`` and the report tables.
METRIC_NAMES = ("rms_error", "max_error", "iae", "steady_state_error", "settling_time", "overshoot_pct",
                "max_torque", "rms_torque")

SETTLING_BAND = 0.02


@dataclass(frozen=True)
class Metrics:
    """Metrics of one run, one entry per joint (``nan`` where undefined).

    Every attribute is an ndarray of shape (n,); see the module docstring for
    definitions and units.
    """

    rms_error: np.ndarray
    max_error: np.ndarray
    iae: np.ndarray
    steady_state_error: np.ndarray
    settling_time: np.ndarray
    overshoot_pct: np.ndarray
    max_torque: np.ndarray
    rms_torque: np.ndarray

    def to_dict(self) -> dict[str, list[float | None]]:
        """``{metric: [value per joint]}`` with ``None`` where undefined (JSON ``null``)."""
        return {f.name: [None if not np.isfinite(x) else float(x) for x in getattr(self, f.name)]
                for f in fields(self)}


def settling_time(t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, band: float = SETTLING_BAND) -> float:
    """Settling time of one joint's step response (see module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,), s
    q, q_ref : ndarray, shape (N,), rad

    Returns
    -------
    float, s (``nan``: not settled; the step is zero, or the response is outside the band at one of the
    last :func:`steady_state_rows` samples, the last 10 % of the run)
    """
    target = q_ref[-1]
    step = abs(target - q[0])
    if step == 0.0:
        return float("nan")
    outside = np.abs(q - target) > band * step
    if not outside.any():
        return float(t[0])
    last = int(np.flatnonzero(outside)[-1])
    if last >= t.size - steady_state_rows(t.size):  # the band entered in the last 10 % of the run: not settled
        return float("nan")
    return float(t[last + 1])


def overshoot_pct(q: np.ndarray, q_ref: np.ndarray) -> float:
    """Percent overshoot of one joint's step response (``nan`` for a zero step).

    Parameters
    ----------
    q, q_ref : ndarray, shape (N,), rad
    """
    target = q_ref[-1]
    delta = target - q[0]
    if delta == 0.0:
        return float("nan")
    return float(100.0 * max(0.0, float(np.max((q - target) * np.sign(delta)))) / abs(delta))


def steady_state_rows(rows: int) -> int:
    """How many of a run's last ``rows`` samples ``steady_state_error`` averages over: 10 %, at least 1."""
    return max(1, int(np.ceil(0.1 * rows)))


def _rms(x: np.ndarray) -> np.ndarray:
    """``sqrt(mean(x²))`` over the samples (axis 0)."""
    return np.sqrt(np.mean(x**2, axis=0))


def rms_error(result: SimulationResult) -> np.ndarray:
    """``rms_error`` of :func:`compute_metrics` alone (rad, shape (n,)), without the other metrics."""
    return _rms(result.q_ref - result.q)


def compute_metrics(result: SimulationResult) -> Metrics:
    """Metrics of a (complete or partial) simulation result.

    Settling time and overshoot are defined for step references only
    (``result.reference_kind == "step"``); elsewhere they are ``nan``.
    """
    t, q, q_ref, tau = result.t, result.q, result.q_ref, result.tau
    e = q_ref - q
    ae = np.abs(e)
    N, n = e.shape
    tail = steady_state_rows(N)
    iae = np.trapezoid(ae, t, axis=0) if N > 1 else np.zeros(n)
    if result.reference_kind == "step":
        st = np.array([settling_time(t, q[:, j], q_ref[:, j]) for j in range(n)])
        ov = np.array([overshoot_pct(q[:, j], q_ref[:, j]) for j in range(n)])
    else:
        st = np.full(n, np.nan)
        ov = np.full(n, np.nan)
    return Metrics(rms_error=_rms(e), max_error=ae.max(axis=0), iae=iae,
                   steady_state_error=ae[-tail:].mean(axis=0), settling_time=st, overshoot_pct=ov,
                   max_torque=np.abs(tau).max(axis=0), rms_torque=_rms(tau))
