"""A tuning helper: ``ω_c`` and ``ω_o/ω_c`` per joint for the best tracking within torque and noise limits.

The search is a coordinate search over fixed candidate grids: joint by joint,
every candidate ``wc_j`` of :data:`DEFAULT_WC_GRID` (and the current value),
then every ``wo_ratio_j`` of :data:`DEFAULT_WO_RATIOS`, each candidate run on
the same few sampled plants; the best candidate is kept before moving on to the
next joint. ``passes`` repeats the sweep over the joints.

A candidate is judged by

* its **cost**: the mean over the plants of the summed rms_error (rad);
* its **violation**: the sum over the joints of ``max(0, peak/limit - 1)``, ``peak``
  being the worst plant's peak commanded torque ``max |tau_cmd|`` against
  ``torque_limit``, plus the same sum for the torque noise ``rms(Δtau)/√2`` (the
  sample-to-sample jitter that measurement noise puts on the torque) against
  ``max_torque_noise``, the runs having the sensor noise ``noise_std``; a run that
  diverges has an infinite violation. (A sum, not a maximum, so that lowering one
  joint's excess counts while another joint is still over its limit.)

Candidates compare by violation first, then by cost: a feasible candidate always
beats an infeasible one, and among infeasible ones the search moves towards the
limits. The plants are the first draws of a study's ``[sweep.vary]`` when the
scenario is a study file, else :data:`DEFAULT_PLANTS` (payload and friction).
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..analysis import compute_metrics
from ..errors import ScenarioError
from ..scenario import build, builtin_names, builtin_text, parse_scenario
from ..scenario.load import LoadedScenario
from .sweep import Study, StudyError, _with_link_masses, engine_runner, sample_table, study_from_data, variant

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Candidate closed-loop bandwidths ω_c (rad/s), tried on each joint (with its current value).
DEFAULT_WC_GRID = (1.0, 2.0, 3.0, 5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0, 100.0)
#: Candidate observer ratios ω_o/ω_c (the paper recommends 5…10).
DEFAULT_WO_RATIOS = (3.0, 5.0, 8.0, 10.0)
#: Plant variations used when the scenario is not a study file.
DEFAULT_PLANTS = {"robot.payload_mass": {"dist": "uniform", "low": 0.0, "high": 2.0},
                  "robot.viscous_friction": {"dist": "uniform", "low": 0.5, "high": 2.0, "scale": True}}
#: Default bound on the torque noise, as a share of the torque limit.
DEFAULT_NOISE_SHARE = 0.05

#: ``map_fn(function, argument_tuples) -> list of results``: how candidates are evaluated.
MapFn = Callable[[Callable, list[tuple]], list]


@dataclass(frozen=True)
class Evaluation:
    """One candidate on every plant.

    Attributes
    ----------
    wc, wo_ratio : tuple of float, length n
    cost : float, rad
        Mean over the plants of the summed rms_error (``inf`` if a run diverged).
    violation : float
        See the module docstring (0: within every limit; a sum of relative excesses).
    max_torque : ndarray, shape (n,), N·m
        Peak commanded torque, worst plant.
    torque_noise : ndarray, shape (n,), N·m
        ``rms(Δtau)/√2``, worst plant.
    """

    wc: tuple[float, ...]
    wo_ratio: tuple[float, ...]
    cost: float
    violation: float
    max_torque: np.ndarray
    torque_noise: np.ndarray

    @property
    def feasible(self) -> bool:
        """Within the torque and noise limits on every plant."""
        return self.violation == 0.0

    def key(self) -> tuple[float, float]:
        """Sort key: violation first, then cost."""
        return (self.violation, self.cost)


@dataclass(frozen=True)
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes
    ----------
    controller : str
    best, start : Evaluation
        The tuned gains and the scenario's own.
    torque_limit, max_torque_noise : ndarray, shape (n,), N·m (``inf``: none)
    noise_std : float, rad
    plants : ndarray, shape (K, P)
        The plants' varied values, columns :attr:`plant_keys`.
    plant_keys : tuple of str
    duration : float, s
    evaluations : int
        Candidates evaluated (each on every plant).
    scenario : str
    """

    controller: str
    best: Evaluation
    start: Evaluation
    torque_limit: np.ndarray
    max_torque_noise: np.ndarray
    noise_std: float
    plants: np.ndarray
    plant_keys: tuple[str, ...]
    duration: float
    evaluations: int
    scenario: str


