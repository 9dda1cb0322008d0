"""Turning a validated scenario into the objects a simulation needs.

This is where per-joint lengths are checked (the robot fixes ``n``), relative
paths are resolved against the scenario file's folder, and ``b0 = "model"``
is evaluated.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..controllers import model_b0, type_of_spec
from ..controllers._arrays import joint_vector
from ..errors import InputError, ScenarioError
from ..robot import Robot, load_builtin, load_urdf
from ..signals import (ConstantDisturbance, CsvDisturbance, CsvReference, SineDisturbance, SineReference,
                       StepDisturbance, StepReference)
from ..simulation import Drives, Plant, SensorSpec
from ..simulation.timing import Sampling, Timing
from .load import LoadedScenario
from .schema import ControllerSpec, Scenario


def per_joint(value: object, n: int, field_name: str, *, positive: bool = False,
              nonnegative: bool = False, allow_inf: bool = False) -> np.ndarray:
    """A scenario value as a vector of ``n`` joints, with errors naming ``field_name``."""
    try:
        return joint_vector(value, n, field_name, positive=positive, nonnegative=nonnegative, allow_inf=allow_inf)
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
        The rigid-equivalent arm (links, payload, every joint's rotor inertia as
        armature): the controller designer's model, used for ``b0 = "model"``.
    q0, v0 : ndarray, shape (n,)
        Initial state (rad, rad/s).
    reference, disturbance : objects with ``evaluate(t)``
    controller_specs : dict of str to a controller type's table (:data:`~.schema.ControllerSpec`)
    b0 : dict of str to ndarray
        The resolved ``b0`` of each controller whose type has one (``has_b0``), shape (n,).
    plant : Plant
        What is simulated: links, drives (rigid or flexible), friction.
    sensor : SensorSpec
    torque_limit, torque_rate_limit : ndarray, shape (n,) or None
        Actuator limits given to every controller (N·m, N·m/s; ``inf`` = none).
    timing : Timing (a property)
        The runs' resolved timing (:attr:`timing`): what every engine reads.
    sampling : Sampling (a property)
        Its sample time and sensor delay (:attr:`sampling`): what the analysis and the export read.
    """

    scenario: Scenario
    robot: Robot
    q0: np.ndarray
    v0: np.ndarray
    reference: object
    disturbance: object
    controller_specs: dict[str, ControllerSpec]
    b0: dict[str, np.ndarray] = field(default_factory=dict)
    base_dir: Path = Path(".")
    plant: Plant | None = None
    sensor: SensorSpec = SensorSpec()
    torque_limit: np.ndarray | None = None
    torque_rate_limit: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.robot.n

    @functools.cached_property
    def timing(self) -> Timing:
        """The resolved timing of this setup's runs (:class:`~ladrc.simulation.timing.Timing`): the
        scenario's ``sample_time`` (every controller is built for it), ``duration``, ``simulation.substeps``
        (``"auto"`` evaluated once, here, at ``q0``, ``v0`` on the plant) and the sensor's delay; logging
        every sample (a run's ``decimate`` is :meth:`Timing.with_decimate`). Worked out on first use
        and kept (a setup with another scenario, plant or sensor, ``dataclasses.replace``, has its own).

        Raises
        ------
        ScenarioError
            One line naming the field (e.g. ``simulation.substeps: "auto" needs ...``)."""
        return self.timing_for()

    @functools.cached_property
    def sampling(self) -> Sampling:
        """The sample time and sensor delay of this setup's runs (:class:`~ladrc.simulation.timing.Sampling`,
        what the analysis and the C export read): :attr:`timing`'s, without working out its substeps."""
        try:
            return Sampling.resolve(sample_time=self.scenario.sample_time, sensor=self.sensor)
        except InputError as exc:
            raise ScenarioError(str(exc)) from None

    def timing_for(self, substeps: int | str | None = None) -> Timing:
        """:attr:`timing` with ``substeps`` instead of the scenario's (``None``: the scenario's), made anew
        (:meth:`Timing.resolve <ladrc.simulation.timing.Timing.resolve>`; a budget's cheap bound)."""
        sc = self.scenario
        try:
            return Timing.resolve(self.plant, self.q0, self.v0, sc.duration, sample_time=sc.sample_time,
                                  substeps=sc.simulation.substeps if substeps is None else substeps,
                                  sensor=self.sensor)
        except InputError as exc:
            raise ScenarioError(str(exc)) from None

    def make_controller(self, name: str):
        """A fresh controller of the table's type (its state is reset by the simulator)."""
        spec = self.controller_specs[name]
        try:
            extra = {"nominal": self.nominal_model(name)} if type_of_spec(spec).needs_nominal(spec) else {}
            return type_of_spec(spec).cls.from_spec(spec, self.n, self.scenario.sample_time,
                                                       b0=self.b0.get(name), torque_limit=self.torque_limit,
                                                       torque_rate_limit=self.torque_rate_limit,
                                                       where=f"controllers.{name}", **extra)
        except InputError as exc:  # (the class's own messages name the key alone: a b0 · b0_scale <= 0)
            raise ScenarioError(str(exc) if str(exc).startswith("controllers.") else f"controllers.{name}.{exc}") from None

    def nominal_model(self, name: str) -> Robot:
        """The model controller ``name`` knows (its type's ``needs_nominal``, e.g. ``model = "gravity"``): the
        rigid-body arm of ``[robot]`` with its viscous friction and every drive's reflected inertia,
        without the payload, each link's mass and inertia times the table's ``model_mass_scale`` (a key
        of every type that may need the model). Not in it: Coulomb/Stribeck friction, joint flexibility,
        sensor effects."""
        return scaled_links(self.robot.replace(payload_mass=0.0), float(self.controller_specs[name].model_mass_scale))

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
        rob["payload_mass"] = self.robot.payload_mass  # the mass here, where it sits in [robot.payload]
        I = self.robot.payload_inertia
        rob["payload"] = {"frame": self.robot.payload_frame_name, "com": self.robot.payload_com.tolist(),
                          "inertia": [float(I[0, 0]), float(I[0, 1]), float(I[0, 2]), float(I[1, 1]), float(I[1, 2]),
                                      float(I[2, 2])]}
        if self.robot.locked:
            rob["locked"] = dict(self.robot.locked)
            rob["controlled"] = list(self.robot.joint_names)
        joints = rob["joints"]
        for key, value in list(joints.items()):
            if key in ("friction_side", "friction_smoothing"):
                continue
            if key == "torque_limit":
                joints[key] = self.torque_limit.tolist()
            else:
                joints[key] = per_joint(value, n, f"robot.joints.{key}", allow_inf=True).tolist()
        d["initial"] = {"q": self.q0.tolist(), "v": self.v0.tolist()}
        for section in ("reference", "disturbance"):
            sec = d[section]
            for key, value in list(sec.items()):
                if key == "file":
                    sec[key] = str((self.base_dir / value).resolve())
                elif key not in ("kind", "ramp_time"):
                    sec[key] = per_joint(value, n, f"{section}.{key}").tolist()
        for name, c in d["controllers"].items():
            for key, value in list(c.items()):
                if (isinstance(value, (bool, str)) and key != "b0") or key == "model_mass_scale":
                    continue
                c[key] = per_joint(value, n, f"controllers.{name}.{key}").tolist() if key != "b0" else None
            ctype = type_of_spec(self.controller_specs[name])
            if ctype.has_b0:
                c["b0"] = "scheduled" if self.controller_specs[name].b0 == "scheduled" else self.b0[name].tolist()
            if ctype.resolve is not None:  # what the controller resolves once (LADRC: wo)
                ctype.resolve(c, self.make_controller(name))
        return d


