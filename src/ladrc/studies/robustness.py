"""How tracking degrades when the real plant departs from the nominal one.

The controllers keep the nominal design (gains and the nominal ``b0``, resolved
once on the nominal plant); only the simulated plant changes: a payload at the
tool point, scaled friction, or flexible joints of finite stiffness.

By default the drives get the URDF's effort limits and a torque-rate limit
(:data:`STUDY_RATE_LIMIT`): a flexible joint driven with the unlimited torques
that the paper's gains ask for at start-up (of the order of 1e4–1e5 N·m) spins
its bare rotor past any sane speed within milliseconds, which says nothing about
robustness.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..analysis import rms_error
from ..scenario import build, load_scenario, parse_scenario, run_setup
from ..scenario.load import LoadedScenario

#: The plant changes of the default study: (parameter, values). ``inf`` stiffness = rigid (nominal).
DEFAULT_VARIATIONS: dict[str, tuple[float, ...]] = {
    "payload_mass": (0.0, 1.0, 2.0, 5.0),          # kg at the tool point
    "friction_scale": (0.5, 1.0, 2.0, 4.0),        # × nominal viscous friction
    "stiffness": (1e4, 3e4, 1e5, math.inf),        # N·m/rad, every joint (damping 20 N·m·s/rad)
}

#: Transmission damping used with the stiffness variations, N·m·s/rad.
STUDY_DAMPING = 20.0

#: Torque-rate limit added to the nominal scenario when ``limits=True``, N·m/s.
STUDY_RATE_LIMIT = 1e4


@dataclass(frozen=True)
class RobustnessPoint:
    """One plant variant and each controller's summed rms_error (``nan``: diverged).

    Attributes
    ----------
    parameter : str
    value : float
    rms_error_sum : dict of str to float, rad
    diverged : dict of str to str or None
    """

    parameter: str
    value: float
    rms_error_sum: dict[str, float]
    diverged: dict[str, str | None]


@dataclass
class RobustnessStudy:
    """All points of a study, with the scenario they came from."""

    scenario: str
    duration: float
    controllers: tuple[str, ...]
    limits: bool = True
    points: list[RobustnessPoint] = field(default_factory=list)

    def series(self, parameter: str, controller: str) -> tuple[np.ndarray, np.ndarray]:
        """Values and summed rms_error (rad, ``nan`` where diverged) of one parameter's sweep."""
        pts = [p for p in self.points if p.parameter == parameter]
        return (np.array([p.value for p in pts]), np.array([p.rms_error_sum[controller] for p in pts]))

    @property
    def parameters(self) -> list[str]:
        """The varied parameters, in order."""
        return list(dict.fromkeys(p.parameter for p in self.points))


def robustness_variants(resolved: dict, parameter: str, value: float) -> dict:
    """A copy of a resolved scenario dict with the plant changed (controllers untouched).

    Parameters
    ----------
    resolved : dict
        :meth:`ladrc.scenario.Setup.resolved` of the nominal scenario (``b0`` fixed).
    parameter : {"payload_mass", "friction_scale", "stiffness"}
    value : float
    """
    d = copy.deepcopy(resolved)
    rob = d["robot"]
    if parameter == "payload_mass":
        rob["payload_mass"] = float(value)
    elif parameter == "friction_scale":
        rob["viscous_friction"] = [float(value) * x for x in rob["viscous_friction"]]
        joints = rob.get("joints", {})
        for key in ("coulomb_friction", "stribeck_friction"):
            if key in joints:
                joints[key] = [float(value) * x for x in joints[key]]
    elif parameter == "stiffness":
        joints = rob.setdefault("joints", {})
        if math.isinf(value):
            joints.pop("stiffness", None)
        else:
            joints["stiffness"] = float(value)
            joints["damping"] = STUDY_DAMPING
            if not any(x > 0 for x in np.atleast_1d(joints.get("motor_inertia", 0.0))):
                raise ValueError("stiffness variations need motor_inertia in the nominal scenario")
    else:
        raise ValueError(f"unknown robustness parameter {parameter!r}")
    return d


def run_robustness(scenario: str = "paper-tracking", *, duration: float = 10.0,
                   controllers: tuple[str, ...] = ("LADRC", "PID"),
                   variations: dict[str, tuple[float, ...]] | None = None, limits: bool = True,
                   engine: str = "pinocchio",
                   progress: Callable[[str, float], None] | None = None) -> RobustnessStudy:
    """Run every plant variant with the nominal controllers.

    Parameters
    ----------
    scenario : str
        A built-in name or a path; its controllers named in ``controllers`` are used.
    duration : float, s
        Length of each run (shorter than the scenario's to keep the study quick).
    variations : dict, optional
        Parameter to values (default :data:`DEFAULT_VARIATIONS`).
    engine : {"pinocchio", "compiled"}
        Passed to :func:`ladrc.scenario.run_setup`.
    limits : bool
        Give the nominal drives the URDF's effort limits and :data:`STUDY_RATE_LIMIT`
        (unless the scenario sets its own limits).
    progress : callable, optional
        ``progress(label, fraction)``.
    """
    variations = DEFAULT_VARIATIONS if variations is None else variations
    loaded = load_scenario(scenario)
    if limits:
        data = loaded.scenario.model_dump(exclude_none=True)
        joints = data["robot"].setdefault("joints", {})
        joints.setdefault("torque_limit", "urdf")
        joints.setdefault("torque_rate_limit", STUDY_RATE_LIMIT)
        loaded = LoadedScenario(parse_scenario(data, loaded.source), loaded.base_dir, loaded.source)
    nominal = build(loaded).resolved()
    nominal["duration"] = float(duration)
    nominal["controllers"] = {k: v for k, v in nominal["controllers"].items() if k in controllers}
    study = RobustnessStudy(loaded.scenario.name, float(duration), tuple(nominal["controllers"]), limits)
    cases = [(p, v) for p, values in variations.items() for v in values]
    cache: dict[str, RobustnessPoint] = {}
    for i, (param, value) in enumerate(cases):
        if progress is not None:
            progress(f"{param}={value:g}", i / len(cases))
        variant = robustness_variants(nominal, param, value)
        key = repr(variant)
        if key not in cache:
            setup = build(LoadedScenario(parse_scenario(variant, f"robustness:{param}={value:g}"),
                                         Path(loaded.base_dir), loaded.source))
            results = run_setup(setup, engine=engine)
            cache[key] = RobustnessPoint(param, float(value), {
                name: (math.nan if r.diverged else float(np.sum(rms_error(r))))
                for name, r in results.items()}, {name: r.diverged for name, r in results.items()})
        hit = cache[key]
        study.points.append(RobustnessPoint(param, float(value), hit.rms_error_sum, hit.diverged))
    if progress is not None:
        progress("done", 1.0)
    return study
