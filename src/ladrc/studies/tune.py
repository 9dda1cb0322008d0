"""``ladrc tune``: per-joint gains of one controller for the scenario's own task, within limits.

What is tuned, per joint: LADRC ``wc`` (rad/s), ``wo_ratio`` (``ω_o/ω_c``) and ``b0_scale`` (the
factor on the scenario's ``b0``; not with ``model = "inverse-dynamics"``, which has no b0); PID ``kp``,
``ki``, ``kd``. The LADRC ``model`` when asked: :func:`tune` with ``model``, or :func:`tune_models`
(the same search once per model, the best kept).

The task is the scenario itself (its plant, initial state, reference, disturbance and sensor) over
``duration`` (default: the scenario's, at most :data:`MAX_TUNE_DURATION`). A candidate is judged by

* its **cost**: the summed ``rms_error`` over the joints (rad);
* its **violation**: the sum over the joints of ``max(0, peak/limit − 1)``, ``peak`` the peak
  commanded torque ``max |tau_cmd|`` against the torque limit (the scenario's
  ``robot.joints.torque_limit``, else the URDF's effort), plus the same sum for the torque noise
  ``rms(Δtau)/√2`` against ``noise_share × limit``. The runs have the scenario's sensor; when it has
  neither an encoder nor noise, a stated default encoder (:data:`DEFAULT_ENCODER_COUNTS` counts per
  revolution) so that the noise bound means something; and, for LADRC, of
  ``max(0, ω_o h / max_wo_h − 1)`` (the sampling bound); and the largest positive ``Re(s)`` (1/s)
  of the coupled closed loop linearized at the start pose and :data:`LINEAR_POSES` poses along the
  reference (:mod:`ladrc.analysis.coupled`), so that a tuned loop is stable wherever that analysis
  can tell (a short run can hide a slow divergence). A diverged run has a violation of
  :data:`DIVERGED_VIOLATION` (more the earlier it diverged).

Candidates compare by violation first, then by cost (:meth:`Evaluation.key`).

**Over an uncertainty set** (the scenario has ``[uncertainty]``): the task is every member of
:func:`search_members` (nominal, the corners, :data:`SET_INTERIOR` interior draws; the controller's
model kept nominal, :mod:`.uncertainty`). A candidate's cost and violation are the worst over the
members it ran on (:func:`worst_case`), the peak ``|v|`` against the velocity limit counted in the
violation; the coupled loop must be stable on the nominal plant and every corner (:attr:`Task.stability`).
The members it runs on are the active ones of :class:`SetRuns` (nominal, then the worst member of each
gain set run on the whole set: the scenario's, the best seed, the incumbent after each pass); the seeds
are tried at :data:`SET_SEED_OMEGAS` (and, for gains the sensor caps, :data:`CAPPED_SEED_OMEGAS`, every
seed's capped gains clipped to their caps); the final comparison runs on every search member. The gains
it ends with are then checked as ``ladrc certify`` checks them (:func:`along_unstable`: along the whole
reference, on the nominal plant and every corner); where they are unstable, the worst poses join the
search's (:meth:`Candidates.add_poses`) and one more pass runs over the joints those modes move, at most
:data:`ALONG_ROUNDS` times. The runs go to the batch kernel's lanes where the controller can run there
(:func:`run_prepared`). The result's
:class:`Evaluation` s carry the nominal member's cost and the worst member's name.

**What the sensor and the actuator allow** (:func:`sensor_caps`): a tunable with a ``sensor_step``
(PID ``kp``: ``"error"``, ``kd``: ``"rate"``) is capped so that one encoder step ``q = 2π/counts`` of error
(``kp q``), or of error over one sample (``kd q / h``), commands at most ``noise_share`` of the torque
limit; the cap is a hard bound of the search and a start above it a violation (:func:`cap_excess`).

The search space is the controller type's declaration (``ControllerType.tunables`` and
``ControllerType.tuning``, :mod:`ladrc.controllers.declaration`): no type is tuned by a rule
written here. The search is a coordinate search, in log space for a ``log`` tunable: each pass
visits every joint and every parameter and tries the current value times ``f^k``, ``k = ±1, ±2``
(``f = 2`` on the first pass, then its square root on each next pass). When the best value is the
outermost one tried, the range is widened one step at a time in that direction while it keeps
improving; a parameter that ends on a hard bound is reported (:attr:`TuneResult.notes`), never
silently. The hard bounds are each tunable's (:func:`_bounds`): today LADRC ``wc >= 0.1 rad/s``,
``wo_ratio`` in [2, 20], ``b0_scale`` within 16× of both the scenario's ``b0`` and the model's, the
sampling bound ``ω_o h = wo_ratio·wc·h <= max_wo_h`` on the ``sampled`` tunables; PID gains within
``10^±4`` of their start.

Each stage's candidates run together on the studies' batch path (:class:`CandidateRuns`: the
single-run kernel on threads, the chain model, tables and substep count shared by every run). A
candidate's coupled-loop analysis is made only when it can change a comparison (:class:`Candidates`:
the growth only adds to the violation, so the run alone bounds the key from below), which gives the
decisions of analysing every candidate (``tune(..., exhaustive=True)``, the check). Finally the
scenario's gains and the tuned ones run once more over the whole scenario duration; the tuned ones
are kept only if they are no worse there (else the result is the start and a note says so).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..analysis import rms_error
from ..controllers import controller_types, type_named, type_of_spec
from ..controllers.declaration import ControllerType
from ..controllers.registry import default_controller, label
from ..errors import InputError
from ..limits import MAX_PASSES, MAX_SEARCH_DURATION
from ..scenario.build import Setup
from ..simulation import SensorSpec

#: Longest run used while searching (s); the final comparison uses the whole scenario.
MAX_TUNE_DURATION = 5.0
#: The encoder assumed when the scenario has neither ``sensors.encoder_counts`` nor ``noise_std``.
DEFAULT_ENCODER_COUNTS = 2**16
#: Bound on the torque noise ``rms(Δtau)/√2``, as a share of each joint's torque limit.
DEFAULT_NOISE_SHARE = 0.05
#: Sampling bound: ``ω_o h`` at most this.
DEFAULT_MAX_WO_H = 0.5
#: Violation of a diverged run: ``DIVERGED_VIOLATION · (2 − share of the run simulated)``, so that
#: any finished run beats it and a run that lasts longer beats one that diverges earlier.
DIVERGED_VIOLATION = 1e9
#: Natural frequency (rad/s) of the model-based seed (each type's ``tuning.seed``: PID ``kp = D_jj ω²``,
#: ``kd = 2 D_jj ω``, ``ki = kp ω / 10``; LADRC ``wc = ω``, the default ``wo_ratio``, ``b0`` the model's
#: ``[D(q0)⁻¹]_jj``).
SEED_OMEGA = 10.0
DEFAULT_PASSES = 2
#: Poses along the reference (besides the start pose) at which the coupled loop must be stable.
LINEAR_POSES = 8

#: ``progress(stage, done, total)``: ``stage`` names the joint and parameter being searched.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Evaluation:
    """One candidate on the task.

    Attributes
    ----------
    params : dict of str to tuple of float
        Per-joint values of each tuned parameter (length n).
    cost : float, rad
        Summed rms_error (``inf`` if the run diverged).
    violation : float
        Sum of relative excesses over the limits (0: within them).
    max_torque, torque_noise : ndarray, shape (n,), N·m
    diverged : str or None
    linear_growth : float, 1/s
        The largest ``Re(s)`` of the coupled linearized loop over :func:`linear_poses`
        (:mod:`ladrc.analysis.coupled`; positive: unstable somewhere).
    nominal_cost : float, rad
        Over an uncertainty set (:class:`SetRuns`): the nominal plant's summed rms_error (``cost`` is
        then the worst member's); ``nan`` otherwise.
    worst_member : str
        Over an uncertainty set: the member that gave the worst key (its
        :meth:`~.uncertainty.Member.label`); empty otherwise.
    """

    params: dict
    cost: float
    violation: float
    max_torque: np.ndarray
    torque_noise: np.ndarray
    rms_error: np.ndarray
    diverged: str | None = None
    linear_growth: float = math.nan
    nominal_cost: float = math.nan
    worst_member: str = ""

    @property
    def feasible(self) -> bool:
        """Within the torque and noise limits."""
        return self.violation == 0.0

    def key(self) -> tuple[float, float]:
        """Sort key: violation first, then cost."""
        return (self.violation, self.cost)


@dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    controller, kind : str
        The tuned controller and its type (``"ladrc"`` or ``"pid"``).
    start, best : Evaluation
        On the search runs (``duration``).
    start_full, best_full : Evaluation
        The same two over the whole scenario duration.
    torque_limit, max_torque_noise : ndarray, shape (n,), N·m (``inf``: none)
    sensor : SensorSpec
        The sensor of the runs.
    sensor_note : str
        Where the sensor came from.
    duration : float, s
    evaluations : int
    notes : list of str
        Optima on the edge of a range (widened or stopped at a bound), and the final comparison.
    tuned : dict
        The tuned scenario (resolved form, loads back to the same run).
    model : str or None
        LADRC: the ``model`` tuned (None for PID).
    by_model : dict of str to TuneResult
        :func:`tune_models`: every model's result (empty otherwise).
    set_note : str
        With ``[uncertainty]``: the members the search designed for (empty otherwise); ``start``,
        ``best``, ``start_full``, ``best_full`` are then worst cases over them.
    """

    controller: str
    kind: str
    start: Evaluation
    best: Evaluation
    start_full: Evaluation
    best_full: Evaluation
    torque_limit: np.ndarray
    max_torque_noise: np.ndarray
    sensor: SensorSpec
    sensor_note: str
    duration: float
    evaluations: int
    notes: list[str] = field(default_factory=list)
    tuned: dict = field(default_factory=dict)
    model: str | None = None
    by_model: dict = field(default_factory=dict)
    set_note: str = ""


