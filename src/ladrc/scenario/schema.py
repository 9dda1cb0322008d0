"""The scenario schema: what a scenario TOML file may contain.

Pydantic models with ``extra="forbid"`` (unknown keys are errors) and strict
types (no string-to-number coercion). Per-joint quantities are typed
``Vec`` (a number, applied to every joint, or a list); their lengths are
checked against the robot when the scenario is built (:mod:`.build`), because
the number of joints is only known once the robot is loaded.
"""

from __future__ import annotations

import math
import re
from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, PlainValidator, model_validator

from ..limits import MAX_DELAY_SAMPLES, MAX_RAMP_TIME, MAX_SAMPLES  # noqa: F401
from ..simulation.plant import MAX_SUBSTEPS  # the cap of "auto" too
from ..simulation.sensors import BLENDED, Measure


def _number(x: object, allow_inf: bool = False) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"expected a number or a list of numbers, got {x!r}")
    if not (math.isfinite(x) or (allow_inf and x == math.inf)):
        raise ValueError(f"expected a finite number{' or inf' if allow_inf else ''}, got {x!r}")
    return float(x)


def _vec(x: object, allow_inf: bool = False) -> float | list[float]:
    if isinstance(x, (list, tuple)):
        if not x:
            raise ValueError("expected a number or a non-empty list of numbers, got []")
        return [_number(e, allow_inf) for e in x]
    return _number(x, allow_inf)


def _keyword_or_vec(keyword: str, allow_inf: bool):
    """A validator accepting the string ``keyword`` or a per-joint vector."""

    def check(x: object) -> str | float | list[float]:
        if x == keyword:
            return keyword
        if isinstance(x, str):
            raise ValueError(f"expected \"{keyword}\" or a list of numbers, got {x!r}")
        return _vec(x, allow_inf)

    return check


#: Scenario and controller names become file and folder names: letters, digits, ``_``, ``-`` and
#: ``.``, starting with a letter, digit or ``_`` (so never ``.``, ``..`` or an option), at most 64.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
NAME_RULE = "1 to 64 letters, digits, '_', '-' or '.', starting with a letter, digit or '_'"
#: ``duration`` must be a whole number of samples to this relative tolerance.
SAMPLE_TOLERANCE = 1e-9