def scaled_links(robot: Robot, scale: float) -> Robot:
    """``robot`` with every link's mass and rotational inertia times ``scale`` (centres of mass kept)."""
    if scale == 1.0:
        return robot
    import pinocchio as pin

    model = pin.Model(robot.urdf_model)
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(scale * inertia.mass, inertia.lever, scale * inertia.inertia)
    return robot.with_links(model)


def load_arm(spec, base_dir: Path) -> Robot:
    """The arm ``[robot]`` names (``model`` or ``urdf``, with its ``controlled`` and ``locked`` joints),
    before payload, friction and drives."""
    kw = {"controlled": spec.controlled, "locked": spec.locked}
    return load_urdf(base_dir / spec.urdf, **kw) if spec.urdf is not None else load_builtin(spec.model or "paper-arm",
                                                                                           **kw)


def _inertia_matrix(six) -> np.ndarray | None:
    if six is None:
        return None
    ixx, ixy, ixz, iyy, iyz, izz = six
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _load_plant(spec, base_dir: Path, links: Robot | None = None) -> tuple[Plant, np.ndarray | None, np.ndarray | None]:
    """The plant and the actuator limits (torque, rate) from ``[robot]`` (``links``: the arm ``[robot]``'s
    ``model`` or ``urdf`` loads, when the caller has it already)."""
    if links is None:
        links = load_arm(spec, base_dir)
    n = links.n
    vf = (links.viscous_friction if spec.viscous_friction is None
          else per_joint(spec.viscous_friction, n, "robot.viscous_friction", nonnegative=True))
    pay = spec.payload
    links = links.replace(viscous_friction=vf).with_payload(
        spec.payload_kg, None if pay is None else pay.frame, None if pay is None else pay.com,
        None if pay is None else _inertia_matrix(pay.inertia))
    j = spec.joints
    vec = lambda key, **kw: per_joint(getattr(j, key), n, f"robot.joints.{key}", **kw)  # noqa: E731
    ratio = vec("gear_ratio", positive=True)
    jm = vec("motor_inertia", nonnegative=True)
    stiffness = np.full(n, np.inf) if j.stiffness is None else vec("stiffness", positive=True, allow_inf=True)
    flexible = np.isfinite(stiffness)
    if np.any(flexible & (jm <= 0)):
        bad = [i + 1 for i in np.flatnonzero(flexible & (jm <= 0))]
        raise ScenarioError(f"robot.joints.motor_inertia: must be > 0 on flexible joints (joints {bad} have "
                            f"a stiffness but motor_inertia {jm.tolist()})")
    drives = Drives(rotor_inertia=ratio**2 * jm, stiffness=stiffness, damping=vec("damping", nonnegative=True),
                    viscous=vf.copy(), coulomb=vec("coulomb_friction", nonnegative=True),
                    stribeck=vec("stribeck_friction", nonnegative=True),
                    stribeck_velocity=vec("stribeck_velocity", positive=True),
                    friction_smoothing=j.friction_smoothing, friction_side=j.friction_side)
    if j.torque_limit == "urdf":
        limit = links.effort_limit.copy()
    elif j.torque_limit is None:
        limit = None
    else:
        limit = vec("torque_limit", positive=True, allow_inf=True)
    rate = None if j.torque_rate_limit is None else vec("torque_rate_limit", positive=True, allow_inf=True)
    if rate is not None and limit is None:
        limit = np.full(n, np.inf)
    if limit is not None and rate is None:
        rate = np.full(n, np.inf)
    return Plant(links, drives), limit, rate