def parameter_names(spec) -> tuple[str, ...]:
    """The tuned parameters of a controller table: its type's declared ones for it
    (``ControllerType.tuning.parameters``; LADRC ``model = "inverse-dynamics"`` has no ``b0``)."""
    return tuple(type_of_spec(spec).tuning.parameters(spec))


def start_parameters(setup: Setup, name: str) -> dict[str, np.ndarray]:
    """The scenario's own values of :func:`parameter_names`, each shape (n,)."""
    return type_of_spec(setup.controller_specs[name]).tuning.start(setup.make_controller(name))


def with_parameters(setup: Setup, name: str, params: dict[str, Sequence[float]]) -> Setup:
    """``setup`` with controller ``name``'s parameters replaced (see :func:`parameter_names`)."""
    spec = setup.controller_specs[name]
    update, b0_factor = type_of_spec(spec).tuning.apply(spec, params)
    new = spec.model_copy(update=update)
    b0 = setup.b0
    if b0_factor is not None:
        b0 = {**setup.b0, name: np.asarray(setup.b0[name]) * b0_factor}
    specs = {**setup.controller_specs, name: new}
    scenario = setup.scenario.model_copy(update={"controllers": {**setup.scenario.controllers, name: new}})
    return dataclasses.replace(setup, scenario=scenario, controller_specs=specs, b0=b0)


def with_model(setup: Setup, name: str, model: str) -> Setup:
    """``setup`` with controller ``name``'s ``model`` replaced (``"none"``, ``"gravity"`` or
    ``"inverse-dynamics"``; a key of the types whose table has one, LADRC's); a scheduled ``b0`` becomes
    its value at ``q0`` with inverse dynamics (which has no b0)."""
    from ..controllers.declaration import MODEL_TERMS as MODELS

    spec = setup.controller_specs[name]
    if model_key(spec) is None:
        having = [t.label for t in controller_types() if "model" in t.spec.model_fields]
        raise InputError(f"--model: {name!r} is a {type_of_spec(spec).label} controller; the model is a "
                         f"{'/'.join(having)} option")
    if model not in MODELS:
        raise InputError(f"--model: expected one of {', '.join(MODELS)} or 'all', got {model!r}")
    update: dict = {"model": model}
    if model == "inverse-dynamics" and spec.b0 == "scheduled":
        update["b0"] = [float(x) for x in setup.b0[name]]
    new = spec.model_copy(update=update)
    specs = {**setup.controller_specs, name: new}
    scenario = setup.scenario.model_copy(update={"controllers": {**setup.scenario.controllers, name: new}})
    return dataclasses.replace(setup, scenario=scenario, controller_specs=specs)


def tuning_sensor(setup: Setup) -> tuple[SensorSpec, str]:
    """The scenario's sensor, or (without encoder and noise) the default encoder; and a note saying which."""
    s = setup.sensor
    if s.encoder_counts is None and s.noise_std == 0.0:
        return (SensorSpec(DEFAULT_ENCODER_COUNTS, 0.0, s.delay_samples, s.seed, s.measure),
                f"the scenario has no encoder or noise: runs use a {DEFAULT_ENCODER_COUNTS}-count encoder "
                f"({int(round(math.log2(DEFAULT_ENCODER_COUNTS)))} bit)")
    return s, "the scenario's sensor"


def torque_bound(setup: Setup) -> np.ndarray:
    """The torque limit the tuning respects: the scenario's, else the URDF effort (``inf``: none), shape (n,)."""
    if setup.torque_limit is not None:
        return np.array(setup.torque_limit, dtype=float)
    return np.array(setup.plant.rigid_equivalent.effort_limit, dtype=float)


def search_setup(setup: Setup, sensor: SensorSpec, duration: float) -> Setup:
    """``setup`` with the tuning's ``sensor`` and runs of ``duration`` (s): what every candidate's run is."""
    return dataclasses.replace(setup, sensor=sensor,
                               scenario=setup.scenario.model_copy(update={"duration": float(duration)}))


def with_substeps(setup: Setup) -> Setup:
    """``setup`` with ``simulation.substeps = "auto"`` resolved as a run of it resolves it (the same count,
    worked out once instead of per run)."""
    sim = setup.scenario.simulation
    if sim.substeps != "auto":
        return setup
    k = setup.timing.substeps
    scenario = setup.scenario.model_copy(update={"simulation": sim.model_copy(update={"substeps": int(k)})})
    return dataclasses.replace(setup, scenario=scenario)


def _reference_run(c):
    """One :class:`~ladrc.compiled.BatchCase` on the Pinocchio path (what the compiled engine cannot run),
    a divergence returned."""
    from ..engines import simulate

    return simulate(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration, c.sample_time,
                    name=c.name, reference_kind=c.reference_kind, sensor=c.sensor, substeps=c.substeps,
                    max_speed=c.max_speed, on_divergence="return")


def run_candidates(setup: Setup, name: str, params_list: list[dict], duration: float, sensor: SensorSpec,
                   workers: int | None = None) -> list:
    """Simulate controller ``name`` with each parameter set, in order: every run prepared on its own
    (:func:`ladrc.compiled.simulate_batch`, threads). The straightforward path; :class:`CandidateRuns`
    gives the same results with what the runs share computed once."""
    from ..compiled import setup_cases, simulate_batch
    from ..compiled.simulate import unsupported_reason

    base = search_setup(setup, sensor, duration)
    cases = [setup_cases(with_parameters(base, name, p), [name])[0] for p in params_list]
    if not cases:
        return []
    if all(unsupported_reason(c.plant, c.controller, c.reference, c.disturbance) is None for c in cases):
        return simulate_batch(cases, workers=workers)
    return [_reference_run(c) for c in cases]


class CandidateRuns:
    """Runs of one controller's candidate gains on the studies' batch path (:mod:`.batch`).

    What every run of a tuning shares is computed once: the plant's chain model, the reference,
    disturbance and sensor-noise tables of each run length (:func:`ladrc.compiled.simulate.prepare`
    with ``tables=``) and the substep count; a candidate's gains only make its controller. The runs of
    a call go to ``workers`` threads on the single-run kernel (the JIT one releases the GIL): the same
    kernel on the same inputs as :func:`run_candidates`, so the same results. A controller the
    compiled engine cannot run goes to the Pinocchio path. Use as a context manager (it holds a
    thread pool).
    """

    def __init__(self, setup: Setup, name: str, sensor: SensorSpec, workers: int | None = None) -> None:
        from concurrent.futures import ThreadPoolExecutor

        from ..compiled.batch import available_cores
        from .batch import _kernel

        self.setup, self.name, self.sensor = setup, name, sensor
        self.threads = max(1, int(available_cores() if workers is None else workers))
        self._closed_loop = _kernel(self.threads)
        self._pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None
        self._chain: list = []           # the chain model, once the first run has extracted it
        self._templates: dict = {}       # run length (s) -> (its setup, the batch path's shared tables)

    def __enter__(self) -> "CandidateRuns":
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    def run(self, params_list: list[dict], duration: float) -> list:
        """The :class:`~ladrc.simulation.SimulationResult` of each parameter set over ``duration`` (s), in order
        (a divergence in ``result.diverged``)."""
        from .batch import Template

        if float(duration) not in self._templates:
            base = with_substeps(search_setup(self.setup, self.sensor, duration))
            # (the template's arm is not used on this path: the candidates share the setup's plant)
            self._templates[float(duration)] = (base, Template(self.setup.robot, share_tables=True))
        base, tmpl = self._templates[float(duration)]
        setups = [with_parameters(base, self.name, p) for p in params_list]
        # the first run of all fills the chain model (and loads the kernel) in this thread
        head = [self._run_one(setups[0], tmpl)] if setups and not self._chain else []
        rest = setups[len(head):]
        if self._pool is None or len(rest) < 2:
            return head + [self._run_one(s, tmpl) for s in rest]
        return head + list(self._pool.map(lambda s: self._run_one(s, tmpl), rest))

    def judged(self, params_list: list[dict], duration: float, limit: np.ndarray,
               noise_bound: np.ndarray, every: bool = False) -> list[Evaluation]:
        """:func:`judge` of each :meth:`run` (``every``: for :class:`SetRuns`' interface; one plant here)."""
        return [judge(r, p, limit, noise_bound, duration) for r, p in zip(self.run(params_list, duration), params_list)]

    def widen(self, params: dict, duration: float, limit: np.ndarray, noise_bound: np.ndarray) -> bool:
        """No uncertainty set: nothing to widen."""
        return False

    def judged_first(self, params_list: list[dict], duration: float, limit: np.ndarray,
                     noise_bound: np.ndarray) -> tuple[list[Evaluation], bool]:
        """:meth:`judged`, and True: complete evaluations (one plant)."""
        return self.judged(params_list, duration, limit, noise_bound), True

    def _run_one(self, setup: Setup, tmpl):
        from ..compiled import setup_cases
        from .batch import _run_one

        result = _run_one(setup, self.name, tmpl, self._closed_loop, self._chain)
        return _reference_run(setup_cases(setup, [self.name])[0]) if result is None else result


