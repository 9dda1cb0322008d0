"""Robot models: loading a URDF into a constant :class:`Robot`.

A :class:`Robot` is immutable structure (kinematics, inertias, friction,
limits). Dynamics are free functions in :mod:`ladrc.robot.dynamics` that take
the robot and return fresh arrays.

Only serial chains of revolute joints are accepted (URDF ``revolute`` or
``continuous``; ``fixed`` joints are merged). ``continuous`` joints are read as
revolute joints without position limits, so that every joint has one angle
``q_j`` (rad) and one velocity ``v_j`` (rad/s). Geometry (``<visual>``,
``<collision>``, mesh references such as ``package://``) is never loaded.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InputError, RobotModelError
from ..files import MAX_URDF_BYTES, read_input_text
from ..limits import MAX_JOINTS, MAX_URDF_DEPTH, MAX_URDF_ELEMENTS, MAX_URDF_JOINTS

#: Built-in models shipped inside the package, by name.
BUILTIN_MODELS: dict[str, str] = {"paper-arm": "paper_arm.urdf"}

_MOVING = {"revolute", "continuous"}
_ACCEPTED = _MOVING | {"fixed"}


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base serial arm with ``n`` revolute joints.

    Attributes
    ----------
    name : str
        Model name (the URDF ``<robot name>`` or the built-in name).
    urdf_model : pinocchio.Model
        The rigid-body model as loaded from the URDF. Treat as read-only.
    joint_names : tuple of str, length n
        Moving joints in chain order.
    viscous_friction : ndarray, shape (n,), N·m·s/rad
        Viscous friction applied by the plant, ``tau_f = -viscous_friction * v``.
    effort_limit : ndarray, shape (n,), N·m
        The URDF ``<limit effort>`` (``inf`` where absent or zero).
    velocity_limit : ndarray, shape (n,), rad/s
        The URDF ``<limit velocity>`` (``inf`` where absent or zero).
    source : str
        Path of the URDF, or ``builtin:<name>``.
    armature : ndarray, shape (n,), kg·m²
        Reflected rotor inertia added to each joint's diagonal of ``D(q)``
        (``gear_ratio² · motor_inertia`` of a rigid geared joint; 0 for bare links).
    payload_mass : float, kg
        A point mass carried at the tool point (see :attr:`payload_point`).
    model : pinocchio.Model
        The effective model used by the dynamics: ``urdf_model`` with the armature
        and the payload. Gravity ``[0, 0, -9.81]`` m/s². Treat as read-only.
    payload_point : ndarray, shape (3,), m
        Where the payload sits, in the last joint's frame: the origin of the last
        frame attached to the last joint (a fixed tool/flange link), else the
        last link's centre of mass.
    """

    name: str
    urdf_model: pin.Model
    joint_names: tuple[str, ...]
    viscous_friction: np.ndarray
    effort_limit: np.ndarray
    velocity_limit: np.ndarray
    source: str
    armature: np.ndarray = None
    payload_mass: float = 0.0
    model: pin.Model = field(init=False, repr=False)
    payload_point: np.ndarray = field(init=False, repr=False)
    _data: pin.Data = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        base = self.urdf_model
        model = pin.Model(base)  # private copy: armature and payload live in it
        arm = np.zeros(model.nv) if self.armature is None else np.array(self.armature, dtype=float)
        model.armature = arm
        last = model.njoints - 1
        point = np.array(model.inertias[last].lever)
        for frame in model.frames:
            if frame.parentJoint == last and frame.type in (pin.FrameType.BODY, pin.FrameType.FIXED_JOINT):
                point = np.array(frame.placement.translation)
        if not (np.isfinite(self.payload_mass) and self.payload_mass >= 0):
            raise RobotModelError(f"robot.payload_mass: must be finite and >= 0, got {self.payload_mass!r}")
        if self.payload_mass > 0:
            model.inertias[last] = model.inertias[last] + pin.Inertia(float(self.payload_mass), point,
                                                                       np.zeros((3, 3)))
        object.__setattr__(self, "model", model)
        object.__setattr__(self, "payload_point", point)
        object.__setattr__(self, "armature", arm)
        object.__setattr__(self, "payload_mass", float(self.payload_mass))
        object.__setattr__(self, "_data", model.createData())
        _check_conditioning(self.name, model, self.payload_mass, arm)
        for name in ("viscous_friction", "effort_limit", "velocity_limit", "armature", "payload_point"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nv)

    def replace(self, *, viscous_friction: np.ndarray | None = None, armature: np.ndarray | None = None,
                payload_mass: float | None = None) -> "Robot":
        """Return a copy with some joint parameters replaced.

        Parameters
        ----------
        viscous_friction : array_like, shape (n,), N·m·s/rad, optional
        armature : array_like, shape (n,), kg·m², optional
        payload_mass : float, kg, optional
        """
        new = {}
        for key, value in (("viscous_friction", viscous_friction), ("armature", armature)):
            current = getattr(self, key)
            if value is None:
                new[key] = current.copy()
                continue
            arr = np.array(value, dtype=float).reshape(-1)
            if arr.shape != (self.n,):
                raise RobotModelError(f"robot.{key}: expected {self.n} values, got {arr.size}")
            if np.any(arr < 0) or not np.all(np.isfinite(arr)):
                raise RobotModelError(f"robot.{key}: must be finite and >= 0, got {arr.tolist()}")
            new[key] = arr
        return Robot(self.name, self.urdf_model, self.joint_names, new["viscous_friction"],
                     self.effort_limit.copy(), self.velocity_limit.copy(), self.source, new["armature"],
                     self.payload_mass if payload_mass is None else payload_mass)


