"""Joint position sensing: delay, encoder quantization, additive noise.

The controller at sample ``k`` sees

    y(k) = quantize(x(k - delay_samples)) + noise(k)

where ``x`` is the measured coordinate (link angle, or motor angle on the link
side), ``quantize`` rounds to the nearest encoder step ``2π / encoder_counts``
(a mid-tread quantizer, so a perfect encoder has no bias) and ``noise`` is
Gaussian with standard deviation ``noise_std``. Before ``t = 0`` the arm is taken
to have rested at its initial angle, so the first ``delay_samples`` readings are
of ``x(0)``. The noise comes from ``numpy.random.default_rng(seed)``, restarted
at every :meth:`Sensor.reset`: the same seed gives the same noise sequence to
every controller of a scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .._subset import numba_subset

Measure = Literal["link", "motor"]


@numba_subset
def read_sensor(buf, kbuf, x, q_step, noise_std, noise, y):
    """One reading of the measurement equation (module doc) into ``y`` (shape (n,), rad); returns the
    new count of stored samples.

    ``buf`` (delay_samples + 1, n): the delay line (state); ``kbuf``: samples stored so far;
    ``x`` (n,): the true angle now; ``q_step``: the encoder step (rad, 0: none); ``noise`` (n,):
    standard normal draws for this sample (read only when ``noise_std > 0``).
    """
    n = y.shape[0]
    slots = buf.shape[0]
    if slots > 1:
        slot = kbuf % slots
        for j in range(n):
            buf[slot, j] = x[j]
        kbuf += 1
        slot = kbuf % slots
        for j in range(n):
            y[j] = buf[slot, j]
    else:
        for j in range(n):
            y[j] = x[j]
    if q_step > 0.0:
        for j in range(n):
            y[j] = q_step * np.rint(y[j] / q_step)
    if noise_std > 0.0:
        for j in range(n):
            y[j] = y[j] + noise_std * noise[j]
    return kbuf


@dataclass(frozen=True)
class SensorSpec:
    """Sensor parameters.

    Attributes
    ----------
    encoder_counts : int or None
        Counts per revolution (``None``: no quantization).
    noise_std : float, rad
    delay_samples : int
    seed : int
    measure : {"link", "motor"}
        The joint encoder (link angle, default) or the motor encoder (motor angle, link side).
    """

    encoder_counts: int | None = None
    noise_std: float = 0.0
    delay_samples: int = 0
    seed: int = 0
    measure: Measure = "link"

    def for_plant(self, any_flexible: bool) -> "SensorSpec":
        """The spec as simulated: on a plant without flexible joints the motor angle is the
        link angle, so ``measure = "motor"`` reads the link (the scenario loader rejects that
        combination as a likely mistake; the Python API accepts it)."""
        if self.measure == "motor" and not any_flexible:
            return SensorSpec(self.encoder_counts, self.noise_std, self.delay_samples, self.seed, "link")
        return self

    @property
    def ideal(self) -> bool:
        """True when the sensor returns the exact angle."""
        return self.encoder_counts is None and self.noise_std == 0.0 and self.delay_samples == 0


class Sensor:
    """Stateful sensor: call :meth:`reset` with the initial angle, then :meth:`read` once per sample."""

    def __init__(self, spec: SensorSpec, n: int) -> None:
        self.spec = spec
        self.n = n
        self.q_step = 0.0 if spec.encoder_counts is None else 2.0 * np.pi / spec.encoder_counts
        self._buffer = np.zeros((spec.delay_samples + 1, n))
        self._k = 0
        self._rng = np.random.default_rng(spec.seed)
        self._none = np.zeros(n)

    def reset(self, x0: np.ndarray) -> None:
        """Start at rest at angle ``x0`` (shape (n,), rad); restart the noise sequence."""
        self._buffer[:] = x0
        self._k = 0
        self._rng = np.random.default_rng(self.spec.seed)

    def read(self, x: np.ndarray) -> np.ndarray:
        """Store the true angle of this sample and return the measurement, shape (n,), rad."""
        noise = self._rng.standard_normal(self.n) if self.spec.noise_std > 0 else self._none
        y = np.empty(self.n)
        self._k = read_sensor(self._buffer, self._k, np.asarray(x, dtype=float), self.q_step,
                              float(self.spec.noise_std), noise, y)
        return y