class _StraightRuns:
    """:class:`CandidateRuns`' interface over :func:`run_candidates` (each run prepared on its own)."""

    def __init__(self, setup: Setup, name: str, sensor: SensorSpec, workers: int | None = None) -> None:
        self.setup, self.name, self.sensor, self.workers = setup, name, sensor, workers

    def __enter__(self) -> "_StraightRuns":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def run(self, params_list: list[dict], duration: float) -> list:
        return run_candidates(self.setup, self.name, params_list, duration, self.sensor, self.workers)

    judged = CandidateRuns.judged
    widen = CandidateRuns.widen
    judged_first = CandidateRuns.judged_first


class SetRuns:
    """Runs of one controller's candidates on the members of an uncertainty set (``[uncertainty]``).

    ``members`` (:func:`.uncertainty.members`: nominal first) and their setups (:func:`.uncertainty.member_setup`:
    each its own plant, the controller's model kept nominal) are what the search designs for. Every
    candidate runs on the *active* members: the nominal plant and, added by :meth:`widen`, the worst
    member of each gain set it is asked about (the scenario's, the seed, the incumbent after each pass),
    so that a search run costs a few runs instead of one per member. A candidate's
    :class:`Evaluation` is the worst case over them (:func:`worst_case`), the velocity limit counted in
    the violation. The runs of one call, candidates × members, go to the batch kernel's lanes where
    they can share a call (:func:`.batch.run_lanes`: not a controller that evaluates its nominal model),
    else to the single-run kernel on ``workers`` threads (a model-aware LADRC), else to the Pinocchio
    path. Each run is made once per gain set and member (:attr:`made`). Use as a context manager.
    """

    def __init__(self, name: str, members: Sequence, setups: Sequence[Setup], workers: int | None = None) -> None:
        from concurrent.futures import ThreadPoolExecutor

        from ..compiled.batch import available_cores
        from .batch import Template, _kernel

        self.name, self.members, self.setups = name, list(members), list(setups)
        self.sensors = [tuning_sensor(s)[0] for s in self.setups]
        self.speed_limit = np.asarray(self.setups[0].robot.velocity_limit, dtype=float)
        self.active = [0]
        self.lead = 0      # the active member worst for the last gain set widened on: each candidate's first
        self.made = 0
        self.threads = max(1, int(available_cores() if workers is None else workers))
        self._closed_loop = _kernel(self.threads)
        self._lanes = None
        self._pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None
        self._templates: dict = {}  # run length (s) -> each member's shared tables
        self._chains: list[list] = [[] for _ in self.setups]
        self._bases: dict = {}
        self._cache: dict = {}

    def __enter__(self) -> "SetRuns":
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown()

    @staticmethod
    def _key(params: dict) -> tuple:
        return tuple((k, tuple(float(x) for x in v)) for k, v in sorted(params.items()))

    def _base(self, duration: float) -> list[Setup]:
        from .batch import Template

        if float(duration) not in self._bases:
            self._bases[float(duration)] = nominal_substeps([search_setup(s, sens, duration)
                                                             for s, sens in zip(self.setups, self.sensors)])
            # (the template's arm is not used on this path: each member's candidates share its plant)
            self._templates[float(duration)] = [Template(s.robot, share_tables=True) for s in self.setups]
        return self._bases[float(duration)]

    def _map(self, fn, items) -> list:
        items = list(items)
        if self._pool is None or len(items) < 2:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def _run_pairs(self, pairs: list[tuple[int, dict]], duration: float) -> list:
        """The :class:`~ladrc.simulation.SimulationResult` of each ``(member index, params)``, in order."""
        from ..compiled import setup_cases
        from ..compiled.lanes_pack import unsupported_lane_reason
        from .batch import _prepare_one, lanes_kernel

        bases, tmpl = self._base(duration), self._templates[float(duration)]
        setups = [with_parameters(bases[i], self.name, p) for i, p in pairs]
        # prepared in this thread: the first of each member fills its chain model and shared tables
        prepared = [_prepare_one(s, self.name, tmpl[i], self._chains[i]) for s, (i, _) in zip(setups, pairs)]
        out: list = [None] * len(pairs)
        ready = [k for k, p in enumerate(prepared) if p is not None]
        for k in range(len(pairs)):
            if prepared[k] is None:  # what the compiled engine cannot run: the Pinocchio path
                out[k] = _reference_run(setup_cases(setups[k], [self.name])[0])
        if self._lanes is None and any(unsupported_lane_reason(prepared[k][0]) is None for k in ready):
            self._lanes = lanes_kernel()
        for k, r in zip(ready, run_prepared([prepared[k] for k in ready], self._closed_loop, self._lanes, self._map)):
            out[k] = r
        return out

    def judged(self, params_list: list[dict], duration: float, limit: np.ndarray, noise_bound: np.ndarray,
               every: bool = False, members: Sequence[int] | None = None) -> list[Evaluation]:
        """The worst case (:func:`worst_case`) of each gain set over ``members`` (indices into
        :attr:`members`; default the active ones, with ``every`` all of them), running what has not been
        run yet."""
        idx = list(range(len(self.members)) if every else self.active if members is None else members)
        d = float(duration)
        todo = list({(i, self._key(p)): (i, p) for p in params_list for i in idx
                     if (d, i, self._key(p)) not in self._cache}.values())
        for (i, p), r in zip(todo, self._run_pairs(todo, d)):
            self._cache[(d, i, self._key(p))] = judge(r, p, limit, noise_bound, d, self.speed_limit)
        self.made += len(todo)
        return [worst_case([self._cache[(d, i, self._key(p))] for i in idx], [self.members[i] for i in idx])
                for p in params_list]

    def judged_first(self, params_list: list[dict], duration: float, limit: np.ndarray,
                     noise_bound: np.ndarray) -> tuple[list[Evaluation], bool]:
        """Each gain set on the lead member alone (:attr:`lead`, the incumbent's worst), and whether that
        is every active member. A worst case over some members is a lower bound of the worst case over
        all (every number only grows with the members), so a candidate that loses on the lead member
        loses on the set: :class:`Candidates` runs the other members only for a candidate that can win
        (:meth:`Candidates.full`), which gives the decisions of running every candidate on every member."""
        if len(self.active) == 1:
            return self.judged(params_list, duration, limit, noise_bound), True
        return self.judged(params_list, duration, limit, noise_bound, members=[self.lead]), False

    def widen(self, params: dict, duration: float, limit: np.ndarray, noise_bound: np.ndarray) -> bool:
        """Run ``params`` on every member; add the worst to :attr:`active` (True when it was not there) and
        make it the :attr:`lead`."""
        every = range(len(self.members))
        d = float(duration)
        self.judged([params], d, limit, noise_bound, members=every)
        worst = max(every, key=lambda i: self._cache[(d, i, self._key(params))].key())
        self.lead = worst
        if worst in self.active:
            return False
        self.active.append(worst)
        return True


def run_prepared(prepared: Sequence[tuple], closed_loop, closed_loop_lanes, map_fn=None) -> list:
    """The :class:`~ladrc.simulation.SimulationResult` of each prepared run (:func:`.batch._prepare_one`'s
    triples), in order: those that can share a call of the batch kernel (the same
    :func:`~ladrc.compiled.lanes_pack.lane_key`, at least half of its lanes) ``LANES`` at a time
    (:func:`.batch.run_lanes`), every other on the single-run kernel ``closed_loop``; the calls go
    through ``map_fn(function, items)`` (a thread pool's ``map``: the kernels release the GIL; default
    in turn). ``closed_loop_lanes`` ``None``: no lanes."""
    from ..compiled.lanes_pack import lane_key, unsupported_lane_reason
    from ..compiled.layout import LANES
    from .batch import _finish, run_lanes

    groups: dict[tuple, list[int]] = {}
    singles: list[int] = []
    for k, p in enumerate(prepared):
        if closed_loop_lanes is not None and unsupported_lane_reason(p[0]) is None:
            groups.setdefault(lane_key(p[0]), []).append(k)
        else:
            singles.append(k)
    blocks = []
    for idx in groups.values():
        for a in range(0, len(idx), LANES):
            block = idx[a:a + LANES]
            (blocks.append(block) if 2 * len(block) >= LANES else singles.extend(block))

    def call(task: tuple) -> list:
        what, ks = task
        if what == "lanes":
            return run_lanes([prepared[k] for k in ks], closed_loop, closed_loop_lanes, results=True)
        return [_finish(prepared[ks[0]], closed_loop(*prepared[ks[0]][0]))]

    tasks = [("lanes", b) for b in blocks] + [("single", [k]) for k in singles]
    done = (map_fn or (lambda f, xs: [f(x) for x in xs]))(call, tasks)
    out: list = [None] * len(prepared)
    for (_, ks), rs in zip(tasks, done):
        for k, r in zip(ks, rs):
            out[k] = r
    return out