def _read_scenario(spec: str | Path) -> tuple[dict, str, str, Path]:
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        try:
            text = p.read_text()
        except OSError as exc:
            raise ScenarioError(f"scenario: cannot read {str(p)!r} ({exc.strerror})") from None
        source, folder = str(p), p.resolve().parent
    elif str(spec) in builtin_names():
        text, source, folder = builtin_text(str(spec)), f"builtin:{spec}", Path.cwd()
    else:
        raise ScenarioError(f"scenario: no file {str(p)!r} and no built-in scenario of that name "
                            f"(built-in: {', '.join(builtin_names())})")
    try:
        return tomllib.loads(text), text, source, folder
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML ({exc})") from None


def plants_study(spec: str | Path, controller: str | None, plants: int, seed: int | None,
                 engine: str | None = None) -> tuple[Study, str]:
    """The study whose first ``plants`` draws are the tuning plants, and the controller to tune."""
    data, text, source, folder = _read_scenario(spec)
    if "sweep" not in data:
        data = copy.deepcopy(data)
        data["sweep"] = {"samples": plants, "seed": 0 if seed is None else seed,
                         "tolerance": {"rms_error": math.inf}, "vary": copy.deepcopy(DEFAULT_PLANTS)}
    else:
        data = copy.deepcopy(data)
        sweep = data["sweep"]
        if isinstance(sweep, dict):
            sweep.pop("controllers", None)
            if seed is not None:
                sweep["seed"] = seed
            # the gains being tuned are not plant variations
    study = study_from_data(data, text, source, folder, samples=plants, engine=engine)
    ladrcs = [c for c, d in study.nominal["controllers"].items() if d["type"] == "ladrc"]
    if controller is None:
        if not ladrcs:
            raise StudyError(f"{source}: controllers: no LADRC controller to tune")
        controller = ladrcs[0]
    elif controller not in ladrcs:
        raise StudyError(f"--controller: {controller!r} is not a LADRC controller of {source} "
                         f"(LADRC controllers: {', '.join(ladrcs) or 'none'})")
    return study, controller


def evaluate(study: Study, controller: str, values: Sequence[float], wc: Sequence[float],
             wo_ratio: Sequence[float], duration: float, noise_std: float) -> tuple[np.ndarray, np.ndarray,
                                                                                 np.ndarray, str | None]:
    """One candidate on one plant.

    Returns
    -------
    rms_error : ndarray, shape (n,), rad (``inf`` if diverged)
    max_torque : ndarray, shape (n,), N·m: peak of the command before any limit
    torque_noise : ndarray, shape (n,), N·m: ``rms(Δtau)/√2`` of the applied torque
    diverged : str or None
    """
    d, masses = variant(study, values)
    d["duration"] = float(duration)
    c = d["controllers"][controller]
    c["wc"] = [float(x) for x in wc]
    c.pop("wo", None)
    c["wo_ratio"] = [float(x) for x in wo_ratio]
    d["controllers"] = {controller: c}
    d["sensors"]["noise_std"] = float(noise_std)
    setup = build(LoadedScenario(parse_scenario(d, f"{study.source} (tune)"), study.base_dir, study.source))
    if masses is not None:
        setup = _with_link_masses(setup, masses)
    run, _ = engine_runner(study.engine)
    r = run(setup, controller)
    n = study.n
    if r.diverged:
        return np.full(n, np.inf), np.full(n, np.inf), np.full(n, np.inf), str(r.diverged)
    cmd = r.tau if r.tau_cmd is None else r.tau_cmd
    jitter = (np.sqrt(np.mean(np.diff(r.tau, axis=0) ** 2, axis=0)) / math.sqrt(2.0) if r.tau.shape[0] > 1
              else np.zeros(n))
    return compute_metrics(r).rms_error, np.abs(cmd).max(axis=0), jitter, None


def _evaluate_star(args: tuple):
    return evaluate(*args)


def _serial_map(fn: Callable, args: list[tuple]) -> list:
    return [fn(a) for a in args]