#: The largest condition number of ``D(q)`` (at the zero configuration) a robot may have: beyond
#: it, double precision cannot resolve ``D⁻¹`` (the paper arm has 2e3, a 12-joint chain 8e4).
MAX_MASS_MATRIX_CONDITION = 1e12


def _check_conditioning(name: str, model: pin.Model, payload_mass: float, armature: np.ndarray) -> None:
    """Refuse a robot whose mass matrix is numerically singular (e.g. a 1e300 kg payload)."""
    with np.errstate(all="ignore"):
        D = pin.crba(model, model.createData(), pin.neutral(model))
        D = np.triu(D) + np.triu(D, 1).T
        cond = float(np.linalg.cond(D)) if np.all(np.isfinite(D)) else np.inf
    if not cond <= MAX_MASS_MATRIX_CONDITION:
        raise RobotModelError(
            f"robot: the mass matrix D(q = 0) of {name!r} has condition number {cond:.3g} (> "
            f"{MAX_MASS_MATRIX_CONDITION:.0e}): payload_mass {payload_mass:g} kg, largest rotor inertia "
            f"(gear_ratio²·motor_inertia) {float(np.max(armature, initial=0.0)):g} kg·m² and the links' inertias "
            f"are too far apart for double precision")


def _short(raw: str, limit: int = 40) -> str:
    return repr(raw) if len(raw) <= limit else repr(raw[:limit] + "...")


def _float_attr(elem: ET.Element | None, key: str, where: str, default: float) -> float:
    """The attribute ``key`` of ``elem`` as a finite number (``default`` where absent)."""
    if elem is None or elem.get(key) is None:
        return default
    raw = elem.get(key)
    try:
        value = float(raw)
    except ValueError:
        raise RobotModelError(f"{where}: {key} must be a number, got {_short(raw)}") from None
    if not math.isfinite(value):
        raise RobotModelError(f"{where}: {key} must be a finite number, got {_short(raw)}")
    return value


def _vector_attr(elem: ET.Element | None, key: str, where: str) -> None:
    """Check that the attribute ``key`` of ``elem`` (e.g. ``xyz``), if present, is three finite numbers."""
    if elem is None or elem.get(key) is None:
        return
    raw = elem.get(key)
    try:
        values = [float(x) for x in raw.split()]
    except ValueError:
        raise RobotModelError(f"{where}: {key} must be three numbers, got {_short(raw)}") from None
    if len(values) != 3 or not all(math.isfinite(x) for x in values):
        raise RobotModelError(f"{where}: {key} must be three finite numbers, got {_short(raw)}")


#: Relative tolerance of the inertia checks (symmetric positive definite, triangle inequality).
INERTIA_TOLERANCE = 1e-9


