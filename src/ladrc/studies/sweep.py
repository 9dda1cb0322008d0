"""Monte Carlo and gain sweeps: the study file, its samples, and the run of one sample.

A *study file* is a scenario (TOML) plus a ``[sweep]`` table (reference: ``docs/sweeps.md``)::

    [sweep]
    samples = 1000                    # random draws; each draw runs at every grid combination
    seed = 1                          # same study file and seed, same samples
    tolerance = { rms_error = 0.01 }  # pass/fail criterion per joint: metric <= bound
    [sweep.vary]
    "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
    "robot.viscous_friction" = { dist = "uniform", low = 0.5, high = 1.5, scale = true }
    "controllers.LADRC.wc" = { grid = [5, 10, 20] }

The controllers keep the nominal design: the scenario is resolved once
(:meth:`ladrc.scenario.Setup.resolved`, ``b0`` evaluated on the nominal plant)
and every sample changes that resolved dict, so ``b0`` stays nominal unless
``controllers.NAME.b0_scale`` is varied. Data flows one way: study file →
:class:`Study` → :func:`sample_table` → :func:`run_samples` (one call per chunk,
on any worker) → rows (:mod:`.store`).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import re
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal, Union

import numpy as np
from pydantic import Field, ValidationError, model_validator

from ..analysis import METRIC_NAMES, compute_metrics
from ..controllers import type_named
from ..controllers.declaration import Domain
from ..errors import ScenarioError
from ..limits import MAX_STUDY_SAMPLES  # the sweep lists the pending samples and their values first (1 GB at 10⁷)
from ..scenario import build, builtin_names, builtin_text, parse_scenario, run_setup
from ..scenario.build import Setup, per_joint
from ..scenario.load import LoadedScenario, format_validation_error, parse_toml
from ..scenario.schema import VecInf, _Strict
from ..simulation import SimulationResult


#: Version of the study semantics (sampling, parameter meaning); part of the fingerprint.
STUDY_FORMAT = 1

Engine = Literal["auto", "compiled", "pinocchio"]
Status = Literal["ok", "diverged", "error"]


class StudyError(ScenarioError):
    """A study file or ``[sweep]`` value that does not validate (the CLI exits with status 2)."""


# ----------------------------------------------------------------------------------------------
# [sweep] schema
# ----------------------------------------------------------------------------------------------

def _check_bounds(low: float, high: float) -> None:
    if math.isnan(low) or math.isnan(high):
        raise ValueError("low and high must be numbers, not nan")
    if not low < high:
        raise ValueError(f"low ({low:g}) must be below high ({high:g})")


class UniformSpec(_Strict):
    """``{ dist = "uniform", low, high }``: uniform on ``[low, high]``."""

    dist: Literal["uniform"]
    low: float
    high: float
    scale: bool = False

    @model_validator(mode="after")
    def _bounds(self) -> "UniformSpec":
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError("low and high must be finite")
        _check_bounds(self.low, self.high)
        return self


class NormalSpec(_Strict):
    """``{ dist = "normal", mean, std, low = -inf, high = inf }``: a normal law truncated to ``[low, high]``."""

    dist: Literal["normal"]
    mean: float
    std: float = Field(gt=0)
    low: float = -math.inf
    high: float = math.inf
    scale: bool = False

    @model_validator(mode="after")
    def _bounds(self) -> "NormalSpec":
        if not (math.isfinite(self.mean) and math.isfinite(self.std)):
            raise ValueError("mean and std must be finite")
        _check_bounds(self.low, self.high)
        return self


class LognormalSpec(_Strict):
    """``{ dist = "lognormal", median, sigma, low = 0, high = inf }``: ``ln x`` normal with mean
    ``ln median`` and standard deviation ``sigma``, truncated to ``[low, high]``."""

    dist: Literal["lognormal"]
    median: float = Field(gt=0)
    sigma: float = Field(gt=0)
    low: float = Field(0.0, ge=0)
    high: float = math.inf
    scale: bool = False

    @model_validator(mode="after")
    def _bounds(self) -> "LognormalSpec":
        if not (math.isfinite(self.median) and math.isfinite(self.sigma)):
            raise ValueError("median and sigma must be finite")
        _check_bounds(self.low, self.high)
        return self


class GridSpec(_Strict):
    """``{ grid = [v1, v2, ...] }``: every value, crossed with the random draws and the other grids."""

    grid: list[float] = Field(min_length=1)
    scale: bool = False

    @model_validator(mode="after")
    def _finite(self) -> "GridSpec":
        if not all(math.isfinite(v) for v in self.grid):
            raise ValueError(f"grid values must be finite, got {self.grid}")
        if len(set(self.grid)) != len(self.grid):
            raise ValueError(f"grid values must be distinct, got {self.grid}")
        return self


VarySpec = Union[UniformSpec, NormalSpec, LognormalSpec, GridSpec]
_DISTS = {"uniform": UniformSpec, "normal": NormalSpec, "lognormal": LognormalSpec}


class SweepSpec(_Strict):
    """``[sweep]`` without its ``vary`` table (parsed by :func:`_parse_vary`)."""

    samples: int = Field(ge=1, le=MAX_STUDY_SAMPLES)
    seed: int = 0
    tolerance: dict[str, VecInf] = Field(min_length=1)
    scenario: str | None = None
    controllers: list[str] | None = Field(None, min_length=1)
    engine: Engine = "auto"


# ----------------------------------------------------------------------------------------------
# The quantities a sweep may vary
# ----------------------------------------------------------------------------------------------

#: ``robot.KEY``: (per joint?, domain).
ROBOT_KEYS: dict[str, tuple[bool, Domain]] = {
    "payload_mass": (False, "nonneg"),       # kg at the tool point
    "viscous_friction": (True, "nonneg"),    # N·m·s/rad
    "link_mass": (True, "positive"),         # kg, each link's own mass (inertia tensor scaled with it)
}
#: ``robot.joints.KEY``: domain (every one is per joint).
JOINT_KEYS: dict[str, Domain] = {
    "gear_ratio": "positive", "motor_inertia": "nonneg", "stiffness": "positive", "damping": "nonneg",
    "coulomb_friction": "nonneg", "stribeck_friction": "nonneg", "stribeck_velocity": "positive",
    "torque_limit": "positive", "torque_rate_limit": "positive",
}
#: ``controllers.NAME.KEY``: each controller type declares its own (``ControllerType.sweep_keys``,
#: every one per joint); :func:`controller_keys`.


def controller_keys(kind: str) -> dict:
    """The ``controllers.NAME.KEY`` a sweep may vary on a controller of type ``kind``: key to
    :class:`~ladrc.controllers.SweepKey` (its domain, nominal value and rewrite)."""
    return dict(type_named(kind).sweep_keys)

#: ``sensors.KEY`` (scalar) and ``initial.KEY`` (per joint).
SENSOR_KEYS: dict[str, Domain] = {"noise_std": "nonneg"}
INITIAL_KEYS: dict[str, Domain] = {"q": "any", "v": "any"}

_INDEX = re.compile(r"^(?P<path>.+?)(?:\[(?P<joint>[0-9]+)\])?$")


@dataclass(frozen=True)
class Parameter:
    """One varied quantity of a study.

    Attributes
    ----------
    key : str
        As written in ``[sweep.vary]`` (also its column name in the results),
        e.g. ``"robot.payload_mass"``, ``"controllers.LADRC.wc[2]"``.
    section : {"robot", "joints", "controller", "sensors", "initial"}
    name : str
        The field, e.g. ``"payload_mass"``, ``"stiffness"``, ``"b0_scale"``.
    controllers : tuple of str
        The controllers it changes (``controllers.*.KEY``: every one that has the key).
    joint : int or None
        1-based joint index (``KEY[j]``), or ``None``: every joint.
    spec : UniformSpec, NormalSpec, LognormalSpec or GridSpec
    """

    key: str
    section: str
    name: str
    controllers: tuple[str, ...]
    joint: int | None
    spec: VarySpec

    @property
    def is_grid(self) -> bool:
        """True for a grid of values, False for a distribution."""
        return isinstance(self.spec, GridSpec)

    @property
    def scale(self) -> bool:
        """True when the value multiplies the nominal value."""
        return self.spec.scale


@dataclass(frozen=True)
class Study:
    """A validated study: the nominal scenario (resolved), what varies, how to judge it.

    Attributes
    ----------
    name : str
        The scenario's name.
    source : str
        The study file's path, or ``builtin:<name>``.
    text : str
        The study file's text (kept with the results).
    base_dir : Path
        Folder the scenario's relative paths are resolved against.
    nominal : dict
        :meth:`~ladrc.scenario.Setup.resolved` of the nominal scenario, every controller
        (``b0`` fixed on the nominal plant).
    n : int
        Number of joints.
    parameters : tuple of Parameter
        In ``[sweep.vary]`` order (the results' column order).
    samples : int
        Random draws; the study has ``samples × Π grid sizes`` samples (:attr:`total`).
    seed : int
    controllers : tuple of str
        The controllers that run (default: every controller of the scenario).
    tolerance : dict of str to tuple of float
        Per metric, one bound per joint (``inf`` = no bound): a joint passes when every
        bounded metric is finite and ``<=`` its bound.
    engine : {"auto", "compiled", "pinocchio"}
    link_mass : tuple of float, kg
        Nominal mass of each link (``robot.link_mass``'s nominal value).
    inputs : tuple of str
        The user's files the study reads (the study file, the base scenario of ``sweep.scenario``,
        the URDF, the CSV reference and disturbance): a sweep never writes over them.
    """

    name: str
    source: str
    text: str
    base_dir: Path
    nominal: dict
    n: int
    parameters: tuple[Parameter, ...]
    samples: int
    seed: int
    controllers: tuple[str, ...]
    tolerance: dict[str, tuple[float, ...]]
    engine: str
    link_mass: tuple[float, ...]
    inputs: tuple[str, ...] = ()

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Sizes of the grids, in parameter order (empty without grids)."""
        return tuple(len(p.spec.grid) for p in self.parameters if p.is_grid)

    @property
    def grid_points(self) -> int:
        """Number of grid combinations (1 without grids)."""
        return int(np.prod(self.grid_shape)) if self.grid_shape else 1

    @property
    def total(self) -> int:
        """Number of samples: ``samples × grid_points``."""
        return self.samples * self.grid_points

    @property
    def parameter_keys(self) -> tuple[str, ...]:
        """The varied quantities' keys (column names), in order."""
        return tuple(p.key for p in self.parameters)

    @property
    def fingerprint(self) -> str:
        """A hash of everything that fixes the samples and their results (the nominal scenario, the
        varied quantities, the seed and :data:`STUDY_FORMAT`), not of ``samples``, ``tolerance``,
        ``controllers`` or ``engine``: more samples extend a study, a new tolerance re-judges it."""
        payload = {"format": STUDY_FORMAT, "nominal": self.nominal, "seed": self.seed,
                   "vary": [[p.key, p.spec.model_dump()] for p in self.parameters]}
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _domain_ok(spec: VarySpec, domain: Domain) -> str | None:
    """Why the values ``spec`` can take fall outside ``domain`` (``None`` if they do not)."""
    if domain == "any":
        return None
    if isinstance(spec, GridSpec):
        low = min(spec.grid)
    elif isinstance(spec, LognormalSpec):
        low = max(spec.low, 0.0)
        if low == 0.0:
            return None  # lognormal values are > 0
    else:
        low = spec.low
    if domain == "nonneg" and low < 0:
        return f"can take values below 0 (lowest {low:g}); values must be >= 0 (set low >= 0)"
    if domain == "positive" and low <= 0:
        return f"can take values <= 0 (lowest {low:g}); values must be > 0 (set low > 0)"
    return None


def _schema_error(exc: ValidationError, prefix: str) -> str:
    """The scenario schema's one-line message (:func:`~ladrc.scenario.load.format_validation_error`),
    its field path under ``prefix`` (e.g. ``sweep``)."""
    text = format_validation_error(exc, prefix)
    if not exc.errors()[0]["loc"]:  # a check of the whole table: the message alone
        return f"{prefix}: {text}"
    path, _, message = text.partition(": ")
    return f"{prefix}: {message}" if path == "scenario" else f"{prefix}.{path}: {message}"


def _parse_vary_spec(where: str, raw: object) -> VarySpec:
    if not isinstance(raw, dict):
        raise StudyError(f"{where}: expected a table such as {{ dist = \"uniform\", low = 0, high = 1 }} "
                         f"or {{ grid = [1, 2] }}, got {raw!r}")
    if "grid" in raw:
        model = GridSpec
    elif "dist" in raw:
        model = _DISTS.get(raw["dist"])
        if model is None:
            raise StudyError(f"{where}.dist: expected one of 'uniform', 'normal', 'lognormal', got {raw['dist']!r}")
    else:
        raise StudyError(f"{where}: give dist = \"uniform\" | \"normal\" | \"lognormal\", or grid = [...] "
                         f"(got keys {sorted(raw)})")
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise StudyError(_schema_error(exc, where)) from None


def _parse_parameter(key: str, raw: object, nominal: dict, n: int, link_mass: Sequence[float]) -> Parameter:
    where = f"sweep.vary.{json.dumps(key)}"
    spec = _parse_vary_spec(where, raw)
    m = _INDEX.match(key)
    path, joint = m.group("path"), (None if m.group("joint") is None else int(m.group("joint")))
    controllers: tuple[str, ...] = ()
    if path.startswith("robot.joints."):
        section, name = "joints", path[len("robot.joints."):]
        if name not in JOINT_KEYS:
            raise StudyError(f"{where}: unknown key robot.joints.{name!r} (can vary: {', '.join(JOINT_KEYS)})")
        per_joint_, domain = True, JOINT_KEYS[name]
    elif path.startswith("robot."):
        section, name = "robot", path[len("robot."):]
        if name not in ROBOT_KEYS:
            raise StudyError(f"{where}: unknown key robot.{name!r} (can vary: {', '.join(ROBOT_KEYS)}, "
                             f"robot.joints.{{{', '.join(JOINT_KEYS)}}})")
        per_joint_, domain = ROBOT_KEYS[name]
    elif path.startswith("controllers."):
        section = "controller"
        cname, _, name = path[len("controllers."):].rpartition(".")
        ctrls = nominal["controllers"]
        if cname == "*":
            controllers = tuple(c for c, d in ctrls.items() if name in controller_keys(d["type"]))
            if not controllers:
                raise StudyError(f"{where}: no controller of the scenario has the key {name!r}")
        elif cname in ctrls:
            controllers = (cname,)
            keys = controller_keys(ctrls[cname]["type"])
            if name not in keys:
                raise StudyError(f"{where}: unknown key {name!r} for a {ctrls[cname]['type']} controller "
                                 f"(can vary: {', '.join(keys)})")
        else:
            raise StudyError(f"{where}: no controller {cname!r} in the scenario (controllers: {', '.join(ctrls)})")
        per_joint_, domain = True, controller_keys(ctrls[controllers[0]]["type"])[name].domain
    elif path.startswith("sensors."):
        section, name = "sensors", path[len("sensors."):]
        if name not in SENSOR_KEYS:
            raise StudyError(f"{where}: unknown key sensors.{name!r} (can vary: {', '.join(SENSOR_KEYS)})")
        per_joint_, domain = False, SENSOR_KEYS[name]
    elif path.startswith("initial."):
        section, name = "initial", path[len("initial."):]
        if name not in INITIAL_KEYS:
            raise StudyError(f"{where}: unknown key initial.{name!r} (can vary: {', '.join(INITIAL_KEYS)})")
        per_joint_, domain = True, INITIAL_KEYS[name]
    else:
        raise StudyError(f"{where}: unknown quantity (vary robot.*, robot.joints.*, controllers.NAME.*, "
                         "controllers.*.*, sensors.noise_std or initial.*)")
    if joint is not None:
        if not per_joint_:
            raise StudyError(f"{where}: {path} is one number, not per joint: drop the [{joint}]")
        if not 1 <= joint <= n:
            raise StudyError(f"{where}: joint index {joint} out of range 1..{n}")
    param = Parameter(key, section, name, controllers, joint, spec)
    if spec.scale:
        nom = np.asarray(_nominal_value(param, nominal, link_mass), dtype=float)
        if joint is not None:
            nom = nom[joint - 1:joint]
        if not np.all(np.isfinite(nom)):
            raise StudyError(f"{where}: scale = true needs a finite nominal value, and the scenario has "
                             f"{nom.tolist()} (give absolute values instead)")
        if np.all(nom == 0):
            raise StudyError(f"{where}: scale = true on a nominal value of 0 has no effect (give absolute values)")
    _check_mass(spec, key)
    reason = _domain_ok(spec, domain)
    if reason is not None:
        what = "the factor" if spec.scale else "the value"
        raise StudyError(f"{where}: {what} {reason}")
    return param


def _nominal_value(p: Parameter, nominal: dict, link_mass: Sequence[float]) -> float | list[float]:
    """The nominal value a parameter changes (per joint: a list of n), ``inf`` where absent."""
    n = len(nominal["initial"]["q"])
    if p.section == "robot":
        if p.name == "link_mass":
            return list(link_mass)
        return nominal["robot"][p.name]
    if p.section == "joints":
        return nominal["robot"].get("joints", {}).get(p.name, [math.inf] * n)
    if p.section == "sensors":
        return nominal["sensors"][p.name]
    if p.section == "initial":
        return nominal["initial"][p.name]
    c = nominal["controllers"][p.controllers[0]]
    key = controller_keys(c["type"])[p.name]
    value = None if key.nominal is None else key.nominal(c, n)  # the type's own rule (LADRC: wo from wo_ratio)
    return c.get(p.name, [math.inf] * n) if value is None else value


# ----------------------------------------------------------------------------------------------
# Loading a study
# ----------------------------------------------------------------------------------------------

def builtin_study_names() -> list[str]:
    """Names of the studies shipped with the package."""
    folder = resources.files("ladrc.studies").joinpath("builtin")
    if not folder.is_dir():
        return []
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def builtin_study_text(name: str) -> str:
    """The TOML text of a built-in study."""
    if name not in builtin_study_names():
        raise StudyError(f"study: unknown built-in {name!r} (available: {', '.join(builtin_study_names())})")
    return resources.files("ladrc.studies").joinpath("builtin", f"{name}.toml").read_text()


#: The largest study or scenario file read (bytes).
MAX_FILE_BYTES = 16 * 1024 * 1024


def _read_text(p: Path, field: str) -> str:
    """The UTF-8 text of the regular file ``p`` (at most :data:`MAX_FILE_BYTES`); ``StudyError`` naming
    ``field`` and the file otherwise."""
    try:
        if not p.is_file():
            raise StudyError(f"{field}: {str(p)!r} is not a regular file")
        if p.stat().st_size > MAX_FILE_BYTES:
            raise StudyError(f"{field}: {str(p)!r} is larger than {MAX_FILE_BYTES // 2**20} MiB")
        return p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise StudyError(f"{field}: cannot read {str(p)!r} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise StudyError(f"{field}: {str(p)!r} is not UTF-8 text (byte {exc.start})") from None


def _deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _base_scenario(ref: str, base_dir: Path) -> tuple[dict, Path, str]:
    """The raw dict, folder and source of the scenario named by ``sweep.scenario``."""
    p = Path(ref)
    if not p.is_absolute():
        p = base_dir / p
    if p.suffix == ".toml" or p.exists():
        text = _read_text(p, "sweep.scenario")
        folder, source = p.resolve().parent, str(p)
    elif ref in builtin_names():
        text, folder, source = builtin_text(ref), Path.cwd(), f"builtin:{ref}"
    else:
        raise StudyError(f"sweep.scenario: no file {str(p)!r} and no built-in scenario {ref!r} "
                         f"(built-in: {', '.join(builtin_names())})")
    return parse_toml(text, source, StudyError), folder, source


def _input_files(source: str, scenario_source: str, nominal: dict) -> tuple[str, ...]:
    """The files a study reads: its file and its base scenario (unless built in), and the resolved
    scenario's URDF and CSV files."""
    files = [s for s in dict.fromkeys((source, scenario_source)) if not s.startswith("builtin:")]
    files += [nominal["robot"]["urdf"]] if "urdf" in nominal["robot"] else []
    files += [nominal[s]["file"] for s in ("reference", "disturbance") if "file" in nominal[s]]
    return tuple(files)


def study_from_text(text: str, source: str, base_dir: Path, *, controllers: Sequence[str] | None = None,
                    samples: int | None = None, engine: Engine | None = None) -> Study:
    """Parse and validate a study given as TOML text (see :func:`load_study`)."""
    data = parse_toml(text, source, StudyError)
    return study_from_data(data, text, source, base_dir, controllers=controllers, samples=samples, engine=engine)


def study_from_data(data: dict, text: str, source: str, base_dir: Path, *, controllers: Sequence[str] | None = None,
                    samples: int | None = None, engine: Engine | None = None) -> Study:
    """Validate a study given as a dict (parsed TOML); ``text`` is kept with the results."""
    data = copy.deepcopy(data)
    raw = data.pop("sweep", None)
    if raw is None:
        raise StudyError(f"{source}: sweep: field required (a study file is a scenario plus a [sweep] table)")
    if not isinstance(raw, dict):
        raise StudyError(f"{source}: sweep: expected a table, got {raw!r}")
    raw = dict(raw)
    vary_raw = raw.pop("vary", None)
    try:
        spec = SweepSpec.model_validate(raw)
    except ValidationError as exc:
        raise StudyError(f"{source}: {_schema_error(exc, 'sweep')}") from None
    if not isinstance(vary_raw, dict) or not vary_raw:
        raise StudyError(f"{source}: sweep.vary: field required (a table of the quantities to vary)")
    for name in spec.tolerance:
        if name not in METRIC_NAMES:
            raise StudyError(f"{source}: sweep.tolerance.{name}: unknown metric (metrics: {', '.join(METRIC_NAMES)})")
    scenario_source, folder = source, base_dir
    if spec.scenario is not None:
        base, folder, scenario_source = _base_scenario(spec.scenario, base_dir)
        data = _deep_merge(base, data)
    setup = build(LoadedScenario(parse_scenario(data, scenario_source), folder, scenario_source))
    nominal = setup.resolved()
    n = setup.n
    link_mass = tuple(float(setup.plant.rigid_equivalent.urdf_model.inertias[j + 1].mass) for j in range(n))
    chosen = list(controllers) if controllers else (spec.controllers or list(nominal["controllers"]))
    for c in chosen:
        if c not in nominal["controllers"]:
            raise StudyError(f"{source}: sweep.controllers: no controller {c!r} in the scenario "
                             f"(controllers: {', '.join(nominal['controllers'])})")
    try:
        params = tuple(_parse_parameter(k, v, nominal, n, link_mass) for k, v in vary_raw.items())
        tolerance = {k: tuple(per_joint(v, n, f"sweep.tolerance.{k}", nonnegative=True, allow_inf=True).tolist())
                     for k, v in spec.tolerance.items()}
    except ScenarioError as exc:
        raise StudyError(f"{source}: {exc}") from None
    for p in params:
        if p.name == "link_mass" and any(link_mass[j] <= 0 for j in _joints(p, n)):
            raise StudyError(f"{source}: sweep.vary.{json.dumps(p.key)}: the nominal link has no mass to vary")
    study = Study(name=nominal["name"], source=source, text=text, base_dir=Path(folder), nominal=nominal, n=n,
                  parameters=params, samples=spec.samples if samples is None else int(samples), seed=spec.seed,
                  controllers=tuple(dict.fromkeys(chosen)), tolerance=tolerance,
                  engine=spec.engine if engine is None else engine, link_mass=link_mass,
                  inputs=_input_files(source, scenario_source, nominal))
    key = "sweep.samples" if samples is None else "--samples"
    if not 1 <= study.samples <= MAX_STUDY_SAMPLES:
        raise StudyError(f"{source}: {key}: expected an integer from 1 to {MAX_STUDY_SAMPLES}, got {study.samples}")
    if study.total > MAX_STUDY_SAMPLES:
        raise StudyError(f"{source}: {key}: {study.samples} draws × {study.grid_points} grid points = {study.total} "
                         f"samples, more than the limit {MAX_STUDY_SAMPLES}")
    try:  # a sample that cannot even be built is an input error, not 1000 recorded failures
        build_sample(study, sample_table(study, [0])[0])
    except ScenarioError as exc:
        raise StudyError(f"{source}: sweep.vary: sample 0 does not build ({exc})") from None
    return study


def load_study(spec: str | Path, *, controllers: Sequence[str] | None = None, samples: int | None = None,
               engine: Engine | None = None) -> Study:
    """Load and validate a study file, or a built-in study by name.

    Parameters
    ----------
    spec : str or Path
        A ``.toml`` path, or a built-in name such as ``"paper-tracking-robustness"``.
    controllers : sequence of str, optional
        Run only these controllers (overrides ``sweep.controllers``).
    samples : int, optional
        Overrides ``sweep.samples`` (the first draws are the same: a larger count extends a study).
    engine : {"auto", "compiled", "pinocchio"}, optional
        Overrides ``sweep.engine``.

    Raises
    ------
    StudyError, ScenarioError, RobotModelError
        One-line messages naming the field and the value.
    """
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        text = _read_text(p, "study")
        return study_from_text(text, str(p), p.resolve().parent, controllers=controllers, samples=samples,
                               engine=engine)
    if str(spec) not in builtin_study_names():
        raise StudyError(f"study: no file {str(spec)!r} and no built-in study of that name "
                         f"(built-in: {', '.join(builtin_study_names())})")
    folder = Path(str(resources.files("ladrc.studies").joinpath("builtin")))
    return study_from_text(builtin_study_text(str(spec)), f"builtin:{spec}", folder, controllers=controllers,
                           samples=samples, engine=engine)


# ----------------------------------------------------------------------------------------------
# Samples
# ----------------------------------------------------------------------------------------------

def _stream(seed: int, key: str, count: int) -> np.ndarray:
    """``count`` uniform numbers in [0, 1) of one quantity's own stream.

    Each quantity draws from a generator seeded by ``(seed, crc32(key))``: adding or
    removing another quantity does not change its values, and a larger ``count``
    extends the sequence (the first values stay the same).
    """
    return np.random.default_rng([seed & 0xFFFFFFFFFFFFFFFF, zlib.crc32(key.encode())]).random(count)


def _inverse_cdf(spec: VarySpec, u: np.ndarray) -> np.ndarray:
    from scipy.special import ndtr, ndtri

    if isinstance(spec, UniformSpec):
        return spec.low + u * (spec.high - spec.low)
    if isinstance(spec, NormalSpec):
        mu, sd, lo, hi = spec.mean, spec.std, spec.low, spec.high
        x = lambda z: mu + sd * z  # noqa: E731
    else:
        mu, sd = math.log(spec.median), spec.sigma
        lo = math.log(spec.low) if spec.low > 0 else -math.inf
        hi = math.log(spec.high) if math.isfinite(spec.high) else math.inf
        x = lambda z: np.exp(mu + sd * z)  # noqa: E731
    a, b = float(ndtr((lo - mu) / sd)), float(ndtr((hi - mu) / sd))
    z = ndtri(a + u * (b - a))
    return np.clip(x(z), spec.low, spec.high)


def _check_mass(spec: VarySpec, key: str) -> None:
    if isinstance(spec, (NormalSpec, LognormalSpec)):
        from scipy.special import ndtr

        if isinstance(spec, NormalSpec):
            mu, sd, lo, hi = spec.mean, spec.std, spec.low, spec.high
        else:
            mu, sd = math.log(spec.median), spec.sigma
            lo = math.log(spec.low) if spec.low > 0 else -math.inf
            hi = math.log(spec.high) if math.isfinite(spec.high) else math.inf
        if float(ndtr((hi - mu) / sd) - ndtr((lo - mu) / sd)) < 1e-9:
            raise StudyError(f"sweep.vary.{json.dumps(key)}: the bounds [{spec.low:g}, {spec.high:g}] hold almost "
                             "no probability of this distribution")


def sample_table(study: Study, samples: Sequence[int] | np.ndarray | None = None) -> np.ndarray:
    """The varied values of some samples (default: all), deterministic in the study and its seed.

    Sample ``s`` is draw ``s // G`` at grid combination ``s % G`` (``G =``
    :attr:`Study.grid_points`; grids in ``[sweep.vary]`` order, the last one varying
    fastest), so every gain of a grid sees the same plants (common random numbers).

    Parameters
    ----------
    samples : sequence of int, optional
        Sample indices in ``0 .. study.total - 1``.

    Returns
    -------
    ndarray, shape (len(samples), len(study.parameters))
        The values as written in the study (a factor where ``scale = true``).
    """
    idx = np.arange(study.total) if samples is None else np.asarray(samples, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < 0 or idx.max() >= study.total):
        raise IndexError(f"sample index out of range 0..{study.total - 1}")
    G = study.grid_points
    draw, grid = idx // G, idx % G
    grid_idx = np.unravel_index(grid, study.grid_shape) if study.grid_shape else ()
    count = int(draw.max()) + 1 if idx.size else 0
    out = np.empty((idx.size, len(study.parameters)))
    g = 0
    for k, p in enumerate(study.parameters):
        if p.is_grid:
            out[:, k] = np.asarray(p.spec.grid)[grid_idx[g]]
            g += 1
        else:
            out[:, k] = _inverse_cdf(p.spec, _stream(study.seed, p.key, count))[draw]
    return out


def _joints(p: Parameter, n: int) -> list[int]:
    return list(range(n)) if p.joint is None else [p.joint - 1]


def _set(vec: list, p: Parameter, nominal_vec: Sequence[float], value: float) -> list:
    out = list(vec)
    for j in _joints(p, len(out)):
        out[j] = float(nominal_vec[j] * value if p.scale else value)
    return out


def variant(study: Study, values: Sequence[float]) -> tuple[dict, np.ndarray | None]:
    """The resolved scenario dict of one sample, and its link masses.

    Parameters
    ----------
    values : sequence of float, length len(study.parameters)

    Returns
    -------
    scenario : dict
        A copy of :attr:`Study.nominal` with the sample's values applied.
    link_mass : ndarray, shape (n,), kg, or None
        The links' masses when ``robot.link_mass`` is varied (applied by :func:`build_sample`).
    """
    d = copy.deepcopy(study.nominal)
    nom = study.nominal
    n = study.n
    link_mass = None
    for p, value in zip(study.parameters, values):
        value = float(value)
        if p.section == "robot":
            if p.name == "payload_mass":
                d["robot"]["payload_mass"] = nom["robot"]["payload_mass"] * value if p.scale else value
            elif p.name == "viscous_friction":
                d["robot"]["viscous_friction"] = _set(d["robot"]["viscous_friction"], p,
                                                      nom["robot"]["viscous_friction"], value)
            else:  # link_mass
                base = list(study.link_mass) if link_mass is None else link_mass.tolist()
                link_mass = np.array(_set(base, p, study.link_mass, value))
        elif p.section == "joints":
            joints = d["robot"].setdefault("joints", {})
            nominal_vec = _nominal_value(p, nom, study.link_mass)
            joints[p.name] = _set(joints.get(p.name, [math.inf] * n), p, nominal_vec, value)
        elif p.section == "sensors":
            d["sensors"][p.name] = nom["sensors"][p.name] * value if p.scale else value
        elif p.section == "initial":
            d["initial"][p.name] = _set(d["initial"][p.name], p, nom["initial"][p.name], value)
        else:
            for cname in p.controllers:
                c = d["controllers"][cname]
                nc = nom["controllers"][cname]
                key = controller_keys(c["type"])[p.name]
                if key.resolved is not None:  # a factor on a resolved field (b0_scale on b0)
                    c[key.resolved] = list(c[key.resolved])
                    for j in _joints(p, n):
                        c[key.resolved][j] = float(nc[key.resolved][j] * value)
                    continue
                sub = dataclasses.replace(p, controllers=(cname,))
                nominal_vec = _nominal_value(sub, nom, study.link_mass)
                if key.prepare is not None:
                    key.prepare(c, nc, n)
                c[p.name] = _set(c.get(p.name, [math.inf] * n), p, nominal_vec, value)
    return d, link_mass


def _with_link_masses(setup: Setup, masses: np.ndarray) -> Setup:
    """The setup with each link's mass (and its rotational inertia, in proportion) replaced.

    The centre of mass and the shape of each inertia tensor are kept; the payload
    and the drives are those of ``setup``. ``setup.b0`` is unchanged (the design model).
    """
    import pinocchio as pin

    from ..simulation import Plant

    ref = setup.plant.rigid_equivalent
    model = pin.Model(ref.urdf_model)
    for j, mass in enumerate(masses):
        inertia = model.inertias[j + 1]
        factor = float(mass) / inertia.mass
        model.inertias[j + 1] = pin.Inertia(float(mass), np.array(inertia.lever), np.array(inertia.inertia) * factor)
    links = dataclasses.replace(ref, urdf_model=model, armature=None)  # joints, limits and payload kept
    plant = Plant(links, setup.plant.drives)
    return dataclasses.replace(setup, plant=plant, robot=plant.rigid_equivalent)


def build_sample(study: Study, values: Sequence[float]) -> Setup:
    """The :class:`~ladrc.scenario.Setup` of one sample (controllers with the nominal ``b0``).

    Raises
    ------
    ScenarioError, RobotModelError
        The sample's values do not make a valid scenario.
    """
    d, masses = variant(study, values)
    setup = build(LoadedScenario(parse_scenario(d, f"{study.source} (sample)"), study.base_dir, study.source))
    return setup if masses is None else _with_link_masses(setup, masses)


# ----------------------------------------------------------------------------------------------
# Running samples (the function a worker calls)
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SampleOutcome:
    """One controller's result on one sample.

    Attributes
    ----------
    sample : int
    values : tuple of float
        The varied values, in parameter order.
    controller : str
    status : {"ok", "diverged", "error"}
        ``"error"``: building or running the sample raised (see ``message``).
    message : str or None
        The divergence message (time and joint) or the exception, else ``None``.
    metrics : ndarray, shape (len(METRIC_NAMES), n)
        :func:`~ladrc.analysis.compute_metrics` per joint, ``nan`` where undefined,
        diverged or failed.
    """

    sample: int
    values: tuple[float, ...]
    controller: str
    status: str
    message: str | None
    metrics: np.ndarray


def engine_runner(engine: str) -> tuple[Callable[[Setup, str], SimulationResult], str]:
    """How to run one controller of a setup, and the engine's name.

    ``"auto"`` and ``"compiled"`` call :func:`~ladrc.scenario.run_setup` with
    ``engine="compiled"`` (which runs on the Pinocchio path a controller the compiled
    engine does not support); ``"pinocchio"`` with ``engine="pinocchio"``.

    Returns
    -------
    run : callable
        ``run(setup, controller_name) -> SimulationResult``; a divergence is returned
        in ``result.diverged``, never raised.
    name : str
        ``"compiled"`` or ``"pinocchio"``.
    """
    if engine not in ("auto", "compiled", "pinocchio"):
        raise StudyError(f"engine: expected one of 'auto', 'compiled', 'pinocchio', got {engine!r}")
    name = "pinocchio" if engine == "pinocchio" else "compiled"

    def run(setup: Setup, c: str) -> SimulationResult:
        return run_setup(setup, controllers=[c], on_divergence="return", engine=name)[c]

    return run, name


def _run_sample(study: Study, sample: int, values: Sequence[float],
                run: Callable[[Setup, str], SimulationResult]) -> list[SampleOutcome]:
    """Every selected controller on one sample; exceptions and divergences are recorded, never raised."""
    vals = tuple(float(v) for v in values)
    nan = np.full((len(METRIC_NAMES), study.n), np.nan)
    try:
        setup = build_sample(study, vals)
    except Exception as exc:  # noqa: BLE001 - a failing sample is data
        msg = f"{type(exc).__name__}: {exc}"
        return [SampleOutcome(sample, vals, c, "error", msg, nan.copy()) for c in study.controllers]
    out = []
    for c in study.controllers:
        try:
            result = run(setup, c)
        except Exception as exc:  # noqa: BLE001
            out.append(SampleOutcome(sample, vals, c, "error", f"{type(exc).__name__}: {exc}", nan.copy()))
            continue
        if result.diverged:
            out.append(SampleOutcome(sample, vals, c, "diverged", str(result.diverged), nan.copy()))
            continue
        m = compute_metrics(result)
        out.append(SampleOutcome(sample, vals, c, "ok", None,
                                 np.array([getattr(m, k) for k in METRIC_NAMES], dtype=float)))
    return out


def run_samples(study: Study, samples: Sequence[int], values: np.ndarray | None = None) -> list[SampleOutcome]:
    """Run a chunk of samples (the task a Dask worker runs).

    Parameters
    ----------
    study : Study
    samples : sequence of int
    values : ndarray, shape (len(samples), len(study.parameters)), optional
        Their values (default: :func:`sample_table`).

    Returns
    -------
    list of SampleOutcome
        One per sample and selected controller, in order.
    """
    values = sample_table(study, samples) if values is None else np.asarray(values, dtype=float)
    run, _ = engine_runner(study.engine)
    out: list[SampleOutcome] = []
    for s, v in zip(samples, values):
        out.extend(_run_sample(study, int(s), v, run))
    return out