def nominal_substeps(setups: Sequence[Setup]) -> list[Setup]:
    """``setups`` (the members', nominal first) all with the nominal member's substep count
    (:func:`with_substeps`): one pilot integration (:func:`ladrc.simulation.plant.auto_substeps`, Python)
    instead of one per plant, and runs that can share a call of the batch kernel (runs with different
    counts cannot). A tuning's runs, not a certificate's: ``ladrc certify`` resolves each plant's
    (:func:`.uncertainty.member_substeps`)."""
    k = with_substeps(setups[0]).scenario.simulation.substeps
    out = []
    for s in setups:
        sim = s.scenario.simulation
        out.append(s if sim.substeps == k else dataclasses.replace(
            s, scenario=s.scenario.model_copy(update={"simulation": sim.model_copy(update={"substeps": k})})))
    return out


def worst_case(evaluations: Sequence[Evaluation], members: Sequence) -> Evaluation:
    """One gain set's :class:`Evaluation` over several members (each its :func:`judge`): the largest
    violation and the largest cost (summed rms_error, rad), each joint's largest peak torque and torque
    noise, the rms errors of the member with the worst key (:meth:`Evaluation.key`), whose label it
    names; ``nominal_cost`` from the nominal member when it is among them."""
    k = max(range(len(evaluations)), key=lambda i: evaluations[i].key())
    w = evaluations[k]
    nominal = [e.cost for e, m in zip(evaluations, members) if m.kind == "nominal"]
    diverged = next((e.diverged for e in evaluations if e.diverged), None)
    return Evaluation(w.params, max(e.cost for e in evaluations), max(e.violation for e in evaluations),
                      np.max([e.max_torque for e in evaluations], axis=0),
                      np.max([e.torque_noise for e in evaluations], axis=0), w.rms_error, diverged,
                      nominal_cost=nominal[0] if nominal else math.nan, worst_member=members[k].label())


#: Interior draws of the uncertainty set the search runs on (besides the nominal plant and the corners).
SET_INTERIOR = 2
#: The seeds' natural frequencies (rad/s) over an uncertainty set: a 1 kg payload's gravity stiffness
#: makes the 10 rad/s seed of a PID unstable at the heavy corners of a 7-joint arm (iiwa), 20 and 40 not.
SET_SEED_OMEGAS = (SEED_OMEGA, 2 * SEED_OMEGA, 4 * SEED_OMEGA)
#: Over an uncertainty set, with gains the sensor caps (:func:`sensor_caps`): further seeds (rad/s), every
#: seed's capped gains clipped to their caps. Under a ``kd`` cap the best PID of a heavy joint is underdamped
#: with a large ``ki`` (the Gen3's shoulder: ``kp`` 7.3e3, ``ki`` 4.1e4, ``kd`` at its cap 20.3), which the
#: clipped seed at 80 rad/s starts next to; the seeds' own family (``kd = 2 D ω``) caps it at 13 rad/s.
CAPPED_SEED_OMEGAS = (8 * SEED_OMEGA, 16 * SEED_OMEGA)


def search_members(setup: Setup) -> tuple[list, list[Setup]]:
    """The members of ``setup``'s ``[uncertainty]`` set the search designs for
    (:func:`.uncertainty.members`: nominal, corners, :data:`SET_INTERIOR` interior draws, seed 0) and
    their setups (:func:`.uncertainty.member_setup`)."""
    from .uncertainty import member_setup, members, nominal_arm

    resolved = setup.resolved()
    mem = members(resolved, setup.scenario.uncertainty, interior=SET_INTERIOR, seed=0)
    arm, arms = nominal_arm(setup), {}
    return mem, [member_setup(resolved, m, arm, setup.base_dir, setup.scenario.name, arms) for m in mem]


def _set_text(u) -> str:
    """``payload_mass [0, 1] kg, mass_scale [0.77, 1.3], delay_samples [0, 1], encoder 16 bit``."""
    units = {"payload_mass": " kg"}
    parts = [f"{k} [{v[0]:g}, {v[1]:g}]{units.get(k, '')}" for k, v in u.model_dump(exclude_none=True).items()
             if k != "encoder_bits"]
    if u.encoder_bits is not None:
        parts.append(f"encoder {u.encoder_bits} bit")
    return ", ".join(parts)


def judge(result, params: dict, limit: np.ndarray, noise_bound: np.ndarray, duration: float,
          speed_limit: np.ndarray | None = None) -> Evaluation:
    """The :class:`Evaluation` of one run (see the module docstring); with ``speed_limit`` (shape (n,),
    rad/s or m/s; ``inf``: none) the sum of ``max(0, peak |v| / limit − 1)`` is added to the violation
    (the uncertainty set's runs, :class:`SetRuns`)."""
    n = result.n
    frozen = {k: tuple(float(x) for x in v) for k, v in params.items()}
    if result.diverged:
        inf = np.full(n, np.inf)
        survived = result.t.size / max(1.0, round(duration / result.t[1]) + 1.0) if result.t.size > 1 else 0.0
        return Evaluation(frozen, math.inf, DIVERGED_VIOLATION * (2.0 - survived), inf, inf, inf, str(result.diverged))
    cmd = result.tau if result.tau_cmd is None else result.tau_cmd
    peak = np.abs(cmd).max(axis=0)
    jitter = (np.sqrt(np.mean(np.diff(result.tau, axis=0) ** 2, axis=0)) / math.sqrt(2.0)
              if result.tau.shape[0] > 1 else np.zeros(n))
    rms = rms_error(result)
    with np.errstate(invalid="ignore", divide="ignore"):
        over = np.concatenate([np.where(np.isfinite(limit), peak / limit - 1.0, 0.0),
                               np.where(np.isfinite(noise_bound), jitter / noise_bound - 1.0, 0.0)])
    violation = float(np.sum(np.maximum(0.0, np.nan_to_num(over, nan=0.0))))
    if speed_limit is not None:
        from ..analysis.limits import speed_ratio

        violation += float(np.sum(np.maximum(0.0, speed_ratio(result.v, speed_limit) - 1.0)))
    return Evaluation(frozen, float(np.sum(rms)), violation, peak, jitter, rms)


def linear_poses(setup: Setup, poses: int) -> list[tuple]:
    """The ZOH plant ``(A_d, B_d, C_m)``, the sensor spec (as simulated), sample time and operating point linearized at the start pose and at ``poses`` poses along the
    reference (:func:`ladrc.analysis.coupled.coupled_stability`'s poses), computed once per tuning."""
    points = [(setup.q0, None, None)]
    for t in np.arange(poses) * setup.scenario.duration / max(poses, 1):
        points.append(setup.reference.evaluate(float(t)))
    return _linearized(setup, points)


def reference_poses(setup: Setup, times: Sequence[float]) -> list[tuple]:
    """:func:`linear_poses`' linearizations at the reference's angle, velocity and acceleration at each of
    ``times`` (s, frozen time)."""
    return _linearized(setup, [setup.reference.evaluate(float(t)) for t in times])


def _linearized(setup: Setup, points: Sequence[tuple]) -> list[tuple]:
    from ..analysis.coupled import linearize_plant, operating_point, zoh

    sens = setup.sensor.for_plant(setup.plant.any_flexible)
    h = setup.scenario.sample_time
    out = []
    for q, v, a in points:
        lin = linearize_plant(setup.plant, q, v, a, sens.measure)
        Ad, Bd = zoh(lin.A, lin.B, h)
        out.append((Ad, Bd, lin.C, sens, h, operating_point(setup.plant, q, v, a)))
    return out


#: Passes the search adds when ``ladrc certify``'s check along the whole reference (:func:`along_unstable`)
#: finds the tuned gains unstable, each after adding the poses where it did, over the joints its unstable
#: modes mostly move (over an uncertainty set).
ALONG_ROUNDS = 3


def along_unstable(task: Task, params: dict) -> list:
    """``ladrc certify``'s coupled-loop check (:func:`.certify.stability_check`: the start pose and the poses
    along the whole reference, refined where the eigenvalues move) of the gains ``params`` on the nominal
    plant and every corner of ``task`` (:attr:`Task.plants`): the :class:`~.certify.StabilityCheck` of each
    plant where the slowest mode has ``Re(s) >= 0`` (empty: stable wherever certify looks). The search's own
    check (:func:`linear_growth`) sees :data:`LINEAR_POSES` poses, between which an unstable stretch can fall
    (the SO-101's PID: 0.9 s of each 6.3 s period, between two of them)."""
    from .certify import stability_check

    setups = [task.setup, *(s for s, _ in task.stability)]
    out = []
    for member, s in zip(task.plants, setups):
        c = stability_check(with_parameters(s, task.name, params), member, task.name)
        if c.max_real_s >= 0:
            out.append(c)
    return out


def pose_free_controller(ctrl):
    """``ctrl``'s :class:`~ladrc.analysis.coupled.ControllerSS` when its realization takes no operating
    point (PID; LADRC ``model = "none"`` with a fixed ``b0``: :func:`~ladrc.analysis.coupled.ladrc_ss`
    refuses ``op = None`` for every other law), else ``None``: then it is linearized at each pose."""
    from ..analysis.coupled import controller_ss

    try:
        return controller_ss(ctrl, None)
    except InputError:
        return None


