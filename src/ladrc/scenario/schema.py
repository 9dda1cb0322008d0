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

from pydantic import Field, PlainSerializer, PlainValidator, model_validator

from .._fields import Vec, _keyword_or_vec, _number, _Strict, _values, _vec
from ..controllers.registry import controller_types
from ..limits import MAX_DELAY_SAMPLES, MAX_RAMP_TIME, MAX_SAMPLES  # noqa: F401
from ..simulation.plant import MAX_SUBSTEPS  # the cap of "auto" too
from ..simulation.sensors import BLENDED, Measure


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

#: Like ``Vec``, and ``inf`` is allowed (e.g. "rigid", "no limit").
VecInf = Annotated[object, PlainValidator(lambda x: _vec(x, True)), PlainSerializer(lambda v: v)]
Limit = Annotated[object, PlainValidator(_keyword_or_vec("urdf", True)), PlainSerializer(lambda v: v)]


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


def _three(x: object) -> list[float]:
    if not isinstance(x, (list, tuple)) or len(x) != 3:
        raise ValueError(f"expected three numbers [x, y, z], got {short_repr(x)}")
    return [_number(e) for e in x]


def _inertia6(x: object) -> list[float]:
    """``[ixx, ixy, ixz, iyy, iyz, izz]`` (kg·m², URDF order): symmetric positive semi-definite, with
    principal moments satisfying the triangle inequality."""
    if not isinstance(x, (list, tuple)) or len(x) != 6:
        raise ValueError(f"expected six numbers [ixx, ixy, ixz, iyy, iyz, izz] (kg·m²), got {short_repr(x)}")
    v = [_number(e) for e in x]
    import numpy as np

    moments = np.linalg.eigvalsh(np.array([[v[0], v[1], v[2]], [v[1], v[3], v[4]], [v[2], v[4], v[5]]]))
    scale = max(float(np.abs(moments).max()), 1e-300)
    if moments[0] < -1e-9 * scale or moments[0] + moments[1] < moments[2] * (1 - 1e-9):
        raise ValueError(f"{v} is not a physical inertia (principal moments "
                         f"{', '.join(f'{m:.4g}' for m in moments)}: each >= 0 and I1 + I2 >= I3)")
    return v


Point3 = Annotated[object, PlainValidator(_three), PlainSerializer(lambda v: v)]
Inertia6 = Annotated[object, PlainValidator(_inertia6), PlainSerializer(lambda v: v)]


class PayloadSpec(_Strict):
    """``[robot.payload]``: a rigid body carried by the arm (docs/scenarios.md).

    ``frame``: a URDF link or frame (default: the flange, :func:`ladrc.robot.model.flange_frame`);
    ``com``: its centre of mass in that frame (m); ``inertia``: about the centre of mass, the frame's
    axes (kg·m², ``[ixx, ixy, ixz, iyy, iyz, izz]``; default 0, a point mass). ``mass`` (kg) may be
    given here or as ``robot.payload_mass``, not both.
    """

    mass: float | None = Field(None, ge=0)
    frame: str | None = Field(None, min_length=1)
    com: Point3 = (0.0, 0.0, 0.0)
    inertia: Inertia6 | None = None


def _locked_values(x: object) -> dict[str, float]:
    if not isinstance(x, dict):
        raise ValueError(f"expected a table {{joint = value, ...}}, got {short_repr(x)}")
    out = {}
    for k, v in x.items():
        try:
            out[str(k)] = _number(v)
        except ValueError as exc:
            raise ValueError(f"{k}: {exc}") from None
    return out


Locked = Annotated[object, PlainValidator(_locked_values), PlainSerializer(lambda v: v)]


class RobotSpec(_Strict):
    """``[robot]``: a built-in ``model`` or a ``urdf`` file (relative to the scenario file)."""

    model: str | None = None
    urdf: str | None = None
    viscous_friction: Vec | None = None  # N·m·s/rad; default: URDF damping (Table 1 for the paper arm)
    payload_mass: float | None = Field(None, ge=0)  # kg, the payload's mass (where: [robot.payload])
    payload: PayloadSpec | None = None
    controlled: list[str] | None = None  # the controlled joints (default: all but the gripper's)
    locked: Locked | None = None  # {joint = value (rad or m)}: joints fixed at a value
    joints: JointsSpec = JointsSpec()

    @model_validator(mode="after")
    def _one_source(self) -> "RobotSpec":
        if self.model is not None and self.urdf is not None:
            raise ValueError("give either model or urdf, not both")
        if self.payload_mass is not None and self.payload is not None and self.payload.mass is not None:
            raise ValueError("payload_mass: give the payload's mass once, as payload_mass or as [robot.payload] "
                             "mass")
        return self

    @property
    def payload_kg(self) -> float:
        """The payload's mass (kg): ``payload_mass`` or ``[robot.payload] mass``, else 0."""
        if self.payload_mass is not None:
            return self.payload_mass
        return self.payload.mass if self.payload is not None and self.payload.mass is not None else 0.0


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