def check_inertial(link: ET.Element, source: str) -> None:
    """Check a link's ``<inertial>``: finite origin, mass > 0, inertia positive definite with
    principal moments satisfying the triangle inequality (``I1 + I2 >= I3``).

    Two forms that published URDFs use for frames and tool points are accepted as well: a massless
    frame (mass 0 *and* an all-zero inertia, e.g. ``ee_link`` of the UR descriptions) and a point
    mass (mass > 0, all-zero inertia). A joint that moves no inertia at all is refused elsewhere.

    Raises
    ------
    RobotModelError
        Naming the link and the value.
    """
    inertial = link.find("inertial")
    if inertial is None:
        return
    where = f"{source}: link {link.get('name', '?')!r}"
    origin = inertial.find("origin")
    _vector_attr(origin, "xyz", f"{where} inertial origin")
    _vector_attr(origin, "rpy", f"{where} inertial origin")
    mass_elem = inertial.find("mass")
    if mass_elem is None or mass_elem.get("value") is None:
        raise RobotModelError(f"{where}: <inertial> needs <mass value=...>")
    mass = _float_attr(mass_elem, "value", f"{where}: mass", 0.0)
    if mass < 0:
        raise RobotModelError(f"{where}: mass must be > 0 kg, got {mass!r} (leave <inertial> out of a massless link)")
    elem = inertial.find("inertia")
    if elem is None:
        raise RobotModelError(f"{where}: <inertial> needs <inertia ixx=... iyy=... izz=...>")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = {k: _float_attr(elem, k, f"{where}: inertia", 0.0) for k in keys}
    if all(x == 0.0 for x in v.values()):
        return  # a massless frame (mass 0) or a point mass
    if mass == 0:
        raise RobotModelError(f"{where}: mass must be > 0 kg, got 0.0 with a non-zero inertia "
                              f"({', '.join(f'{k}={v[k]:g}' for k in keys)}); a massless frame has an all-zero inertia")
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    moments = np.linalg.eigvalsh(inertia)
    scale = max(float(np.abs(moments).max()), 1e-300)
    values = ", ".join(f"{k}={v[k]:g}" for k in keys)
    if moments[0] <= INERTIA_TOLERANCE * scale:
        raise RobotModelError(f"{where}: inertia must be positive definite, got {values} "
                              f"(principal moments {', '.join(f'{m:.4g}' for m in moments)})")
    if moments[0] + moments[1] < moments[2] * (1 - INERTIA_TOLERANCE):
        raise RobotModelError(f"{where}: inertia violates the triangle inequality I1 + I2 >= I3, got {values} "
                              f"(principal moments {', '.join(f'{m:.4g}' for m in moments)})")


@contextmanager
def _captured_stderr(sink: list[str]):
    """Redirect file descriptor 2 (where urdfdom's C++ code prints) into ``sink``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            sink.append(tmp.read(4096).decode("utf-8", "replace"))


def _check_urdf_budget(root: ET.Element, source: str) -> None:
    """:data:`MAX_URDF_DEPTH`, :data:`MAX_URDF_ELEMENTS`, :data:`MAX_URDF_JOINTS` and :data:`MAX_JOINTS`
    (:mod:`ladrc.limits`), walked without recursion, before Pinocchio reads the file: it recurses along
    the kinematic chain (6000 fixed joints in a chain overflowed its stack) and its per-joint data
    grows as n³ (1000 moving joints took more than 7 GB, 256 took 1.7 GB, 64 take 130 MB)."""
    elements = 0
    stack = [(root, 1)]
    while stack:
        elem, depth = stack.pop()
        elements += 1
        if depth > MAX_URDF_DEPTH:
            raise RobotModelError(f"{source}: elements nested more than {MAX_URDF_DEPTH} deep (at <{_short(str(elem.tag))}>)")
        if elements > MAX_URDF_ELEMENTS:
            raise RobotModelError(f"{source}: more than {MAX_URDF_ELEMENTS} XML elements")
        stack.extend((child, depth + 1) for child in elem)
    joints = root.findall("joint")
    if len(joints) > MAX_URDF_JOINTS:
        raise RobotModelError(f"{source}: {len(joints)} <joint> elements, more than the limit {MAX_URDF_JOINTS}")
    moving = sum(j.get("type", "") in _MOVING for j in joints)
    if moving > MAX_JOINTS:
        raise RobotModelError(f"{source}: {moving} revolute or continuous joints, more than the limit {MAX_JOINTS}")


def _prepare_urdf(text: str, source: str) -> tuple[str, list[str], np.ndarray, np.ndarray, np.ndarray, str]:
    """Check the joints, turn ``continuous`` into unlimited ``revolute``, read damping/limits."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotModelError(f"{source}: not valid XML ({exc})") from None
    if root.tag != "robot":
        raise RobotModelError(f"{source}: root element must be <robot>, got <{_short(str(root.tag))}>")
    _check_urdf_budget(root, source)
    names: list[str] = []
    damping: list[float] = []
    effort: list[float] = []
    velocity: list[float] = []
    for link in root.findall("link"):
        check_inertial(link, source)
    for joint in root.findall("joint"):
        jname = joint.get("name", "?")
        jtype = joint.get("type", "")
        where = f"{source}: joint {_short(jname)}"
        _vector_attr(joint.find("origin"), "xyz", f"{where} origin")
        _vector_attr(joint.find("origin"), "rpy", f"{where} origin")
        _vector_attr(joint.find("axis"), "xyz", f"{where} axis")
        if jtype not in _ACCEPTED:
            raise RobotModelError(
                f"{where}: type {_short(jtype)} is not supported (only revolute, continuous and fixed joints)")
        if joint.find("mimic") is not None:
            raise RobotModelError(f"{where}: mimic joints are not supported")
        if jtype not in _MOVING:
            continue
        limit = joint.find("limit")
        if jtype == "continuous":
            joint.set("type", "revolute")
            if limit is None:
                limit = ET.SubElement(joint, "limit")
            limit.set("lower", "-1e10")
            limit.set("upper", "1e10")
            limit.set("effort", limit.get("effort", "0"))
            limit.set("velocity", limit.get("velocity", "0"))
        elif limit is None:
            raise RobotModelError(f"{where}: a revolute joint needs a <limit> element")
        dyn = joint.find("dynamics")
        d = _float_attr(dyn, "damping", where, 0.0)
        if d < 0:
            raise RobotModelError(f"{where}: damping must be >= 0, got {d!r}")
        _float_attr(dyn, "friction", where, 0.0)
        e = _float_attr(limit, "effort", where, 0.0)
        v = _float_attr(limit, "velocity", where, 0.0)
        if jtype == "revolute":
            lower = _float_attr(limit, "lower", where, 0.0)
            upper = _float_attr(limit, "upper", where, 0.0)
            if lower > upper:
                raise RobotModelError(f"{where}: limit lower {lower!r} is above upper {upper!r}")
        names.append(jname)
        damping.append(d)
        effort.append(e if e > 0 else np.inf)
        velocity.append(v if v > 0 else np.inf)
    if not names:
        raise RobotModelError(f"{source}: no revolute or continuous joint found")
    return (ET.tostring(root, encoding="unicode"), names, np.array(damping), np.array(effort),
            np.array(velocity), root.get("name", "robot"))


