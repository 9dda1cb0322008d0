"""How much of the arm's model LADRC needs on the bare paper arm, and how it holds up when that model is wrong.

On ``paper-tracking-bare`` (the paper's tracking case on the Table-1 links without drive
inertia) the study runs the scenario's controllers as they are (the three laws:
``model = "none"``, ``"gravity"``, ``"inverse-dynamics"`` with and without feed-forward, and the
PID), the two decentralized laws again with ``b0 = "scheduled"``, and the model-aware laws with
a model that is wrong in a stated way:

* ``payload``: a payload at the tool point that the controller does not know (the simulated
  plant carries it, the controller's nominal model never does: ``Setup.nominal_model``);
* ``model_mass_scale``: every link's mass and inertia in the controller's model times 0.7 or 1.3
  (the plant unchanged).

Every variant is a copy of the resolved scenario (:meth:`ladrc.scenario.Setup.resolved`, ``b0``
fixed on the nominal plant) with one key changed, as in :mod:`.robustness`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import rms_error
from ..scenario import build, load_scenario, parse_scenario, run_setup
from ..scenario.load import LoadedScenario
from ..simulation import SimulationResult

#: The study's scenario.
SCENARIO = "paper-tracking-bare"
#: The model-aware controllers of :data:`SCENARIO` whose model is made wrong.
MODEL_AWARE = ("LADRC-ID", "LADRC-ID-FF")
#: The decentralized controllers rerun with ``b0 = "scheduled"``.
DECENTRALIZED = ("LADRC", "LADRC-G")
#: The payload the controller does not know, kg at the tool point.
PAYLOAD = 2.0
#: The model errors: ``model_mass_scale`` values.
MASS_SCALES = (0.7, 1.3)


@dataclass(frozen=True)
class ModelCase:
    """One run of the study.

    Attributes
    ----------
    controller : str
        The scenario's controller name.
    variant : str
        ``"nominal"``, ``"b0 scheduled"``, ``"payload 2 kg"``, ``"model_mass_scale 0.7"``, ...
    rms_error : ndarray, shape (n,), rad
        Over the samples simulated (before a divergence).
    diverged_time : float or None, s
    diverged_joint : int or None
        1-based.
    result : SimulationResult
    """

    controller: str
    variant: str
    rms_error: np.ndarray
    diverged_time: float | None
    diverged_joint: int | None
    result: SimulationResult

    @property
    def total(self) -> float:
        """Σ rms_error over the joints (rad); ``inf`` for a diverged run."""
        return float(np.sum(self.rms_error)) if self.diverged_time is None else float("inf")


@dataclass(frozen=True)
class ModelStudy:
    """The study's runs, in the order they were made.

    Attributes
    ----------
    scenario : str
    duration : float, s
    cases : tuple of ModelCase
    """

    scenario: str
    duration: float
    cases: tuple[ModelCase, ...]

    def case(self, controller: str, variant: str = "nominal") -> ModelCase:
        """The run of ``controller`` in ``variant``.

        Raises
        ------
        KeyError
            No such run.
        """
        for c in self.cases:
            if c.controller == controller and c.variant == variant:
                return c
        raise KeyError(f"no run of {controller!r} in variant {variant!r}")

    def ratio(self, controller: str, variant: str) -> float:
        """Σ rms_error of ``variant`` over the nominal one (``inf`` if the variant diverged)."""
        return self.case(controller, variant).total / self.case(controller).total

    @property
    def variants(self) -> list[str]:
        """The variants, in order, without repeats."""
        return list(dict.fromkeys(c.variant for c in self.cases))


def _variants(nominal: dict) -> list[tuple[str, dict]]:
    """(label, resolved scenario dict) for every variant, each holding only the controllers it runs."""
    out = [("nominal", copy.deepcopy(nominal))]
    d = copy.deepcopy(nominal)
    d["controllers"] = {k: v for k, v in d["controllers"].items() if k in DECENTRALIZED}
    for spec in d["controllers"].values():
        spec["b0"] = "scheduled"
    out.append(("b0 scheduled", d))
    aware = {k: v for k, v in nominal["controllers"].items() if k in MODEL_AWARE}
    d = copy.deepcopy(nominal)
    d["controllers"] = copy.deepcopy(aware)
    d["robot"]["payload_mass"] = PAYLOAD
    out.append((f"payload {PAYLOAD:g} kg", d))
    for scale in MASS_SCALES:
        d = copy.deepcopy(nominal)
        d["controllers"] = copy.deepcopy(aware)
        for spec in d["controllers"].values():
            spec["model_mass_scale"] = float(scale)
        out.append((f"model_mass_scale {scale:g}", d))
    return out


def run_model_study(scenario: str = SCENARIO, *, duration: float | None = None, engine: str = "compiled",
                    progress: Callable[[str, float], None] | None = None) -> ModelStudy:
    """Run every variant of the study.

    Parameters
    ----------
    scenario : str
        A built-in name or a path with the controllers :data:`MODEL_AWARE` and
        :data:`DECENTRALIZED` (default :data:`SCENARIO`).
    duration : float, s, optional
        Length of each run (default: the scenario's, 20 s).
    engine : {"compiled", "pinocchio"}
        Passed to :func:`ladrc.scenario.run_setup`.
    progress : callable, optional
        ``progress(label, fraction)``.
    """
    loaded = load_scenario(scenario)
    nominal = build(loaded).resolved()
    if duration is not None:
        nominal["duration"] = float(duration)
    cases: list[ModelCase] = []
    variants = _variants(nominal)
    for i, (label, d) in enumerate(variants):
        if progress is not None:
            progress(label, i / len(variants))
        setup = build(LoadedScenario(parse_scenario(d, f"model-study:{label}"), Path(loaded.base_dir),
                                     loaded.source))
        for name, r in run_setup(setup, engine=engine).items():
            cases.append(ModelCase(name, label, rms_error(r), r.diverged_time, r.diverged_joint, r))
    return ModelStudy(loaded.scenario.name, float(nominal["duration"]), tuple(cases))