#: ``[controllers.NAME]``: the table of one of the registered controller types (each declares its own,
#: :mod:`ladrc.controllers.registry`), told apart by ``type``.
ControllerSpec = Annotated[Union[tuple(t.spec for t in controller_types())], Field(discriminator="type")]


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


def _interval(x: object, integer: bool = False) -> list:
    """``[lo, hi]`` with ``lo <= hi``, finite (integers where ``integer``)."""
    if not isinstance(x, (list, tuple)) or len(x) != 2:
        raise ValueError(f"expected [lo, hi], got {short_repr(x)}")
    if integer:
        if any(isinstance(e, bool) or not isinstance(e, int) for e in x):
            raise ValueError(f"expected two integers [lo, hi], got {short_repr(x)}")
        lo, hi = int(x[0]), int(x[1])
    else:
        lo, hi = _number(x[0]), _number(x[1])
    if not lo <= hi:
        raise ValueError(f"lo ({lo:g}) must not exceed hi ({hi:g}), got {short_repr(x)}")
    return [lo, hi]


def _bounded(kind: str, low: float, high: float | None = None, low_open: bool = False):
    """An interval validator whose ends lie in ``[low, high]`` (``(low, high]`` with ``low_open``)."""

    def check(x: object) -> list:
        lo, hi = _interval(x, integer=kind == "int")
        if (lo <= low if low_open else lo < low) or (high is not None and hi > high):
            rng = f"{'(' if low_open else '['}{low:g}, {'inf' if high is None else f'{high:g}'}]"
            raise ValueError(f"[{lo:g}, {hi:g}] must lie in {rng}")
        return [lo, hi]

    return check


#: The ends of the ``[uncertainty]`` intervals: the bounds they must lie in.
UNCERTAINTY_MAX_DELAY = 1000  # samples, as sensors.delay_samples
UNCERTAINTY_MAX_SCALE = 100.0  # mass_scale and friction_scale
PayloadRange = Annotated[object, PlainValidator(_bounded("float", 0.0)), PlainSerializer(lambda v: v)]
ScaleRange = Annotated[object, PlainValidator(_bounded("float", 0.0, UNCERTAINTY_MAX_SCALE, low_open=True)),
                       PlainSerializer(lambda v: v)]
FrictionRange = Annotated[object, PlainValidator(_bounded("float", 0.0, UNCERTAINTY_MAX_SCALE)),
                          PlainSerializer(lambda v: v)]
DelayRange = Annotated[object, PlainValidator(_bounded("int", 0, UNCERTAINTY_MAX_DELAY)),
                       PlainSerializer(lambda v: v)]


class UncertaintySpec(_Strict):
    """``[uncertainty]`` (optional): the set of plants a controller must hold on (docs/scenarios.md).

    Every key is optional; an absent interval is the nominal value. ``payload_mass``: kg, at the
    payload's frame (``[robot.payload]``, default the flange), replacing the scenario's payload mass;
    ``mass_scale``: the plant's link masses and inertias against the controller's model (which stays
    nominal); ``delay_samples``: the sensor's delay (integers); ``friction_scale``: every friction
    coefficient (viscous, Coulomb, Stribeck) times the factor; ``encoder_bits``: every member measures
    with a ``2**encoder_bits``-count encoder (replacing ``[sensors] encoder_counts``).
    """

    payload_mass: PayloadRange | None = None
    mass_scale: ScaleRange | None = None
    delay_samples: DelayRange | None = None
    friction_scale: FrictionRange | None = None
    encoder_bits: int | None = Field(None, ge=1, le=52)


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
    uncertainty: UncertaintySpec | None = None

    @model_validator(mode="after")
    def _sampling(self) -> "Scenario":
        check_name(self.name, "name")
        for cname, spec in self.controllers.items():
            check_name(cname, "controllers")
            spec.check(f"controllers.{cname}")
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