def short_repr(value: object, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters (with the full length said) for error messages."""
    r = repr(value)
    return r if len(r) <= limit else f"{r[:limit]}... ({len(r)} characters)"


def check_name(value: object, field: str) -> str:
    """``value`` if it is a valid scenario/controller name (:data:`NAME_PATTERN`), else ``ValueError``."""
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise ValueError(f"{field}: name {short_repr(value)} must be {NAME_RULE}")
    return value


def _valid_durations(duration: float, sample_time: float) -> tuple[float, float]:
    """The two whole-sample durations nearest ``duration`` (s): below (at least one sample) and above."""
    k = math.floor(duration / sample_time)
    lo = max(k, 1) * sample_time
    hi = (k + 1) * sample_time
    return lo, hi

#: A per-joint quantity: one number (every joint) or a list with one value per joint.
Vec = Annotated[object, PlainValidator(_vec), PlainSerializer(lambda v: v)]
def _b0_value(x: object) -> str | float | list[float]:
    """``b0``: ``"model"``, ``"scheduled"`` (recomputed every sample) or a per-joint vector."""
    return "scheduled" if x == "scheduled" else _keyword_or_vec("model", False)(x)


B0 = Annotated[object, PlainValidator(_b0_value), PlainSerializer(lambda v: v)]
#: Like ``Vec``, and ``inf`` is allowed (e.g. "rigid", "no limit").
VecInf = Annotated[object, PlainValidator(lambda x: _vec(x, True)), PlainSerializer(lambda v: v)]
Limit = Annotated[object, PlainValidator(_keyword_or_vec("urdf", True)), PlainSerializer(lambda v: v)]


def _values(v: object) -> list[float]:
    return [] if v is None or isinstance(v, str) else (list(v) if isinstance(v, list) else [v])


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class JointsSpec(_Strict):
    """``[robot.joints]``: drive, transmission, friction and limits per joint (scalar = every joint).

    Link-side units throughout. A rigid geared joint adds its reflected rotor
    inertia ``gear_ratio² · motor_inertia`` (kg·m²) to the joint's diagonal of
    ``D(q)``; a joint with a (finite) ``stiffness`` is flexible (see
    :mod:`ladrc.simulation.plant`).
    """

    gear_ratio: Vec = 1.0
    motor_inertia: Vec = 0.0  # kg·m², motor side
    stiffness: VecInf | None = None  # N·m/rad; absent or inf = rigid
    damping: Vec = 0.0  # N·m·s/rad, transmission
    coulomb_friction: Vec = 0.0  # N·m
    stribeck_friction: Vec = 0.0  # N·m, extra static friction at rest
    stribeck_velocity: Vec = 0.05  # rad/s
    friction_side: Literal["link", "motor"] = "motor"
    friction_smoothing: float = Field(1e-2, gt=0)  # rad/s, ε of the smooth sign
    torque_limit: Limit | None = None  # N·m, or "urdf"
    torque_rate_limit: VecInf | None = None  # N·m/s

    @model_validator(mode="after")
    def _finite_rotor_inertia(self) -> "JointsSpec":
        for g in _values(self.gear_ratio):
            for m in _values(self.motor_inertia):
                if not math.isfinite(g * g * m):
                    raise ValueError(f"gear_ratio {g:g} makes the rotor inertia gear_ratio² · motor_inertia = "
                                     f"{g:g}² · {m:g} kg·m² overflow")
        return self


class SensorsSpec(_Strict):
    """``[sensors]``: what the controller measures, and how well."""

    encoder_counts: int | None = Field(None, gt=0)  # counts per revolution
    noise_std: float = Field(0.0, ge=0)  # rad
    delay_samples: int = Field(0, ge=0, le=MAX_DELAY_SAMPLES)
    seed: int = Field(0, ge=0)  # numpy.random.default_rng needs a non-negative seed
    # "link", "motor", or the motor encoder blended with the link encoder / the joint torque sensor
    # through a low-pass of bandwidth wf (ladrc.simulation.sensors)
    measure: Measure = "link"
    wf: float | None = Field(None, gt=0)  # rad/s, the blended modes' low-pass
    torque_resolution: float | None = Field(None, gt=0)  # N·m, the torque sensor's step
    torque_noise_std: float = Field(0.0, ge=0)  # N·m

    @model_validator(mode="after")
    def _blend_keys(self) -> "SensorsSpec":
        blended = self.measure in BLENDED
        if blended and self.wf is None:
            raise ValueError(f"wf: measure = {self.measure!r} needs the low-pass bandwidth wf (rad/s)")
        if not blended and self.wf is not None:
            raise ValueError(f"wf: only the blended measures ('motor+link', 'motor+torque') use it, "
                             f"measure is {self.measure!r}")
        torque = self.measure == "motor+torque"
        if not torque and (self.torque_resolution is not None or self.torque_noise_std != 0.0):
            raise ValueError(f"torque_resolution, torque_noise_std: only measure = 'motor+torque' reads the "
                             f"torque sensor, measure is {self.measure!r}")
        return self


class RobotSpec(_Strict):
    """``[robot]``: a built-in ``model`` or a ``urdf`` file (relative to the scenario file)."""

    model: str | None = None
    urdf: str | None = None
    viscous_friction: Vec | None = None  # N·m·s/rad; default: URDF damping (Table 1 for the paper arm)
    payload_mass: float = Field(0.0, ge=0)  # kg, a point mass at the tool point
    joints: JointsSpec = JointsSpec()

    @model_validator(mode="after")
    def _one_source(self) -> "RobotSpec":
        if self.model is not None and self.urdf is not None:
            raise ValueError("give either model or urdf, not both")
        return self


class InitialSpec(_Strict):
    """``[initial]``: initial joint angles (rad) and velocities (rad/s)."""

    q: Vec = 0.0
    v: Vec = 0.0


class StepReferenceSpec(_Strict):
    kind: Literal["step"]
    value: Vec
    ramp_time: float = Field(0.0, ge=0)  # s; > 0 smooths the step into a minimum-jerk move


class SineReferenceSpec(_Strict):
    kind: Literal["sine"]
    offset: Vec = 0.0
    amplitude: Vec = 0.0
    omega: Vec
    phase: Vec = 0.0


class CsvReferenceSpec(_Strict):
    kind: Literal["csv"]
    file: str


ReferenceSpec = Annotated[Union[StepReferenceSpec, SineReferenceSpec, CsvReferenceSpec],
                          Field(discriminator="kind")]


class NoDisturbanceSpec(_Strict):
    kind: Literal["none"] = "none"


class ConstantDisturbanceSpec(_Strict):
    kind: Literal["constant"]
    value: Vec


class StepDisturbanceSpec(_Strict):
    kind: Literal["step"]
    value: Vec
    time: Vec = 0.0


class SineDisturbanceSpec(_Strict):
    kind: Literal["sine"]
    offset: Vec = 0.0
    amplitude: Vec
    omega: Vec
    phase: Vec = 0.0


class CsvDisturbanceSpec(_Strict):
    kind: Literal["csv"]
    file: str


DisturbanceSpec = Annotated[Union[NoDisturbanceSpec, ConstantDisturbanceSpec, StepDisturbanceSpec,
                                  SineDisturbanceSpec, CsvDisturbanceSpec], Field(discriminator="kind")]


class LadrcSpec(_Strict):
    """``[controllers.NAME]`` with ``type = "ladrc"``."""

    type: Literal["ladrc"]
    wc: Vec
    wo: Vec | None = None
    wo_ratio: Vec | None = None
    xi: Vec = 1.0
    b0: B0 = "model"
    feedforward: bool = False
    anti_windup: bool = True
    pd_gains: Literal["paper", "exact"] = "paper"
    model: Literal["none", "gravity", "inverse-dynamics"] = "none"  # what the controller knows (docs/controllers.md)
    model_mass_scale: float = Field(1.0, gt=0, allow_inf_nan=False)  # links' mass and inertia in that model

    @model_validator(mode="after")
    def _one_wo(self) -> "LadrcSpec":
        if self.wo is not None and self.wo_ratio is not None:
            raise ValueError("give either wo or wo_ratio, not both")
        return self


def _check_gains_finite(spec: LadrcSpec, where: str) -> None:
    """``wc``, ``wo`` (or ``wo_ratio · wc``) and ``xi`` small enough that ``kp = wc²``,
    ``kd = 2 ξ wc`` and ``wo²`` are finite numbers."""
    wc = _values(spec.wc)
    xi = _values(spec.xi)
    wo = _values(spec.wo) if spec.wo is not None else [r * w for r in _values(spec.wo_ratio or 5.0) for w in wc]
    for key, vals in (("wc", wc), ("wo" if spec.wo is not None else "wo_ratio", wo)):
        for x in vals:
            if not (math.isfinite(x * x) and all(math.isfinite(2.0 * k * x) for k in xi)):
                what = "wo = wo_ratio·wc = " if key == "wo_ratio" else ""
                raise ValueError(f"{where}.{key}: {what}{x:g} rad/s is too large: the gains (wc², 2·xi·wc, wo²) "
                                 f"overflow")


class PidSpec(_Strict):
    """``[controllers.NAME]`` with ``type = "pid"``."""

    type: Literal["pid"]
    kp: Vec
    ki: Vec = 0.0
    kd: Vec = 0.0
    derivative: Literal["error", "measurement"] = "error"
    integral_limit: Vec | None = None


ControllerSpec = Annotated[Union[LadrcSpec, PidSpec], Field(discriminator="type")]


def _substeps(x: object) -> int | str:
    if x == "auto":
        return "auto"
    if isinstance(x, bool) or not isinstance(x, int) or not 1 <= x <= MAX_SUBSTEPS:
        raise ValueError(f"expected \"auto\" or an integer from 1 to {MAX_SUBSTEPS}, got {short_repr(x)}")
    return x


#: RK4 steps per sample: an integer from 1 to 1000, or ``"auto"``.
Substeps = Annotated[object, PlainValidator(_substeps), PlainSerializer(lambda v: v)]


class SimulationSpec(_Strict):
    """``[simulation]`` (optional): integrator and divergence settings."""

    substeps: Substeps = "auto"
    max_speed: float = Field(100.0, gt=0)  # rad/s


class Scenario(_Strict):
    """A whole scenario file."""

    name: str = Field(min_length=1)
    description: str = ""
    duration: float = Field(gt=0)
    sample_time: float = Field(gt=0)
    robot: RobotSpec = RobotSpec()
    initial: InitialSpec = InitialSpec()
    reference: ReferenceSpec
    disturbance: DisturbanceSpec = NoDisturbanceSpec()
    controllers: dict[str, ControllerSpec] = Field(min_length=1)
    sensors: SensorsSpec = SensorsSpec()
    simulation: SimulationSpec = SimulationSpec()

    @model_validator(mode="after")
    def _sampling(self) -> "Scenario":
        check_name(self.name, "name")
        for cname, spec in self.controllers.items():
            check_name(cname, "controllers")
            if isinstance(spec, LadrcSpec):
                _check_gains_finite(spec, f"controllers.{cname}")
        if self.sample_time > self.duration:
            raise ValueError(f"sample_time {self.sample_time} is longer than duration {self.duration}")
        samples = self.duration / self.sample_time
        if not samples <= MAX_SAMPLES:
            raise ValueError(f"duration: {self.duration:g} s at sample_time {self.sample_time:g} s is "
                             f"{samples:.3g} samples, more than the limit {MAX_SAMPLES:.0e}")
        if abs(samples - round(samples)) > SAMPLE_TOLERANCE * samples:
            lo, hi = _valid_durations(self.duration, self.sample_time)
            raise ValueError(f"duration: {self.duration:g} s is not a whole number of samples of "
                             f"{self.sample_time:g} s ({samples:.6g}); the nearest valid durations are "
                             f"{lo:.12g} s and {hi:.12g} s")
        if self.sensors.delay_samples >= round(samples):
            raise ValueError(f"sensors.delay_samples: {self.sensors.delay_samples} samples of delay is not shorter "
                             f"than the run ({round(samples)} samples): the controller would never see a measurement")
        ramp = getattr(self.reference, "ramp_time", 0.0)
        if ramp != 0.0 and not self.sample_time <= ramp <= MAX_RAMP_TIME:
            raise ValueError(f"reference.ramp_time: {ramp:g} s must be 0 (a step) or from one sample_time "
                             f"({self.sample_time:g} s) to {MAX_RAMP_TIME:g} s")
        return self