def _reference(spec, n: int, base_dir: Path, q0: np.ndarray):
    if spec.kind == "step":
        return StepReference(per_joint(spec.value, n, "reference.value"), q0.copy(), spec.ramp_time)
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


def build(loaded: LoadedScenario, *, links: Robot | None = None) -> Setup:
    """Build robot, initial state, reference, disturbance and controller specs.

    ``b0 = "model"`` resolves to ``b0_j = [D(q0)^{-1}]_jj``: the diagonal of the
    inverse inertia matrix at the initial configuration, i.e. the input gain
    ``b_jj`` of the paper's eq. 6, on the rigid-equivalent arm (every joint's
    rotor inertia included, flexible or not; the payload included).

    ``links``: the arm that ``[robot]``'s ``model`` or ``urdf`` loads, when the caller holds it already
    (a study builds every sample on one copy; loading the URDF is most of this function's time).
    Payload, viscous friction and drives are still applied from the scenario.

    Raises
    ------
    ScenarioError, RobotModelError
    """
    sc: Scenario = loaded.scenario
    base = loaded.base_dir
    plant, limit, rate = _load_plant(sc.robot, base, links)
    robot = plant.rigid_equivalent
    n = robot.n
    q0 = per_joint(sc.initial.q, n, "initial.q")
    v0 = per_joint(sc.initial.v, n, "initial.v")
    b0: dict[str, np.ndarray] = {}
    for name, spec in sc.controllers.items():
        if type_of_spec(spec).has_b0:  # the table's b0 (and model_mass_scale, for "scheduled")
            b0[name] = (model_b0(robot, q0) if spec.b0 == "model"
                        else model_b0(scaled_links(robot.replace(payload_mass=0.0), spec.model_mass_scale), q0)
                        if spec.b0 == "scheduled"
                        else per_joint(spec.b0, n, f"controllers.{name}.b0", positive=True))
    sens = sc.sensors
    sensor = SensorSpec(sens.encoder_counts, sens.noise_std, sens.delay_samples, sens.seed, sens.measure, sens.wf,
                        sens.torque_resolution, sens.torque_noise_std)
    if sens.measure != "link" and not plant.any_flexible:
        raise ScenarioError(f"sensors.measure: {sens.measure!r} needs flexible joints (robot.joints.stiffness); "
                            "on rigid joints the motor angle is the link angle")
    setup = Setup(sc, robot, q0, v0, _reference(sc.reference, n, base, q0), _disturbance(sc.disturbance, n, base),
                  dict(sc.controllers), b0, base, plant, sensor, limit, rate)
    for name in sc.controllers:  # validate every controller's vectors now, not mid-run
        setup.make_controller(name)
    return setup
