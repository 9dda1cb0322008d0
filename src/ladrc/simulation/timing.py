"""The resolved run: one record of a run's timing, :class:`Timing`, read by every engine, the analysis
and the export.

A run samples its controller every ``h`` seconds (the controller's ``sample_time``: it owns it) at
``t = k·h`` for ``k = 0 .. steps`` (``steps = round(duration / h)``), integrates the plant with
``substeps`` RK4 steps of ``h / substeps`` between samples, logs every ``decimate``-th sample, and
feeds the controller readings ``delay_samples`` samples old. :meth:`Timing.resolve` is the one
place these are worked out: the sample time reconciled with the controller's, ``substeps = "auto"``
evaluated (:func:`~.plant.auto_substeps`, at the run's initial state and duration), the delay taken
from the sensor. The record itself checks its fields when it is made (a one-line
:class:`~ladrc.errors.InputError` naming the scenario field and the value), so a record cannot hold a
bad value. A scenario's record is :attr:`ladrc.scenario.Setup.timing` (made once per setup); the Python
API's :func:`ladrc.engines.simulate` makes one per call and hands it to the engine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from ..errors import InputError
from .plant import Plant
from .sensors import SensorSpec

Substeps = int | Literal["auto"]


def _count(value: object, field: str, low: int, what: str) -> int:
    """``value`` as an int ``>= low`` (bools refused), else an :class:`InputError` naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise InputError(f"{field}: expected {what}, got {value!r}")
    return int(value)


def _sample_time(value: object) -> float:
    try:
        h = float(value)
    except (TypeError, ValueError):
        raise InputError(f"sample_time: must be > 0, got {value!r}") from None
    if not (math.isfinite(h) and h > 0):
        raise InputError(f"sample_time: must be > 0, got {h!r}")
    return h


