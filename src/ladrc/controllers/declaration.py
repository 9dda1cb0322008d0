"""What a controller type declares about itself, once, in its own module.

A controller type (``controllers/ladrc.py``, ``controllers/pid.py``) ends with one
:class:`ControllerType`; :mod:`.registry` lists them. Every tool reads the declaration instead of
testing the type: the scenario schema's ``[controllers.NAME]`` union (:attr:`ControllerType.spec`),
the simulators' logs (:attr:`~ControllerType.logs`), the sweep's keys
(:attr:`~ControllerType.sweep_keys`), ``tune``'s search space (:attr:`~ControllerType.tunables`,
:attr:`~ControllerType.tuning`), the reports' labels (:attr:`~ControllerType.label`) and the run
budget (:meth:`~ControllerType.log_columns`). ``docs/controllers.md`` ("Adding a controller type")
walks through one.

The contract of the type's class (``cls``): ``from_spec(spec, n, sample_time, *, b0, torque_limit,
torque_rate_limit, where, nominal=None)``, ``reset(q0, v0)``, ``update(t, q, q_ref, v_ref, a_ref)``,
and the attributes ``n``, ``sample_time``, ``params`` (rows :attr:`~ControllerType.param_rows`),
``working_params`` (the array the sample function reads now: ``params`` or a working copy),
``_state`` (rows :attr:`~ControllerType.state_rows`), ``limits``, ``limits_array``, ``tau_cmd``,
``model`` (one of :data:`MODEL_TERMS`) and ``nominal`` (the model it knows, or ``None``); with
``"z"`` in its logs also ``z`` and ``b0``, with ``"tau_model"`` also ``tau_model``.

This module imports nothing of the package: a type's module imports it, and :mod:`.registry`
imports the types.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

#: The model terms a controller may need from its nominal model of the arm, each computed by the
#: drivers at the measured ``q``: none, gravity (with viscous friction) or the whole inverse dynamics
#: (``docs/controllers.md``, "Three laws").
ModelTerms = Literal["none", "gravity", "inverse-dynamics"]
MODEL_TERMS: tuple[str, ...] = ("none", "gravity", "inverse-dynamics")
#: Their codes in a parameter row (:attr:`ModelStages.mode`): the index in :data:`MODEL_TERMS`.
MODEL_NONE, MODEL_GRAVITY, MODEL_INVERSE_DYNAMICS = range(3)
#: What a type may log besides ``q_ref, q, v, tau`` (and ``tau_cmd`` under limits): ``"z"`` the
#: observer's states (shape (3, n) per row: ``z1..z3``), ``"f"`` the true total disturbance its ``z3``
#: estimates (:attr:`ControllerType.total_disturbance`), ``"b0"`` the nominal input gain (once per
#: run), ``"tau_model"`` the model torque (when its ``model`` is not ``"none"``).
LOGGABLE: tuple[str, ...] = ("z", "f", "b0", "tau_model")
#: Numbers per joint in a logged row, by log (``b0`` is not per row).
LOG_WIDTH: Mapping[str, int] = {"z": 3, "f": 1, "b0": 0, "tau_model": 1}
#: How a varied or tuned quantity may range: any real, >= 0, > 0.
Domain = Literal["any", "nonneg", "positive"]
#: How ``tune`` steps a parameter: by factors (``log``) or by increments (``linear``).
Scale = Literal["log", "linear"]


@dataclass(frozen=True)
class Tunable:
    """One per-joint parameter ``tune`` searches.

    Attributes
    ----------
    name : str
        The key in the tuned parameter set (a field of the type's table, or a factor on one such as
        ``b0_scale``).
    unit : str
    scale : {"log", "linear"}
    low, high : float
        Hard bounds.
    span : float or None
        Bounds relative to the start: ``[ref / span, ref · span]`` (within ``low, high``), ``ref`` the
        scenario's value (its :attr:`TuneHooks.fallback` where that is 0); with ``around_seed`` the range
        covers both the scenario's value and the model-based seed's.
    around_seed : bool
    sampled : bool
        Part of the product that is the type's fastest rate, rad/s (LADRC: ``ω_o = wc · wo_ratio``),
        bounded by ``ω_o h <= max_wo_h``.
    sensor_step : {"none", "error", "rate"}
        A gain on the measured error (``"error"``: one encoder step ``q_step`` of error commands
        ``gain · q_step``) or on its rate (``"rate"``: one step over one sample commands
        ``gain · q_step / h``); ``tune`` bounds that torque by a share of the torque limit
        (docs/tuning.md, "What the sensor and the actuator allow").
    """

    name: str
    unit: str
    scale: Scale = "log"
    low: float = 0.0
    high: float = math.inf
    span: float | None = None
    around_seed: bool = False
    sampled: bool = False
    sensor_step: Literal["none", "error", "rate"] = "none"


@dataclass(frozen=True)
class TuneHooks:
    """What ``tune`` cannot read from :class:`Tunable` alone, as functions of the type.

    Attributes
    ----------
    parameters : callable
        ``parameters(spec) -> tuple of str``: the tuned :class:`Tunable` names for this table.
    start : callable
        ``start(controller) -> dict``: the built controller's own values, each shape (n,).
    apply : callable
        ``apply(spec, params) -> (update, b0_factor)``: the table's fields to replace (a dict for
        ``spec.model_copy``) and a factor on the resolved ``b0`` (shape (n,), or ``None``).
    seed : callable
        ``seed(spec, d, b0_model_over_b0, w) -> dict``: model-based starting values for a loop of natural
        frequency ``w`` (rad/s) from the inertia diagonal ``d = diag D(q0)`` (kg·m², shape (n,)) and the
        ratio of the model's ``b0`` to the scenario's (``None`` for a type without ``b0``).
    fallback : callable
        ``fallback(name, j, params) -> float``: a starting value for a parameter that is 0.
    """

    parameters: Callable
    start: Callable
    apply: Callable
    seed: Callable
    fallback: Callable


@dataclass(frozen=True)
class SweepKey:
    """One ``controllers.NAME.KEY`` a sweep may vary (per joint).

    Attributes
    ----------
    domain : {"any", "nonneg", "positive"}
    nominal : callable or None
        ``nominal(table, n) -> list of float or None``: the nominal value when the table does not hold
        the key itself (e.g. ``wo`` from ``wo_ratio · wc``); ``None`` (or returning ``None``): the
        table's value, else ``inf``.
    prepare : callable or None
        ``prepare(table, nominal_table, n)``: rewrite the sample's table before the value is set (e.g.
        ``wo`` replaced by the ``wo_ratio`` it implies when ``wo_ratio`` is varied).
    resolved : str or None
        The key is a factor on this resolved field of the table instead (``b0_scale`` on ``b0``).
    """

    domain: Domain
    nominal: Callable | None = None
    prepare: Callable | None = None
    resolved: str | None = None


@dataclass(frozen=True)
class ModelStages:
    """The stages of a type's model-aware step, for a controller that carries its nominal model.

    The drivers run them in one sequence written once, :func:`ladrc.compiled.model_step.model_step`
    (the single-run kernel and the C export; the Python class runs its own ``update``): ``observe``;
    where the parameter row ``scheduled`` is not 0, ``D̂(q)`` at the measurement and ``schedule``; where
    the parameter row ``mode`` is not ``MODEL_NONE``, the model terms at the measurement and the state
    row ``velocity`` (``k = Ĝ(q) + F̂_v v`` with ``MODEL_GRAVITY``, ``k = n̂(q, v) + F̂_v v`` and
    ``D = D̂(q)`` with ``MODEL_INVERSE_DYNAMICS``); then ``law``. All three are Numba-subset functions.

    Attributes
    ----------
    observe : callable
        ``observe(par, h, state, started, y)``: the step before the model terms.
    law : callable
        ``law(par, limits, limited, h, state, q_ref, v_ref, a_ref, k, D, tau, tau_cmd)``: the law with the
        model torque ``k`` (n,), N·m, and ``D̂(q)`` (n, n), kg·m².
    schedule : callable
        ``schedule(par, h, D, scratch)``: the gains from ``D̂(q)`` into ``par`` (``scratch``: (n + 1, n)): an
        input gain ``b0_j = [D̂(q)⁻¹]_jj`` that divides the law's command (what ``analyze`` linearizes,
        ``analysis/probe.py``: the schedule run once at the operating point, and its slope).
    velocity : str
        The state row the model terms take as the velocity (LADRC: ``"Z2"``).
    mode : str
        The parameter row holding the model terms' code (:data:`MODEL_NONE` ...; row 0's column is read).
    scheduled : str
        The parameter row of the schedule flag (1.0: scheduled). The class's ``update`` schedules exactly
        when this row of its ``params`` is not 0, as the kernels do, so a copy with the row cleared keeps the
        gains it is given (the analysis freezes them so).
    """

    observe: Callable
    law: Callable
    schedule: Callable
    velocity: str
    mode: str
    scheduled: str


@dataclass(frozen=True)
class ControllerType:
    """One controller type, declared once in its module (see the module doc).

    Attributes
    ----------
    name : str
        The scenario's ``type = "..."``, ``SimulationResult.kind``, the results' ``kind``.
    label : str
        How reports name the type (``"LADRC"``).
    cls : type
        The controller class (the module doc's contract).
    spec : type
        The pydantic model of its ``[controllers.NAME]`` table (a ``type: Literal[name]`` field, a
        ``check(where)`` method for what needs the whole table).
    param_rows, state_rows : tuple of str
        The named rows of ``cls.params`` (shape (len(param_rows), n)) and ``cls._state``.
    sample : callable
        The per-sample function (Numba subset, :mod:`ladrc._subset`; the signature of
        :func:`~.ladrc.ladrc_sample`) that ``cls.update`` calls and the batch kernel compiles.
    logs : tuple of str
        Of :data:`LOGGABLE`.
    total_disturbance : callable or None
        With ``"f"`` in ``logs``: ``f(par, acceleration, tau, state, out)`` (Numba subset), the true value of
        what the observer's ``z3`` estimates.
    model_terms : callable
        ``model_terms(spec) -> ModelTerms``: what a table needs of the nominal model (and so whether the
        scenario builds one for it); ``needs_nominal(spec)`` below adds other uses (a scheduled gain).
    needs_nominal : callable
        ``needs_nominal(spec) -> bool``: whether the controller is built with the nominal model (then the
        table has ``model_mass_scale``, the links' mass and inertia in that model).
    has_b0 : bool
        Whether the table has a ``b0`` the scenario resolves (``"model"``, ``"scheduled"`` or numbers;
        ``"scheduled"`` on the nominal model, so the table also has ``model_mass_scale``).
    resolve : callable or None
        ``resolve(table, controller)``: the plain-dict table (``Setup.resolved``) rewritten to what the
        built controller resolved once (LADRC: ``wo`` from ``wo_ratio``), so it loads back to the same run.
    defaults : mapping
        The value of every optional key a table may leave out, written once here (the table's fields take
        their defaults from it; derived defaults such as ``wo_ratio`` too).
    example : mapping
        The required keys of a minimal valid table (with :attr:`defaults`, a complete one).
    tunables : tuple of Tunable
    tuning : TuneHooks
    sweep_keys : mapping of str to SweepKey
    leso_loop : callable or None
        ``leso_loop(controller) -> (wc, wo, xi, b0, pd_gains)``: the controller is, joint by joint, the
        standard LADRC loop (a third-order LESO and the bandwidth PD law) with these bandwidths (rad/s, each
        shape (n,)), damping, nominal gain (1/(kg·m²)) and PD design, so the single-joint closed forms of
        ``ladrc analyze`` (``analysis/linear.py``) describe it; ``None``: they do not (``analyze`` then
        reports the coupled loop, which every type has).
    z_rows : tuple of str
        With ``"z"`` in ``logs``: the three rows of ``state_rows`` logged as ``z1, z2, z3`` (LADRC:
        ``("Z1", "Z2", "Z3")``); empty otherwise. Every engine logs ``z`` from these rows.
    model_stages : ModelStages or None
        The stages of the model-aware step (for a controller built with a nominal model); ``None``: the
        type has no model-aware step (its controllers never carry a nominal model).
    """

    name: str
    label: str
    cls: type
    spec: type
    param_rows: tuple[str, ...]
    state_rows: tuple[str, ...]
    sample: Callable
    logs: tuple[str, ...]
    model_terms: Callable
    needs_nominal: Callable
    has_b0: bool
    defaults: Mapping[str, object]
    example: Mapping[str, object]
    tunables: tuple[Tunable, ...]
    tuning: TuneHooks
    sweep_keys: Mapping[str, SweepKey] = field(default_factory=dict)
    total_disturbance: Callable | None = None
    resolve: Callable | None = None
    leso_loop: Callable | None = None
    z_rows: tuple[str, ...] = ()
    model_stages: ModelStages | None = None

    @property
    def code(self) -> int:
        """The type's number in the compiled kernel (its position in the registry)."""
        from .registry import code_of

        return code_of(self)

    @property
    def observer(self) -> bool:
        """Whether results of this type carry an observer's ``z`` (and ``f``, ``b0``)."""
        return "z" in self.logs

    def tunable(self, name: str) -> Tunable:
        """The :class:`Tunable` called ``name`` (``KeyError`` naming the type if none)."""
        for t in self.tunables:
            if t.name == name:
                return t
        raise KeyError(f"{self.name} controller: no tunable {name!r} (tunables: "
                       f"{', '.join(t.name for t in self.tunables)})")

    def log_columns(self, n: int, modeled: bool) -> int:
        """Numbers per logged row of this type's own logs, ``n`` joints (``modeled``: its ``model`` is not
        ``"none"``, so ``tau_model`` is logged)."""
        return sum(LOG_WIDTH[k] * n for k in self.logs if k != "tau_model" or modeled)