def load_urdf_string(text: str, source: str = "<string>", name: str | None = None) -> Robot:
    """Build a :class:`Robot` from URDF text.

    Parameters
    ----------
    text : str
        URDF XML.
    source : str
        Where the text came from, used in error messages.
    name : str, optional
        Overrides the URDF's robot name.

    Raises
    ------
    RobotModelError
        Unsupported joint types, branching chains, malformed XML or numbers.
    """
    xml, names, damping, effort, velocity, urdf_name = _prepare_urdf(text, source)
    urdfdom: list[str] = []
    try:
        with _captured_stderr(urdfdom):
            model = pin.buildModelFromXML(xml)
    except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
        said = " ".join(" ".join(urdfdom).split())[:200]
        raise RobotModelError(f"{source}: Pinocchio could not build the model ({' '.join(str(exc).split())[:200]}"
                              f"{'; urdfdom: ' + said if said else ''})") from None
    if model.nq != model.nv or model.nv != len(names):
        raise RobotModelError(f"{source}: expected {len(names)} one-angle joints, Pinocchio built nq={model.nq}, nv={model.nv}")
    # Serial chain: joint i's parent is joint i-1.
    parents = list(model.parents)[1:]
    if parents != list(range(len(names))):
        raise RobotModelError(f"{source}: the moving joints must form one serial chain (parents {parents})")
    order = [model.names[i] for i in range(1, model.njoints)]
    idx = [names.index(jn) for jn in order]
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]))
    diag = np.diag(pin.crba(model, model.createData(), pin.neutral(model)))
    for j, jn in enumerate(order):
        if not diag[j] > 0:
            raise RobotModelError(f"{source}: joint {_short(jn)} moves no inertia (D_jj = {diag[j]:g} kg·m²: "
                                  f"every link after it is massless or has no <inertial>)")
    return Robot(name or urdf_name, model, tuple(order), damping[idx], effort[idx], velocity[idx], source)


def load_urdf(path: str | Path, name: str | None = None) -> Robot:
    """Load a URDF file (see :func:`load_urdf_string`).

    Parameters
    ----------
    path : str or Path
        URDF file. Mesh references in it are ignored.
    """
    p = Path(path)
    try:
        text = read_input_text(p, "robot.urdf", MAX_URDF_BYTES)
    except InputError as exc:
        raise RobotModelError(str(exc)) from None
    return load_urdf_string(text, source=str(p), name=name)


def builtin_urdf_text(name: str) -> str:
    """Return the URDF text of a built-in model (see :data:`BUILTIN_MODELS`)."""
    if name not in BUILTIN_MODELS:
        raise RobotModelError(
            f"robot.model: unknown built-in model {name!r} (available: {', '.join(sorted(BUILTIN_MODELS))})")
    return resources.files("ladrc.robot").joinpath("data", BUILTIN_MODELS[name]).read_text()


def load_builtin(name: str) -> Robot:
    """Load a built-in model by name, e.g. ``"paper-arm"``."""
    return load_urdf_string(builtin_urdf_text(name), source=f"builtin:{name}", name=name)