def tune(spec: str | Path, *, controller: str | None = None, plants: int = 3, seed: int | None = None,
         duration: float | None = None, wc_grid: Sequence[float] = DEFAULT_WC_GRID,
         wo_ratios: Sequence[float] = DEFAULT_WO_RATIOS, passes: int = 1, torque_limit: Sequence[float] | float | None = None,
         noise_std: float | None = None, max_torque_noise: Sequence[float] | float | None = None,
         engine: str | None = None, map_fn: MapFn | None = None,
         progress: Callable[[int, int], None] | None = None) -> TuneResult:
    """Search ``wc`` and ``wo_ratio`` per joint of one LADRC controller (see the module docstring).

    Parameters
    ----------
    spec : str or Path
        A scenario (path or built-in name), or a study file (its ``[sweep.vary]`` gives the plants).
    controller : str, optional
        The LADRC controller to tune (default: the scenario's first).
    plants : int
        Number of sampled plants every candidate runs on.
    seed : int, optional
        Seed of the plant draws (default: the study's, or 0).
    duration : float, s, optional
        Length of each run (default ``min(scenario duration, 4 s)``).
    wc_grid, wo_ratios : sequences of float
        Candidates tried on each joint.
    passes : int
        Sweeps over the joints.
    torque_limit : float or sequence of float, N·m, optional
        Bound on the peak commanded torque (default: the scenario's
        ``robot.joints.torque_limit``, else the URDF's effort limits).
    noise_std : float, rad, optional
        Measurement noise of the runs (default: the scenario's ``sensors.noise_std``).
    max_torque_noise : float or sequence of float, N·m, optional
        Bound on ``rms(Δtau)/√2`` (default :data:`DEFAULT_NOISE_SHARE` × the torque limit).
    engine : {"auto", "compiled", "pinocchio"}, optional
        The simulator (default: the study's, else ``"auto"``; see :func:`~.sweep.engine_runner`).
    map_fn : callable, optional
        ``map_fn(function, list of argument tuples)`` (default: in this process); the
        command line passes a Dask client's map.
    progress : callable, optional
        ``progress(done, total)`` in candidate evaluations.
    """
    if plants < 1:
        raise StudyError(f"--plants: must be >= 1, got {plants}")
    if passes < 1:
        raise StudyError(f"--passes: must be >= 1, got {passes}")
    wc_grid = tuple(float(x) for x in wc_grid)
    wo_ratios = tuple(float(x) for x in wo_ratios)
    if not wc_grid or any(not (x > 0 and math.isfinite(x)) for x in wc_grid):
        raise StudyError(f"--wc-grid: values must be finite and > 0, got {list(wc_grid)}")
    if not wo_ratios or any(not (x > 0 and math.isfinite(x)) for x in wo_ratios):
        raise StudyError(f"--wo-ratios: values must be finite and > 0, got {list(wo_ratios)}")
    study, controller = plants_study(spec, controller, plants, seed, engine)
    n = study.n
    nom = study.nominal
    c = nom["controllers"][controller]
    duration = float(min(nom["duration"], 4.0) if duration is None else duration)
    if not duration > 0:
        raise StudyError(f"--duration: must be > 0, got {duration}")
    noise = float(nom["sensors"]["noise_std"] if noise_std is None else noise_std)
    if not (noise >= 0 and math.isfinite(noise)):
        raise StudyError(f"--noise-std: must be >= 0, got {noise}")
    if torque_limit is None:
        limit = nom["robot"].get("joints", {}).get("torque_limit")
        if limit is None:
            setup = build(LoadedScenario(parse_scenario(nom, study.source), study.base_dir, study.source))
            limit = setup.plant.rigid_equivalent.effort_limit
    else:
        limit = torque_limit
    limit = np.broadcast_to(np.asarray(limit, dtype=float), (n,)).copy()
    if np.any(~(limit > 0)):
        raise StudyError(f"--torque-limit: values must be > 0, got {limit.tolist()}")
    noise_bound = (DEFAULT_NOISE_SHARE * limit if max_torque_noise is None
                   else np.broadcast_to(np.asarray(max_torque_noise, dtype=float), (n,)).copy())
    values = sample_table(study, np.arange(plants) * study.grid_points)
    run_map = map_fn or _serial_map
    cache: dict[tuple, Evaluation] = {}
    done = [0]
    total = 1 + passes * n * (len(wc_grid) + len(wo_ratios))

    def judge(cands: list[tuple[tuple[float, ...], tuple[float, ...]]]) -> list[Evaluation]:
        new = [k for k in dict.fromkeys(cands) if k not in cache]
        args = [(study, controller, v, k[0], k[1], duration, noise) for k in new for v in values]
        outs = run_map(_evaluate_star, args) if args else []
        for i, k in enumerate(new):
            rows = outs[i * plants:(i + 1) * plants]
            rms = np.array([r[0] for r in rows])
            peak = np.array([r[1] for r in rows]).max(axis=0)
            jit = np.array([r[2] for r in rows]).max(axis=0)
            if any(r[3] is not None for r in rows):
                cost, viol = math.inf, math.inf
            else:
                cost = float(np.mean(rms.sum(axis=1)))
                with np.errstate(invalid="ignore", divide="ignore"):
                    over = np.concatenate([np.where(np.isinf(limit), 0.0, peak / limit - 1.0),
                                           np.where(np.isinf(noise_bound), 0.0,
                                                    jit / np.where(noise_bound > 0, noise_bound, 1.0) - 1.0)])
                viol = float(np.sum(np.maximum(0.0, np.nan_to_num(over, nan=0.0))))
            cache[k] = Evaluation(k[0], k[1], cost, viol, peak, jit)
        done[0] += len(new)
        if progress is not None:
            progress(min(done[0], total), total)
        return [cache[k] for k in cands]

    wc0 = tuple(float(x) for x in c["wc"])
    ratio0 = tuple(float(x) for x in (c["wo_ratio"] if "wo_ratio" in c else
                                      ([w / x for w, x in zip(c["wo"], c["wc"])] if "wo" in c else [5.0] * n)))
    start = judge([(wc0, ratio0)])[0]
    best = start
    for _ in range(passes):
        for j in range(n):
            for axis, grid in ((0, wc_grid), (1, wo_ratios)):
                cands = []
                for g in dict.fromkeys(grid + ((best.wc, best.wo_ratio)[axis][j],)):
                    vec = list((best.wc, best.wo_ratio)[axis])
                    vec[j] = g
                    cands.append((tuple(vec), best.wo_ratio) if axis == 0 else (best.wc, tuple(vec)))
                best = min(judge(cands), key=Evaluation.key)
    return TuneResult(controller, best, start, limit, noise_bound, noise, values, study.parameter_keys, duration,
                      len(cache), study.name)