def linear_growth(setup: Setup, name: str, params: dict, poses: list[tuple], fixed=None) -> float:
    """The largest ``Re(ln z)/h`` (1/s) of the coupled closed loop with these gains over ``poses``
    (:func:`linear_poses`); a controller that does not depend on the pose is realized once (``fixed``:
    its :func:`pose_free_controller`, when the caller has it)."""
    from ..analysis.coupled import closed_loop, controller_ss, sensed

    ctrl = with_parameters(setup, name, params).make_controller(name)
    if fixed is None:
        fixed = pose_free_controller(ctrl)
    worst = -math.inf
    for Ad, Bd, C, sens, h, op in poses:
        c = sensed(controller_ss(ctrl, op) if fixed is None else fixed, sens, setup.plant, h)
        rho = float(np.max(np.abs(closed_loop(Ad, Bd, C, c, sens.delay_samples, h).eigenvalues())))
        worst = max(worst, math.log(rho) / h if rho > 0 else -math.inf)
    return worst


def sensor_caps(kind: str, sensor: SensorSpec, h: float, limit: np.ndarray, share: float) -> dict:
    """The largest gain the sensor and the actuator allow for each of the type's tunables with a
    ``sensor_step`` (:class:`~ladrc.controllers.Tunable`): one encoder step ``q = 2π/counts`` (rad) of
    error (``"error"``) or of error over one sample ``h`` (``"rate"``) commands at most ``share`` of the
    torque limit, ``gain · q <= share · limit`` (PID ``kp``) and ``gain · q / h <= share · limit`` (PID
    ``kd``). ``{}`` without an encoder. Returns ``{name: (cap, shape (n,), why)}``."""
    q = sensor.encoder_step
    out: dict = {}
    if q <= 0:
        return out
    lim = np.asarray(limit, dtype=float)
    for t in type_named(kind).tunables:
        if t.sensor_step == "none":
            continue
        per, what = (q, "one encoder step of error") if t.sensor_step == "error" else (q / h, "one encoder step in one sample")
        out[t.name] = (share * lim / per,
                       f"{what} commands at most {share:g} of the torque limit: {t.name}·{q:.3g}"
                       + ("" if t.sensor_step == "error" else f"/{h:g}") + f" <= {share:g}·tau_max")
    return out


def cap_excess(params: dict, caps: dict) -> float:
    """``Σ_j max(0, gain_j / cap_j − 1)`` over the capped parameters (:func:`sensor_caps`)."""
    total = 0.0
    for k, (cap, _) in caps.items():
        if k in params:
            with np.errstate(invalid="ignore", divide="ignore"):
                total += float(np.sum(np.maximum(0.0, np.nan_to_num(np.asarray(params[k], float) / cap - 1.0))))
    return total


def fastest_rate_h(kind: str, params: dict, h: float) -> np.ndarray | None:
    """``ω_o h`` per joint: the product of the type's ``sampled`` tunables (LADRC ``wc · wo_ratio``) times
    the sample time ``h`` (s); ``None`` for a type without (PID)."""
    sampled = [t.name for t in type_named(kind).tunables if t.sampled and t.name in params]
    if not sampled:
        return None
    return np.prod([np.asarray(params[k], dtype=float) for k in sampled], axis=0) * h


def sampling_excess(kind: str, params: dict, h: float, max_wo_h: float) -> float:
    """``Σ_j max(0, ω_o h / max_wo_h − 1)`` with ``ω_o`` the type's fastest rate (:func:`fastest_rate_h`;
    LADRC ``wo_ratio·wc``), ``h`` in s; 0 for a type without one (PID)."""
    wo_h = fastest_rate_h(kind, params, h)
    return 0.0 if wo_h is None else float(np.sum(np.maximum(0.0, wo_h / max_wo_h - 1.0)))


def with_stability(run: Evaluation, sampling: float, growth: float) -> Evaluation:
    """A run's :func:`judge` with the sampling excess and the coupled loop's growth (1/s, counted when
    positive) added to its violation."""
    return dataclasses.replace(run, violation=run.violation + (sampling + max(0.0, growth)), linear_growth=growth)


@dataclass(frozen=True)
class Task:
    """What every candidate of one tuning is judged on (see the module docstring).

    Attributes
    ----------
    setup : Setup
    name, kind : str
        The tuned controller and its type.
    names : tuple of str
        The tuned parameters (:func:`parameter_names`).
    duration : float, s
        The search runs.
    limit, noise_bound : ndarray, shape (n,), N·m
    max_wo_h : float
    poses : list
        :func:`linear_poses`.
    caps : dict
        :func:`sensor_caps`: ``{parameter: (cap, shape (n,), why)}``.
    stability : tuple
        With ``[uncertainty]``: ``(setup, poses)`` of each corner of the set (its plant, its sensor's
        delay; :func:`linear_poses` of it), where the coupled loop must be stable too.
    seed_omegas : tuple of float, rad/s
        The natural frequencies of the model-based seeds tried beside the scenario's gains
        (:func:`model_seed`; with ``[uncertainty]``: :data:`SET_SEED_OMEGAS`).
    plants : tuple of Member
        With ``[uncertainty]``: the :class:`~.uncertainty.Member` of the nominal plant (``setup``) and of each
        corner of ``stability``, in that order (:func:`along_unstable` names them).
    clip_seeds : bool
        The seeds' capped gains clipped to their :attr:`caps` (over an uncertainty set).
    """

    setup: Setup
    name: str
    kind: str
    names: tuple[str, ...]
    duration: float
    limit: np.ndarray
    noise_bound: np.ndarray
    max_wo_h: float
    poses: list
    caps: dict = field(default_factory=dict)
    stability: tuple = ()
    seed_omegas: tuple = (SEED_OMEGA,)
    plants: tuple = ()
    clip_seeds: bool = False

    def params_key(self, params: dict) -> tuple[float, ...]:
        """The candidate's values, parameter by parameter, joint by joint."""
        return tuple(float(x) for k in self.names for x in params[k])

    def sampling(self, params: dict) -> float:
        """:func:`sampling_excess` of ``params``, plus :func:`cap_excess` of the sensor's caps."""
        return (sampling_excess(self.kind, params, self.setup.scenario.sample_time, self.max_wo_h)
                + cap_excess(params, self.caps))


class Candidates:
    """Every candidate's :class:`Evaluation` in one tuning, each part computed at most once.

    A candidate's run (:func:`judge` of it) is made when it is first asked for (:meth:`evaluate`); its
    coupled analysis (:func:`linear_growth`, about 9 pose linearizations) only when its key can decide
    a comparison (:meth:`better`): the growth only adds to the violation, so ``(run violation +
    sampling excess, cost)`` bounds the key from below, and a candidate whose bound is not below the
    incumbent's key cannot replace it. The comparisons, and so every decision of the search, are those
    of comparing complete evaluations. With ``exhaustive`` every candidate is analysed as it is run,
    and the runs are prepared one by one (:func:`run_candidates`): the straightforward evaluation,
    kept to check the lazy one against.
    """

    def __init__(self, task: Task, runs, *, exhaustive: bool = False) -> None:
        self.task, self.runs, self.exhaustive = task, runs, exhaustive
        self.made = 0                       # runs of ``task.duration`` made
        self._run: dict[tuple, Evaluation] = {}
        self._full: dict[tuple, Evaluation] = {}
        self._growth: dict[tuple, float] = {}
        self._partial: set[tuple] = set()   # run on the lead member of a set only (:meth:`SetRuns.judged_first`)
        self.milestones: list[tuple[str, Evaluation]] = []  # the incumbent after the seed and after each pass

    def evaluate(self, plist: list[dict]) -> list[tuple]:
        """Run the candidates not run yet (together, in order); their keys (:meth:`Task.params_key`)."""
        t = self.task
        keys = [t.params_key(p) for p in plist]
        new = list({k: p for k, p in zip(keys, plist) if k not in self._run}.items())
        evals, whole = self.runs.judged_first([p for _, p in new], t.duration, t.limit, t.noise_bound)
        for (k, p), e in zip(new, evals):
            self._run[k] = e
            if not whole:
                self._partial.add(k)
            if self.exhaustive:
                self.full(k)
        self.made += len(new)
        return keys

    def widen_set(self, params: dict) -> bool:
        """Over an uncertainty set (:class:`SetRuns`): run ``params`` on every search member and add the
        worst to the members every candidate runs on; when that changes the set, the runs' evaluations
        are forgotten (the coupled analysis is kept: it covers every corner already). False otherwise."""
        t = self.task
        if not self.runs.widen(params, t.duration, t.limit, t.noise_bound):
            return False
        self._run.clear()
        self._full.clear()
        self._partial.clear()
        return True

    def add_poses(self, times: Sequence[float]) -> None:
        """Judge the coupled loop also at the reference's poses at ``times`` (s) on the nominal plant and every
        corner (:func:`reference_poses`); the growths and complete evaluations made so far are forgotten (the
        runs are kept)."""
        t = self.task
        self.task = dataclasses.replace(t, poses=t.poses + reference_poses(t.setup, times),
                                        stability=tuple((s, p + reference_poses(s, times)) for s, p in t.stability))
        self._growth.clear()
        self._full.clear()

    def bound(self, key: tuple) -> tuple[float, float]:
        """A lower bound of :meth:`full`'s :meth:`Evaluation.key` (without the coupled loop's growth)."""
        e = self._run[key]
        return (e.violation + self.task.sampling(e.params), e.cost)

    def growth(self, params: dict) -> float:
        """:func:`linear_growth` of ``params`` (computed once per parameter set)."""
        key = self.task.params_key(params)
        if key not in self._growth:
            t = self.task
            fixed = (pose_free_controller(with_parameters(t.setup, t.name, params).make_controller(t.name))
                     if t.stability else None)  # (a pose-free controller is the same on every member)
            g = linear_growth(t.setup, t.name, params, t.poses, fixed)
            for s, poses in t.stability:
                g = max(g, linear_growth(s, t.name, params, poses, fixed))
            self._growth[key] = g
        return self._growth[key]

    def complete(self, run: Evaluation) -> Evaluation:
        """``run`` (:func:`judge`) with the sampling excess and the coupled loop's growth."""
        return with_stability(run, self.task.sampling(run.params), self.growth(run.params))

    def full(self, key: tuple) -> Evaluation:
        """The complete evaluation of an evaluated candidate (over a set: first run on the other active
        members, when it ran on the lead one only)."""
        if key in self._partial:
            t = self.task
            params = {k: np.array(v, dtype=float) for k, v in self._run[key].params.items()}
            self._run[key] = self.runs.judged([params], t.duration, t.limit, t.noise_bound)[0]
            self._partial.discard(key)
        if key not in self._full:
            self._full[key] = self.complete(self._run[key])
        return self._full[key]

    def better(self, incumbent: Evaluation, keys: Sequence[tuple]) -> Evaluation:
        """``min([incumbent, *candidates], key=Evaluation.key)`` (the first of the least key), analysing
        only the candidates whose :meth:`bound` is below the least key so far."""
        best = incumbent
        for k in keys:
            if self.exhaustive or self.bound(k) < best.key():
                e = self.full(k)
                if e.key() < best.key():
                    best = e
        return best