def _seconds(value: object, field: str) -> float:
    """``value`` as a float (s), else an :class:`InputError` naming ``field`` (what a comparison needs)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{field}: expected a number of seconds, got {value!r}") from None


def _duration(value: object) -> float:
    """``value`` as a finite duration ``>= 0`` (s), else an :class:`InputError` naming ``duration``."""
    d = _seconds(value, "duration")
    if not (math.isfinite(d) and d >= 0):
        raise InputError(f"duration: must be >= 0 (s), got {value!r}")
    return d


def _decimate(value: object) -> int:
    return _count(value, "decimate", 1, "a positive integer")


def _substeps(value: object) -> int:
    return _count(value, "simulation.substeps", 1, "a positive integer or 'auto'")


def _own_sample_time(controller: object) -> float | None:
    """The controller's own ``sample_time`` (s), ``None`` without one (any object with ``reset``/``update``
    runs on the reference engine: the :class:`~ladrc.simulation.simulate.Controller` protocol)."""
    return getattr(controller, "sample_time", None)


def controller_sample_time(controller: object, sample_time: float | None = None) -> float:
    """The sample time of a run of ``controller``: its ``sample_time`` (it owns it), s.

    Raises
    ------
    InputError (a ValueError)
        ``sample_time`` was passed and differs from the controller's (both values named), or the
        controller has none and none was passed, or it is not finite and > 0.
    """
    own = _own_sample_time(controller)
    if own is None:
        if sample_time is None:
            raise InputError("sample_time: the controller has no sample_time; pass one")
        return _sample_time(sample_time)
    if sample_time is not None and _seconds(sample_time, "sample_time") != float(own):
        raise InputError(f"sample_time: {sample_time!r} s was passed but the controller was built for "
                         f"{float(own)!r} s (the controller owns the sample time; leave sample_time out)")
    return _sample_time(own)


def logged_rows(steps: int, decimate: int) -> int:
    """Rows a run of ``steps`` intervals logs: samples ``0, N, 2N, ... <= steps`` (``N = decimate``)."""
    return int(steps) // int(decimate) + 1


@dataclass(frozen=True)
class Sampling:
    """What a controller's sampled loop needs of a run's timing, without the integration: its sample
    time and the sensor's delay (the analysis and the C export read this; :attr:`Timing.sampling` is
    a run's). :meth:`resolve` makes it; the fields are checked when it is made.

    Attributes
    ----------
    sample_time : float, s
        ``h``: the controller's sample period.
    delay_samples : int
        The sensor's delay: the controller reads the measurement of ``delay_samples`` samples before.
    """

    sample_time: float
    delay_samples: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_time", _sample_time(self.sample_time))
        object.__setattr__(self, "delay_samples", _count(self.delay_samples, "sensors.delay_samples", 0,
                                                         "an integer >= 0"))

    @classmethod
    def resolve(cls, *, controller: object = None, sample_time: float | None = None,
                sensor: SensorSpec | None = None) -> "Sampling":
        """The sample time (the controller's, :func:`controller_sample_time`, or ``sample_time`` without one)
        and the delay of ``sensor`` (default none), checked (one line naming the field and the value)."""
        h = controller_sample_time(controller, sample_time) if controller is not None else _sample_time(sample_time)
        return cls(h, 0 if sensor is None else sensor.delay_samples)

    def check_controller(self, controller: object, where: str = "controller") -> None:
        """Raise :class:`InputError` unless ``controller`` (if it has a ``sample_time``) runs at this record's ``h``."""
        own = _own_sample_time(controller)
        if own is not None and float(own) != self.sample_time:
            raise InputError(f"{where}.sample_time: {float(own)!r} s, but the run's timing is for "
                             f"{self.sample_time!r} s")


@dataclass(frozen=True)
class Timing:
    """The timing of one run, resolved (:meth:`resolve` makes it; the fields are checked when it is made).

    Attributes
    ----------
    sample_time : float, s
        ``h``: the controller's sample period; samples at ``t = k·h``, ``k = 0 .. steps``.
    steps : int
        Control intervals of the run, ``round(duration / h)`` (``steps + 1`` samples).
    substeps : int
        RK4 steps per control interval (each ``h / substeps`` long).
    decimate : int
        Every ``decimate``-th sample is logged (``t = 0, N·h, 2N·h, ...``; 1: all).
    delay_samples : int
        The sensor's delay: the controller reads the measurement of ``delay_samples`` samples before.
    """

    sample_time: float
    steps: int
    substeps: int
    decimate: int = 1
    delay_samples: int = 0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "sample_time", _sample_time(self.sample_time))
        set_(self, "steps", _count(self.steps, "duration", 0, "a whole number of samples >= 0"))
        set_(self, "substeps", _substeps(self.substeps))
        set_(self, "decimate", _decimate(self.decimate))
        set_(self, "delay_samples", _count(self.delay_samples, "sensors.delay_samples", 0, "an integer >= 0"))

    @classmethod
    def resolve(cls, plant: Plant, q0: np.ndarray, v0: np.ndarray, duration: float, *, controller: object = None,
                sample_time: float | None = None, substeps: Substeps = "auto", decimate: int = 1,
                sensor: SensorSpec | None = None) -> "Timing":
        """The one constructor of a run's timing: everything resolved and checked.

        Parameters
        ----------
        plant : Plant
            What is simulated (``substeps = "auto"`` reads its fastest rate, :func:`~.plant.auto_substeps`).
        q0, v0 : ndarray, shape (n,)
            Initial state (rad, rad/s), where ``"auto"`` looks at the plant.
        duration : float, s
            ``steps = round(duration / h)``.
        controller : optional
            The controller run: its ``sample_time`` is the run's (:func:`controller_sample_time`).
        sample_time : float, s, optional
            Without a controller: the sample time; with one, it must equal the controller's.
        substeps : int or "auto"
        decimate : int
        sensor : SensorSpec, optional
            Its ``delay_samples`` (default: none).

        Raises
        ------
        InputError (a ValueError)
            One line naming the field (``sample_time``, ``duration``, ``simulation.substeps``,
            ``decimate``, ``sensors.delay_samples``) and the value.
        """
        from .plant import auto_substeps

        sampling = Sampling.resolve(controller=controller, sample_time=sample_time, sensor=sensor)
        h = sampling.sample_time
        d = _duration(duration)
        steps = int(round(d / h))
        decimate = _decimate(decimate)  # before the "auto" pilot, which may take a while
        if substeps == "auto":
            substeps = auto_substeps(plant, q0, h, v0, d)
        return cls(h, steps, _substeps(substeps), decimate, sampling.delay_samples)

    # ------------------------------------------------------------------ derived

    @property
    def samples(self) -> int:
        """Controller samples of the run, ``steps + 1`` (``t = 0`` included)."""
        return self.steps + 1

    @property
    def substep(self) -> float:
        """The RK4 step ``h / substeps`` (s)."""
        return self.sample_time / self.substeps

    @property
    def duration(self) -> float:
        """The run's length as sampled, ``steps·h`` (s)."""
        return self.steps * self.sample_time

    def logged_rows(self, steps: int | None = None) -> int:
        """Rows logged by a run of ``steps`` intervals (default the whole run), :func:`logged_rows`."""
        return logged_rows(self.steps if steps is None else steps, self.decimate)

    def sample_times(self) -> np.ndarray:
        """Every sample's time ``k·h``, shape (steps + 1,), s."""
        return np.arange(self.samples) * self.sample_time

    def logged_times(self) -> np.ndarray:
        """The logged samples' times ``0, N·h, 2N·h, ...``, shape (logged_rows(),), s."""
        return np.arange(0, self.samples, self.decimate) * self.sample_time

    def with_decimate(self, decimate: int) -> "Timing":
        """The same run logging every ``decimate``-th sample (checked)."""
        return replace(self, decimate=decimate)

    @property
    def sampling(self) -> Sampling:
        """This run's sample time and delay (:class:`Sampling`)."""
        return Sampling(self.sample_time, self.delay_samples)

    def check_controller(self, controller: object, where: str = "controller") -> None:
        """Raise :class:`InputError` unless ``controller`` (if it has a ``sample_time``) runs at this record's ``h``."""
        self.sampling.check_controller(controller, where)

    def check_run(self, *, controller: object, duration: float, sample_time: float | None = None,
                  substeps: Substeps = "auto", decimate: int | None = None, sensor: SensorSpec | None = None) -> None:
        """Raise :class:`InputError` (one line, the argument and both values) unless the arguments of a
        run given beside this record agree with it (``None``/``"auto"``: not given)."""
        self.check_controller(controller)
        if sample_time is not None and _seconds(sample_time, "sample_time") != self.sample_time:
            raise InputError(f"sample_time: {sample_time!r} s was passed with a timing for {self.sample_time!r} s")
        if duration is not None and int(round(_duration(duration) / self.sample_time)) != self.steps:
            raise InputError(f"duration: {duration!r} s is not the timing's {self.steps} samples of "
                             f"{self.sample_time!r} s")
        if substeps != "auto" and substeps != self.substeps:
            raise InputError(f"simulation.substeps: {substeps!r} was passed with a timing of {self.substeps}")
        if decimate is not None and decimate != self.decimate:
            raise InputError(f"decimate: {decimate!r} was passed with a timing of {self.decimate}")
        if sensor is not None and sensor.delay_samples != self.delay_samples:
            raise InputError(f"sensors.delay_samples: {sensor.delay_samples!r} in the sensor, but the timing has "
                             f"{self.delay_samples}")


def run_timing(timing: Timing | None, plant: Plant, controller: object, q0: np.ndarray, v0: np.ndarray,
               duration: float, *, sample_time: float | None = None, substeps: Substeps = "auto",
               decimate: int | None = None, sensor: SensorSpec | None = None) -> Timing:
    """The timing of an engine's run: ``timing`` itself, checked against the other arguments
    (:meth:`Timing.check_run`), or (``None``) the record :meth:`Timing.resolve` makes of them
    (``q0``, ``v0``: shape (n,), rad, rad/s; ``duration``: s; the rest as :meth:`Timing.resolve`'s)."""
    if timing is not None:
        if not isinstance(timing, Timing):
            raise InputError(f"timing: expected a Timing, got {type(timing).__name__}")
        timing.check_run(controller=controller, duration=duration, sample_time=sample_time, substeps=substeps,
                         decimate=decimate, sensor=sensor)
        return timing
    return Timing.resolve(plant, q0, v0, duration, controller=controller, sample_time=sample_time,
                          substeps=substeps, decimate=1 if decimate is None else decimate, sensor=sensor)


__all__ = ["Timing", "Sampling", "run_timing", "controller_sample_time", "logged_rows"]
