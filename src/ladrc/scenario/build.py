"""Turning a validated scenario into the objects a simulation needs.

This is where per-joint lengths are checked (the robot fixes ``n``), relative
paths are resolved against the scenario file's folder, and ``b0 = "model"``
is evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..controllers import LADRC, PID, model_b0
from ..controllers._arrays import joint_vector
from ..errors import InputError, ScenarioError
from ..robot import Robot, load_builtin, load_urdf
from ..signals import (ConstantDisturbance, CsvDisturbance, CsvReference, SineDisturbance, SineReference,
                       StepDisturbance, StepReference)
from .load import LoadedScenario
from .schema import LadrcSpec, PidSpec, Scenario


def per_joint(value: object, n: int, field_name: str, *, positive: bool = False,
              nonnegative: bool = False) -> np.ndarray:
    """A scenario value as a vector of ``n`` joints, with errors naming ``field_name``."""
    try:
        return joint_vector(value, n, field_name, positive=positive, nonnegative=nonnegative)
    except InputError as exc:
        raise ScenarioError(str(exc)) from None


@dataclass(frozen=True)
class Setup:
    """Everything a scenario run needs, built and checked.

    Attributes
    ----------
    scenario : Scenario
        The validated scenario.
    robot : Robot
    q0, v0 : ndarray, shape (n,)
        Initial state (rad, rad/s).
    reference, disturbance : objects with ``evaluate(t)``
    controller_specs : dict of str to LadrcSpec or PidSpec
    b0 : dict of str to ndarray
        The resolved ``b0`` of each LADRC controller, shape (n,).
    """

    scenario: Scenario
    robot: Robot
    q0: np.ndarray
    v0: np.ndarray
    reference: object
    disturbance: object
    controller_specs: dict[str, LadrcSpec | PidSpec]
    b0: dict[str, np.ndarray] = field(default_factory=dict)
    base_dir: Path = Path(".")

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.robot.n

    def make_controller(self, name: str) -> LADRC | PID:
        """A fresh controller (its state is reset by the simulator)."""
        spec = self.controller_specs[name]
        n, h = self.n, self.scenario.sample_time
        where = f"controllers.{name}"
        try:
            if isinstance(spec, LadrcSpec):
                wc = per_joint(spec.wc, n, f"{where}.wc", positive=True)
                wo = None if spec.wo is None else per_joint(spec.wo, n, f"{where}.wo", positive=True)
                ratio = None if spec.wo_ratio is None else per_joint(spec.wo_ratio, n, f"{where}.wo_ratio",
                                                                     positive=True)
                xi = per_joint(spec.xi, n, f"{where}.xi", positive=True)
                return LADRC(h, wc, self.b0[name], wo=wo, wo_ratio=ratio, xi=xi, feedforward=spec.feedforward)
            return PID(h, per_joint(spec.kp, n, f"{where}.kp", nonnegative=True),
                       per_joint(spec.ki, n, f"{where}.ki", nonnegative=True),
                       per_joint(spec.kd, n, f"{where}.kd", nonnegative=True), derivative=spec.derivative,
                       integral_limit=None if spec.integral_limit is None else
                       per_joint(spec.integral_limit, n, f"{where}.integral_limit", nonnegative=True))
        except InputError as exc:
            raise ScenarioError(str(exc)) from None

    def resolved(self) -> dict:
        """The scenario as a plain dict with every default filled, vectors expanded to
        one value per joint, paths made absolute and ``b0`` resolved to numbers.
        Loading it again reproduces the same run."""
        n = self.n
        d = self.scenario.model_dump(exclude_none=True)
        rob = d["robot"]
        if "urdf" in rob:
            rob["urdf"] = str((self.base_dir / rob["urdf"]).resolve())
        else:
            rob["model"] = rob.get("model", "paper-arm")
        rob["viscous_friction"] = self.robot.viscous_friction.tolist()
        for key in ("gear_ratio", "motor_inertia"):
            rob["joints"][key] = per_joint(rob["joints"][key], n, f"robot.joints.{key}").tolist()
        d["initial"] = {"q": self.q0.tolist(), "v": self.v0.tolist()}
        for section in ("reference", "disturbance"):
            sec = d[section]
            for key, value in list(sec.items()):
                if key == "file":
                    sec[key] = str((self.base_dir / value).resolve())
                elif key != "kind":
                    sec[key] = per_joint(value, n, f"{section}.{key}").tolist()
        for name, c in d["controllers"].items():
            for key, value in list(c.items()):
                if key in ("type", "feedforward", "derivative"):
                    continue
                c[key] = per_joint(value, n, f"controllers.{name}.{key}").tolist() if key != "b0" else None
            if c["type"] == "ladrc":
                c["b0"] = self.b0[name].tolist()
        return d


def _load_robot(spec, base_dir: Path) -> Robot:
    if spec.urdf is not None:
        robot = load_urdf((base_dir / spec.urdf))
    else:
        robot = load_builtin(spec.model or "paper-arm")
    n = robot.n
    vf = None if spec.viscous_friction is None else per_joint(spec.viscous_friction, n, "robot.viscous_friction",
                                                                nonnegative=True)
    ratio = per_joint(spec.joints.gear_ratio, n, "robot.joints.gear_ratio", positive=True)
    jm = per_joint(spec.joints.motor_inertia, n, "robot.joints.motor_inertia", nonnegative=True)
    return robot.replace(viscous_friction=vf, armature=ratio**2 * jm)


def _reference(spec, n: int, base_dir: Path):
    if spec.kind == "step":
        return StepReference(per_joint(spec.value, n, "reference.value"))
    if spec.kind == "sine":
        return SineReference(per_joint(spec.offset, n, "reference.offset"),
                             per_joint(spec.amplitude, n, "reference.amplitude"),
                             per_joint(spec.omega, n, "reference.omega"), per_joint(spec.phase, n, "reference.phase"))
    try:
        return CsvReference(base_dir / spec.file, n)
    except InputError as exc:
        raise ScenarioError(str(exc)) from None


def _disturbance(spec, n: int, base_dir: Path):
    if spec.kind == "none":
        return ConstantDisturbance(np.zeros(n))
    if spec.kind == "constant":
        return ConstantDisturbance(per_joint(spec.value, n, "disturbance.value"))
    if spec.kind == "step":
        return StepDisturbance(per_joint(spec.value, n, "disturbance.value"),
                               per_joint(spec.time, n, "disturbance.time"))
    if spec.kind == "sine":
        return SineDisturbance(per_joint(spec.offset, n, "disturbance.offset"),
                               per_joint(spec.amplitude, n, "disturbance.amplitude"),
                               per_joint(spec.omega, n, "disturbance.omega"),
                               per_joint(spec.phase, n, "disturbance.phase"))
    try:
        return CsvDisturbance(base_dir / spec.file, n)
    except InputError as exc:
        raise ScenarioError(str(exc)) from None


def build(loaded: LoadedScenario) -> Setup:
    """Build robot, initial state, reference, disturbance and controller specs.

    ``b0 = "model"`` resolves to ``b0_j = [D(q0)^{-1}]_jj``: the diagonal of the
    inverse inertia matrix at the initial configuration, i.e. the input gain
    ``b_jj`` of the paper's eq. 6 (armature included).

    Raises
    ------
    ScenarioError, RobotModelError
    """
    sc: Scenario = loaded.scenario
    base = loaded.base_dir
    robot = _load_robot(sc.robot, base)
    n = robot.n
    q0 = per_joint(sc.initial.q, n, "initial.q")
    v0 = per_joint(sc.initial.v, n, "initial.v")
    b0: dict[str, np.ndarray] = {}
    for name, spec in sc.controllers.items():
        if isinstance(spec, LadrcSpec):
            b0[name] = (model_b0(robot, q0) if spec.b0 == "model"
                        else per_joint(spec.b0, n, f"controllers.{name}.b0", positive=True))
    setup = Setup(sc, robot, q0, v0, _reference(sc.reference, n, base), _disturbance(sc.disturbance, n, base),
                  dict(sc.controllers), b0, base)
    for name in sc.controllers:  # validate every controller's vectors now, not mid-run
        setup.make_controller(name)
    return setup