def model_seed(setup: Setup, name: str, omega: float = SEED_OMEGA, caps: dict | None = None) -> dict[str, np.ndarray]:
    """The model-based starting gains (see :data:`SEED_OMEGA`; natural frequency ``omega``, rad/s), from the
    inertia diagonal at ``q0``; with ``caps`` (:func:`sensor_caps`) each capped gain is at most its cap."""
    from ..robot.dynamics import mass_matrix

    from ..controllers import model_b0

    spec = setup.controller_specs[name]
    ctype = type_of_spec(spec)
    ratio = (np.asarray(model_b0(setup.robot, setup.q0)) / np.asarray(setup.b0[name])
             if ctype.has_b0 and name in setup.b0 else None)
    seed = ctype.tuning.seed(spec, np.diag(mass_matrix(setup.robot, setup.q0)), ratio, omega)
    for k, (cap, _) in (caps or {}).items():
        if k in seed:
            seed[k] = np.minimum(np.asarray(seed[k], dtype=float), cap)
    return seed


def _bounds(kind: str, pname: str, j: int, params: dict, start: dict, h: float, max_wo_h: float,
            seed: dict | None = None, caps: dict | None = None) -> tuple[float, float, str, str]:
    """Hard ``(low, high)`` of one parameter of joint ``j`` (its :class:`~ladrc.controllers.Tunable`), and
    why each bound is there; ``caps``: :func:`sensor_caps`."""
    ctype = type_named(kind)
    t = ctype.tunable(pname)
    unit = f" {t.unit}" if t.unit else ""
    lo, hi = t.low, t.high
    why_lo, why_hi = f"{pname} >= {t.low:g}{unit}", f"{pname} <= {t.high:g}{unit}"
    if t.span is not None:
        ref = start[pname][j] if start[pname][j] > 0 else ctype.tuning.fallback(pname, j, params)
        if t.around_seed:  # around both the scenario's value and the model-based seed's
            r = ref if seed is None else float(seed[pname][j])
            a, b = min(ref, r) / t.span, max(ref, r) * t.span
            why_a, why_b = f"{pname} >= {a:.4g}", f"{pname} <= {b:.4g}"
        else:
            a, b = ref / t.span, ref * t.span
            why_a, why_b = f"{pname} >= start/{t.span:g}", f"{pname} <= start·{t.span:g}"
        if a > lo:
            lo, why_lo = a, why_a
        if b < hi:
            hi, why_hi = b, why_b
    if t.sampled:  # ω_o h <= max_wo_h, the other sampled factors held
        others = 1.0
        for o in ctype.tunables:
            if o.sampled and o.name != pname and o.name in params:
                others *= float(params[o.name][j])
        cap = max_wo_h / (h * others)
        if cap < hi:
            hi, why_hi = cap, f"the sampling bound wo·h <= {max_wo_h:g}"
    if caps and pname in caps:
        cap = float(caps[pname][0][j])
        if cap < hi:
            hi, why_hi = max(cap, lo), caps[pname][1]
    return lo, hi, why_lo, why_hi


def check_options(setup: Setup, name: str | None, *, duration: float | None = None, passes: int = DEFAULT_PASSES,
                  noise_share: float = DEFAULT_NOISE_SHARE, max_wo_h: float = DEFAULT_MAX_WO_H) -> tuple[str, float]:
    """:func:`tune`'s options checked (before anything runs): the controller to tune (default: the first
    LADRC, else the first controller) and the search runs' duration (s).

    Raises
    ------
    InputError
        An unknown controller, or a bad option value (the message names the option).
    """
    sc = setup.scenario
    if name is None:
        name = default_controller(setup.controller_specs)
    if name not in sc.controllers:
        raise InputError(f"--controller: no controller named {name!r} in scenario {sc.name!r} "
                         f"(available: {', '.join(sc.controllers)})")
    if not 1 <= passes <= MAX_PASSES:
        raise InputError(f"--passes: expected an integer from 1 to {MAX_PASSES}, got {passes}")
    if not (noise_share > 0 and math.isfinite(noise_share)):
        raise InputError(f"--noise-share: must be > 0, got {noise_share}")
    if not (max_wo_h > 0 and math.isfinite(max_wo_h)):
        raise InputError(f"--max-wo-h: must be > 0, got {max_wo_h}")
    duration = float(min(sc.duration, MAX_TUNE_DURATION) if duration is None else duration)
    if not (duration >= sc.sample_time and duration <= MAX_SEARCH_DURATION):
        raise InputError(f"--duration: must be from the sample time {sc.sample_time:g} s to {MAX_SEARCH_DURATION:g} s, "
                         f"got {duration}")
    return name, duration