def _num(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.6g}"


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(_num(float(x)) for x in v) + "]"


def fragment(result: TuneResult) -> str:
    """The tuned gains as a TOML fragment for the scenario, with the evidence as comments."""
    b, s = result.best, result.start
    status = lambda e: ("within the limits" if e.feasible  # noqa: E731
                        else f"limits exceeded, relative excesses summing to {e.violation:.3g}")
    plants = ", ".join(f"{k} {_num(result.plants[:, i].min())}…{_num(result.plants[:, i].max())}"
                       for i, k in enumerate(result.plant_keys))
    lines = [f"# ladrc tune: {result.controller} of {result.scenario}, {len(result.plants)} plant(s) ({plants}), "
             f"{result.duration:g} s runs, {result.evaluations} candidates",
             f"# limits: max |tau_cmd| <= {_vec(result.torque_limit)} N·m; rms(Δtau)/√2 <= "
             f"{_vec(result.max_torque_noise)} N·m with noise_std = {_num(result.noise_std)} rad",
             f"# mean Σ rms_error: scenario gains {_num(s.cost)} rad ({status(s)}) -> tuned {_num(b.cost)} rad "
             f"({status(b)})",
             f"# tuned: max |tau_cmd| {_vec(np.round(b.max_torque, 3))} N·m, rms(Δtau)/√2 "
             f"{_vec(np.round(b.torque_noise, 4))} N·m"]
    if not b.feasible:
        lines.append("# WARNING: no candidate met every limit; these gains exceed them least")
    lines += [f"[controllers.{result.controller}]", f"wc = {_vec(b.wc)}", f"wo_ratio = {_vec(b.wo_ratio)}",
              "# (remove any `wo = ...` line of this table: wo and wo_ratio exclude each other)"]
    return "\n".join(lines) + "\n"
