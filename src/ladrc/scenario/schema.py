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


_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")

#: A per-joint quantity: one number (every joint) or a list with one value per joint.
Vec = Annotated[object, PlainValidator(_vec), PlainSerializer(lambda v: v)]
def _b0_value(x: object) -> str | float | list[float]:
    """``b0``: ``"model"``, ``"scheduled"`` (recomputed every sample) or a per-joint vector."""
    return "scheduled" if x == "scheduled" else _keyword_or_vec("model", False)(x)


B0 = Annotated[object, PlainValidator(_b0_value), PlainSerializer(lambda v: v)]
#: Like ``Vec``, and ``inf`` is allowed (e.g. "rigid", "no limit").
VecInf = Annotated[object, PlainValidator(lambda x: _vec(x, True)), PlainSerializer(lambda v: v)]
Limit = Annotated[object, PlainValidator(_keyword_or_vec("urdf", True)), PlainSerializer(lambda v: v)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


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


class SensorsSpec(_Strict):
    """``[sensors]``: what the controller measures, and how well."""

    encoder_counts: int | None = Field(None, gt=0)  # counts per revolution
    noise_std: float = Field(0.0, ge=0)  # rad
    delay_samples: int = Field(0, ge=0, le=1000)
    seed: int = 0
    measure: Literal["link", "motor"] = "link"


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


class PidSpec(_Strict):
    """``[controllers.NAME]`` with ``type = "pid"``."""

    type: Literal["pid"]
    kp: Vec
    ki: Vec = 0.0
    kd: Vec = 0.0
    derivative: Literal["error", "measurement"] = "error"
    integral_limit: Vec | None = None


ControllerSpec = Annotated[Union[LadrcSpec, PidSpec], Field(discriminator="type")]


class SimulationSpec(_Strict):
    """``[simulation]`` (optional): integrator and divergence settings."""

    substeps: Union[Annotated[int, Field(ge=1, le=1000)], Literal["auto"]] = "auto"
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
        for cname in self.controllers:
            if not _NAME.fullmatch(cname):
                raise ValueError(f"controllers: name {cname!r} must use only letters, digits, '_', '-' and '.'")
        if self.sample_time > self.duration:
            raise ValueError(f"sample_time {self.sample_time} is longer than duration {self.duration}")
        return self