def tune(setup: Setup, name: str | None = None, *, duration: float | None = None, passes: int = DEFAULT_PASSES,
         noise_share: float = DEFAULT_NOISE_SHARE, max_wo_h: float = DEFAULT_MAX_WO_H,
         torque_limit: np.ndarray | None = None, workers: int | None = None,
         progress: Progress | None = None, model: str | None = None, exhaustive: bool = False) -> TuneResult:
    """Tune controller ``name`` of a built scenario (see the module docstring).

    Parameters
    ----------
    setup : Setup
    name : str, optional
        Default: the scenario's first LADRC controller, else its first controller.
    duration : float, s, optional
        Length of the search runs (default ``min(scenario duration, MAX_TUNE_DURATION)``).
    passes : int
        Passes over the joints (step factor 2, then √2, ...).
    noise_share : float
        Torque-noise bound as a share of the torque limit.
    max_wo_h : float
        Sampling bound on ``ω_o h`` (LADRC).
    torque_limit : ndarray, shape (n,), N·m, optional
        Default :func:`torque_bound`.
    workers : int, optional
        Threads of the batch engine (default: every CPU).
    progress : callable, optional
        ``progress(stage, done, total)`` after every batch of runs.
    model : {"none", "gravity", "inverse-dynamics"}, optional
        LADRC only: tune with this ``model`` (:func:`with_model`); the start is the scenario's gains
        with it. Default: the scenario's. :func:`tune_models` compares several.
    exhaustive : bool
        Analyse every candidate's coupled loop and prepare every run on its own (:class:`Candidates`):
        the same result, slower; for checking the default evaluation.

    Raises
    ------
    InputError
        An unknown controller, or a bad option value.
    """
    sc = setup.scenario
    name, duration = check_options(setup, name, duration=duration, passes=passes, noise_share=noise_share,
                                   max_wo_h=max_wo_h)
    if model is not None:
        setup = with_model(setup, name, model)
    spec = setup.controller_specs[name]
    kind = spec.type
    n, h = setup.n, sc.sample_time
    limit = torque_bound(setup) if torque_limit is None else np.broadcast_to(
        np.asarray(torque_limit, dtype=float), (n,)).copy()
    noise_bound = noise_share * limit
    sensor, sensor_note = tuning_sensor(setup)
    tuned_model = model_key(spec)
    names = parameter_names(spec)
    start_p = start_parameters(setup, name)
    notes: list[str] = []
    caps = sensor_caps(kind, sensor, h, limit, noise_share)
    wo_h = fastest_rate_h(kind, start_p, h)
    if wo_h is not None:
        for j in np.flatnonzero(wo_h > max_wo_h):
            notes.append(f"joint {j + 1}: the scenario's wo·h = {wo_h[j]:.3g} is above the sampling bound "
                         f"{max_wo_h:g}; the search starts there and moves inside it")
    stability, set_note, plants = (), "", ()
    if sc.uncertainty is not None:
        mem, msetups = search_members(setup)
        corners = [(m, s) for m, s in zip(mem, msetups) if m.kind == "corner"]
        stability = tuple((s, linear_poses(s, LINEAR_POSES)) for _, s in corners)
        plants = (mem[0], *(m for m, _ in corners))
        runs = SetRuns(name, mem, msetups, workers)
    else:
        runs = (_StraightRuns if exhaustive else CandidateRuns)(setup, name, sensor, workers)
    seed_omegas = (SEED_OMEGA,) if sc.uncertainty is None else SET_SEED_OMEGAS + (CAPPED_SEED_OMEGAS if caps else ())
    task = Task(setup, name, kind, names, duration, limit, noise_bound, max_wo_h,
                linear_poses(setup, LINEAR_POSES), caps, stability,
                seed_omegas, plants, clip_seeds=sc.uncertainty is not None)
    with runs:
        cands = Candidates(task, runs, exhaustive=exhaustive)
        start, best, seed = _coordinate_search(cands, start_p, passes, notes, progress)
        chosen = len(notes), len(notes)  # where the final comparison's notes are: only the last one's stay

        def final_choice(best: Evaluation) -> tuple[Evaluation, Evaluation, Evaluation]:
            nonlocal chosen
            del notes[chosen[0]:chosen[1]]  # (what an earlier comparison kept, before a pass changed it)
            at = len(notes)
            out = _final_choice(cands, start, best, notes)
            chosen = at, len(notes)
            return out

        best, start_full, best_full = final_choice(best)
        for round_ in range(ALONG_ROUNDS + 1 if sc.uncertainty is not None else 0):
            bad = along_unstable(cands.task, best.params)
            if not bad:
                if round_:  # (the notes above said unstable: say how it ended; ladrc init copies them)
                    notes.append(f"along the whole reference (ladrc certify's check) the tuned gains are stable "
                                 f"after {round_} more pass(es)")
                break
            where = "; ".join(f"Re(s) {c.max_real_s:+.3g} 1/s at "
                              + ("the start pose" if math.isnan(c.t) else f"t = {c.t:.4g} s")
                              + f" (joint {c.joint}) on {c.member.kind} {c.member.index}" for c in bad)
            times = sorted({c.t for c in bad if not math.isnan(c.t)})
            if round_ == ALONG_ROUNDS or not times:
                notes.append(f"along the whole reference (ladrc certify's check) the tuned gains stay unstable after "
                             f"{round_} more pass(es): {where}")
                break
            joints = sorted({c.joint - 1 for c in bad})
            notes.append(f"along the whole reference (ladrc certify's check) the tuned gains are unstable: {where}; "
                         f"those poses join the search's and it runs one more pass over joint(s) "
                         f"{', '.join(str(j + 1) for j in joints)}")
            cands.add_poses(times)
            best = _extra_pass(cands, best, start_p, seed, 2.0 ** (0.5 ** (passes - 1)), round_ + 1, notes, progress,
                               joints)
            best, start_full, best_full = final_choice(best)
    made = cands.made + 2
    if sc.uncertainty is not None:
        made = runs.made
        set_note = (f"{len(mem)} members: the nominal plant, {len(corners)} corners, "
                    f"{len(mem) - 1 - len(corners)} interior draws (seed 0) of {_set_text(sc.uncertainty)}; the "
                    f"search's candidates judged on the nominal plant and the worst members met "
                    f"({len(runs.active)}: {', '.join(f'{mem[i].kind} {i}' for i in runs.active)}; the worst "
                    f"first, the others for a candidate that could still win), the final comparison on all; the "
                    f"coupled loop on the nominal plant and every corner; the peak |v| within the velocity limits")
    tuned = with_parameters(setup, name, {k: list(v) for k, v in best.params.items()}).resolved()
    return TuneResult(name, kind, start, best, start_full, best_full, limit, noise_bound, sensor, sensor_note,
                      duration, made, notes, tuned, tuned_model, set_note=set_note)


def _step(ctype: ControllerType, pname: str, x: float, f: float, k: int) -> float:
    """``k`` steps of the search's factor ``f`` from ``x``: ``x · f^k`` on a ``log`` tunable, ``x + k (f − 1) |x|``
    on a ``linear`` one (the same first step, then even ones)."""
    if ctype.tunable(pname).scale == "log":
        return x * f**k
    return x + k * (f - 1.0) * abs(x)


def _widen(ctype: ControllerType, pname: str, x: float, f: float, up: bool) -> float:
    """One step of :func:`_step` beyond the edge ``x`` (``up``: above it)."""
    if ctype.tunable(pname).scale == "log":
        return x * f if up else x / f
    return x + (1.0 if up else -1.0) * (f - 1.0) * abs(x)


def model_key(spec) -> str | None:
    """The table's ``model`` (the model terms it asks for: a key of the types that have one, LADRC's), or
    ``None`` for a type whose table has no such key (PID)."""
    return spec.model if "model" in type(spec).model_fields else None


def _steps(ctype: ControllerType, pname: str, j: int, params: dict, x0: float, f: float) -> list[float]:
    """The five values of a parameter a pass tries, around ``x0`` (its type's ``tuning.fallback`` when 0)."""
    base = x0 if x0 > 0 else ctype.tuning.fallback(pname, j, params)
    return [_step(ctype, pname, base, f, k) for k in (-2, -1, 0, 1, 2)]


def _coordinate_search(cands: Candidates, start_p: dict, passes: int, notes: list[str],
                       progress: Progress | None) -> tuple[Evaluation, Evaluation, dict]:
    """The search of the module docstring from the scenario's gains ``start_p``: ``(start, best, seed)``, the
    first two complete, ``seed`` the model-based seed the bounds are taken around; the edges it meets are
    appended to ``notes``."""
    t = cands.task
    setup, name = t.setup, t.name
    evaluate = _counted(cands, progress, passes * setup.n * len(t.names))
    seeds = {w: model_seed(setup, name, w, t.caps if t.clip_seeds else None) for w in t.seed_omegas}
    cands.widen_set(start_p)  # (an uncertainty set: the members worst for the scenario's gains)
    start = cands.full(evaluate([start_p], "scenario gains")[0])
    widened = False  # the set widened since ``start`` was judged
    best = cands.better(start, evaluate(list(seeds.values()), "model-based seed"))
    omega = None if best is start else next(w for w, p in seeds.items()
                                            if t.params_key(p) == t.params_key(best.params))
    seed = seeds[t.seed_omegas[0] if omega is None else omega]
    if omega is not None:
        notes.append(f"the search starts from the model-based seed (natural frequency {omega:g} rad/s), "
                     f"which does better than the scenario's gains")
        cands.milestones.append((f"the model-based seed ({omega:g} rad/s)", best))
        if cands.widen_set(best.params):
            start = cands.full(evaluate([start_p], "scenario gains")[0])
            best = cands.better(start, evaluate([best.params], "model-based seed"))
    for pas in range(passes):
        f = 2.0 ** (0.5 ** pas)
        best = _pass(cands, best, start_p, seed, f, f"pass {pas + 1}/{passes}", pas == passes - 1, notes, evaluate)
        cands.milestones.append((f"the incumbent after pass {pas + 1}", best))
        if cands.widen_set(best.params):  # a member worse than those searched on: searched on from now
            widened = True
            best = cands.full(evaluate([best.params], f"pass {pas + 1}/{passes}: the set's worst member")[0])
    if widened:  # the scenario's gains judged on the same members as the tuned ones
        start = cands.full(evaluate([start_p], "scenario gains")[0])
    return start, best, seed


def _final_choice(cands: Candidates, start: Evaluation, best: Evaluation,
                  notes: list[str]) -> tuple[Evaluation, Evaluation, Evaluation]:
    """The scenario's gains (``start``) and the search's (``best``) over the whole scenario on every search
    member; over a set, when the search's do worse there, the best of the milestones (the incumbents after
    the seed and each pass) no worse than the scenario's; and the scenario's gains when the chosen ones
    still do worse (a ``# note:`` says which was kept). Returns ``(best, start_full, best_full)``."""
    t, runs = cands.task, cands.runs
    sc = t.setup.scenario
    limit, noise_bound = t.limit, t.noise_bound
    params = [start.params, best.params]
    start_full, best_full = (cands.complete(e) for e in runs.judged(params, sc.duration, limit, noise_bound,
                                                                     every=True))
    if sc.uncertainty is not None and best_full.key() > start_full.key() and cands.milestones:
        # over a set, the search runs may miss what the whole run meets (a reference longer than them):
        # the incumbents of the earlier passes are the fallbacks before the scenario's gains
        steps = [(label_, e) for label_, e in cands.milestones if e.params not in (best.params, start.params)]
        steps = list({t.params_key(e.params): (label_, e) for label_, e in reversed(steps)}.values())
        fulls = [cands.complete(e) for e in runs.judged([e.params for _, e in steps], sc.duration, limit,
                                                         noise_bound, every=True)]
        pick = min(range(len(steps)), key=lambda i: fulls[i].key(), default=None)
        if pick is not None and fulls[pick].key() <= start_full.key():
            notes.append(f"over the whole {sc.duration:g} s the tuned gains did worse than {steps[pick][0]} "
                         f"(violation {best_full.violation:.3g}, cost {best_full.cost:.4g} rad against "
                         f"{fulls[pick].violation:.3g}, {fulls[pick].cost:.4g} rad): kept those")
            best, best_full = steps[pick][1], fulls[pick]
    if best_full.key() > start_full.key():
        notes.append(f"over the whole {sc.duration:g} s the tuned gains did worse than the scenario's "
                     f"(violation {best_full.violation:.3g}, cost {best_full.cost:.4g} rad against "
                     f"{start_full.violation:.3g}, {start_full.cost:.4g} rad): kept the scenario's")
        best, best_full = start, start_full
    return best, start_full, best_full


def _extra_pass(cands: Candidates, best: Evaluation, start_p: dict, seed: dict, f: float, round_: int,
                notes: list[str], progress: Progress | None, joints: Sequence[int]) -> Evaluation:
    """One more pass of the search (step factor ``f``) from ``best`` over ``joints`` (0-based), judged with
    the poses :meth:`Candidates.add_poses` added; a milestone, and the set widened on its result, as after
    every pass."""
    label = f"pass along the reference {round_}/{ALONG_ROUNDS}"
    evaluate = _counted(cands, progress, len(joints) * len(cands.task.names))
    best = cands.full(evaluate([best.params], label)[0])
    best = _pass(cands, best, start_p, seed, f, label, False, notes, evaluate, joints)
    cands.milestones.append((f"the incumbent after the {label}", best))
    if cands.widen_set(best.params):
        best = cands.full(evaluate([best.params], f"{label}: the set's worst member")[0])
    return best


def _counted(cands: Candidates, progress: Progress | None, total: int) -> Callable[[list[dict], str], list[tuple]]:
    """``evaluate(plist, stage)`` of a search: :meth:`Candidates.evaluate`, then ``progress(stage, done,
    total)``, ``done`` the (joint, parameter) stages begun so far (those whose name has ``", joint "``; the
    re-judging stages between them are not counted), ``total`` theirs."""
    count = {"stage": "", "done": 0}

    def evaluate(plist: list[dict], stage: str) -> list[tuple]:
        if stage != count["stage"] and ", joint " in stage:  # (a new joint and parameter of a pass)
            count["stage"], count["done"] = stage, count["done"] + 1
        keys = cands.evaluate(plist)
        if progress is not None:
            progress(stage, count["done"], total)
        return keys

    return evaluate


def _copy_params(p: dict) -> dict:
    return {k: np.array(v, dtype=float) for k, v in p.items()}


def _pass(cands: Candidates, best: Evaluation, start_p: dict, seed: dict, f: float, label: str, last: bool,
          notes: list[str], evaluate: Callable[[list[dict], str], list[tuple]],
          joints: Sequence[int] | None = None) -> Evaluation:
    """One pass of the coordinate search (the module docstring) with step factor ``f`` from ``best``: every
    joint (or those of ``joints``, 0-based), every parameter; ``last``: note the parameters that end on a hard
    bound. Returns the new best."""
    t = cands.task
    kind, names, h = t.kind, t.names, t.setup.scenario.sample_time
    ctype = type_named(kind)
    widened = 0
    for j in (range(t.setup.n) if joints is None else joints):
        for pname in names:
            stage = f"{label}, joint {j + 1}/{t.setup.n}, {pname}"
            cur = _copy_params(best.params)
            lo, hi, why_lo, why_hi = _bounds(kind, pname, j, cur, start_p, h, t.max_wo_h, seed, t.caps)
            x0 = cur[pname][j]
            values = sorted({float(np.clip(v, lo, hi)) for v in _steps(ctype, pname, j, cur, x0, f)} | {float(x0)})
            trials = []
            for v in values:
                p = _copy_params(cur)
                p[pname][j] = v
                trials.append(p)
            best = cands.better(best, evaluate(trials, stage))
            widened = 0
            while True:
                bv = best.params[pname][j]
                tried = sorted(values)
                if bv == tried[-1] and bv < hi * (1 - 1e-12):
                    nv = float(min(_widen(ctype, pname, bv, f, True), hi))
                elif bv == tried[0] and bv > lo * (1 + 1e-12) and bv > 0:
                    nv = float(max(_widen(ctype, pname, bv, f, False), lo))
                else:
                    break
                p = _copy_params(best.params)
                p[pname][j] = nv
                values.append(nv)
                widened += 1
                e = cands.better(best, evaluate([p], stage))
                if e is best:
                    break
                best = e
            bv = best.params[pname][j]
            if widened and bv not in (lo, hi):
                notes.append(f"{label.split('/')[0]}, joint {j + 1} {pname}: optimum on the edge of its first range; "
                             f"widened {widened} step(s) to {bv:.4g}")
            if last:
                if math.isclose(bv, hi, rel_tol=1e-9):
                    notes.append(f"joint {j + 1} {pname}: optimum at the bound {bv:.4g} ({why_hi}); stopped there")
                elif math.isclose(bv, lo, rel_tol=1e-9):
                    notes.append(f"joint {j + 1} {pname}: optimum at the bound {bv:.4g} ({why_lo}); stopped there")
    return best


def tune_models(setup: Setup, name: str | None, models: Sequence[str], **kwargs) -> TuneResult:
    """:func:`tune` once per LADRC ``model`` in ``models`` (the same search each time), and the best of
    them over the whole scenario (:meth:`Evaluation.key` of ``best_full``); its notes list every model's
    result, and :attr:`TuneResult.by_model` holds them all. Its ``start`` and ``start_full`` are the
    scenario's own controller (its gains and model) when that model is among ``models``, so the result
    is no worse than the scenario. ``kwargs``: :func:`tune`'s options."""
    if not models:
        raise InputError("--model: no model to tune")
    if name is None:
        name = default_controller(setup.controller_specs)
    results = {m: tune(setup, name, model=m, **kwargs) for m in models}
    pick = min(results, key=lambda m: results[m].best_full.key())
    own = model_key(setup.controller_specs[name])
    lines = [f"model {m}: tuned Σ rms_error {r.best_full.cost:.4g} rad, violation {r.best_full.violation:.3g}, "
             f"coupled loop slowest Re(s) {r.best_full.linear_growth:+.3g} 1/s (scenario's gains with it: "
             f"{r.start_full.cost:.4g} rad, violation {r.start_full.violation:.3g})" for m, r in results.items()]
    lines.append(f"picked model = {pick!r}" + ("" if own in results else
                 f"; the scenario's own model {own!r} was not among those tuned"))
    best = dataclasses.replace(results[pick], notes=[*results[pick].notes, *lines], by_model=results)
    if own in results:  # "scenario gains" are the scenario's own controller, its model included
        best = dataclasses.replace(best, start=results[own].start, start_full=results[own].start_full)
    return best


def _vec(v) -> str:
    return "[" + ", ".join("inf" if math.isinf(float(x)) else f"{float(x):.4g}" for x in v) + "]"


def summary(result: TuneResult) -> str:
    """The evidence, as ``#`` comment lines (the head of the written TOML and the command's output)."""
    r = result
    status = lambda e: ("within the limits" if e.feasible  # noqa: E731
                        else ("diverged" if e.diverged else
                              f"violation {e.violation:.3g}: torque or noise limits, the wo·h bound or an unstable "
                              f"coupled loop; see below"))
    what = f"{label(r.kind)}" + (f", model = {r.model!r}" if r.model is not None else "")
    runs = r.evaluations + sum(x.evaluations for m, x in r.by_model.items() if m != r.model)
    lines = [f"# ladrc tune: {r.controller} ({what}), {runs} runs of {r.duration:g} s"
             + (f" over {len(r.by_model)} models" if r.by_model else "")
             + ", then both gain sets over the whole scenario",
             f"# limits: max |tau_cmd| <= {_vec(r.torque_limit)} N·m; rms(Δtau)/√2 <= {_vec(r.max_torque_noise)} N·m; "
             f"{r.sensor_note}",
             f"# scenario gains: Σ rms_error {r.start_full.cost:.4g} rad ({status(r.start_full)})",
             f"# tuned gains:    Σ rms_error {r.best_full.cost:.4g} rad ({status(r.best_full)})",
             f"# tuned: max |tau_cmd| {_vec(r.best_full.max_torque)} N·m, rms(Δtau)/√2 {_vec(r.best_full.torque_noise)} N·m",
             f"# coupled linearized loop at the start pose and {LINEAR_POSES} poses along the reference: slowest "
             f"Re(s) {r.start_full.linear_growth:+.3g} 1/s with the scenario's gains, {r.best_full.linear_growth:+.3g} 1/s "
             f"tuned ({'stable' if r.best_full.linear_growth < 0 else 'UNSTABLE'})"]
    if r.set_note:  # the worst case over the set, and the nominal plant, instead of one plant's numbers
        both = lambda e: (f"nominal Σ rms_error {e.nominal_cost:.4g} rad, worst {e.cost:.4g} rad on "  # noqa: E731
                          f"{e.worst_member} ({status(e)})")
        lines[4] = lines[4].replace("# tuned: max", "# tuned, over the set: max")
        lines[5] = lines[5].replace("along the reference:", "along the reference, nominal plant and corners:")
        lines[2:4] = [f"# uncertainty set: {r.set_note}",
                      f"# scenario gains: {both(r.start_full)}",
                      f"# tuned gains:    {both(r.best_full)}"]
    for k, v in r.best.params.items():
        lines.append(f"# {k} = {_vec(v)}")
    lines += [f"# note: {msg}" for msg in r.notes]
    if not r.best_full.feasible:
        lines.append("# WARNING: no candidate met every limit; these gains exceed them least")
    return "\n".join(lines) + "\n"
