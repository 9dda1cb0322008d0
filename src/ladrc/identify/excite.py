"""An excitation scenario whose log identifies well and stays within the arm's limits (``ladrc identify --excite``).

There is no open-loop torque input in a scenario (a disturbance would not be in the logged
``tau``), so the joints are excited through a controller, ``EXCITE``, on a chirp reference: joint
``j`` (of the chosen ones, in order) sweeps ``q0_j + A_j sin(φ(t))`` during its own window of
``duration`` seconds while the other joints hold their start angles. The chirp's frequency rises
exponentially from ``f0`` to ``f1`` (Hz), so that every decade gets the same time; its amplitude is
about ``min(A_j, a_j/(2πf)², v_j/(2πf))`` (a smooth minimum; constant stroke at low frequency,
constant acceleration ``a_j`` and velocity ``v_j`` above), tapered (raised cosine) over the first
and last 5 % of the window.

**The controller** is LADRC with the tracking law (``feedforward = true``), ``wc = 2π f_ctrl``
(default ``f_ctrl = f1/2``), ``wo_ratio = 5``: the first of these laws whose coupled loop is stable
along the path (check 1 below):

* ``"decentralized"``: ``model = "gravity"`` (the nominal model's gravity and viscous friction
  added, so the start pose is held from the first sample: without it the observer's start-up
  transient saturated the paper arm's joint 3 at its bent start pose), ``b0_j = 1/D_jj(q0)`` (CRBA
  at the start pose): the input gain of joint ``j`` while the other joints are held, which is what
  the excitation excites and what :func:`~ladrc.identify.identify_joint` estimates;
* ``"inverse-dynamics"``: ``model = "inverse-dynamics"``, ``τ = D̂(q) a + n̂(q, ẑ2)`` with the
  controller's nominal model: the joints are decoupled, each sees ``q̈ ≈ a``. Needed where the
  joints' coupling defeats a decentralized loop: on the Panda at its start pose ``b0_j = 1/D_jj``
  gives ``Re(s) = +122 1/s`` (joints 1 and 3 nearly aligned, so ``D⁻¹ diag(D)`` has a large
  eigenvalue) and ``b0 = [D⁻¹]_jj`` ``+2.5 1/s``;
* each LADRC of the scenario, as it is, with ``feedforward = true`` (the reference does not change
  the loop): where the scenario's own tuning is the one that is stable on the arm.

The reference's acceleration is fed forward, so the joint follows the chirp over most of its range,
and the joints not excited are held at their start angles by feedback. A PID on the same chirp was
tried first, on the paper arm: with a 16-bit encoder its derivative turns each encoder step into
about 90 N·m of torque on joint 1, and the closed-loop correlation biased the viscous friction by
2–180 % depending on the window (``docs/identify.md``).

**Limits**, each with the margin :data:`LIMIT_SHARE` (80 %): ``A_j`` starts at ``amplitude`` (rad),
capped to 80 % of the room to the joint's position limits; ``v_j`` is 80 % of the URDF velocity
limit; ``a_j = 0.5 (0.8 · torque limit − |G_j(q0)|) / D_jj`` (at least a tenth of the limit's
worth; ``G_j`` the gravity torque at ``q0``; the scenario's torque limit, else the URDF effort;
none without either). A start pose whose gravity already takes 80 % of a joint's torque limit is
refused.

**Checks before the scenario is written back**:

1. the coupled closed loop (:func:`ladrc.analysis.coupled.coupled_stability`: the whole sampled
   loop on the coupled arm, linearized about the reference's angle, velocity and acceleration) at
   the start pose and :data:`POSES_PER_JOINT` poses per joint window, evenly spaced in time; an
   unstable pose is refused (:class:`~ladrc.errors.InputError` naming the time, the joint excited
   then and the joint the unstable mode is mostly on);
2. the scenario simulated on the compiled engine: every joint's peak ``|tau|`` and ``|v|`` over the
   whole run against 80 % of its limits. A window (the joint excited in it) in which some joint
   goes over gets that joint's ``A_j``, ``a_j`` and ``v_j`` divided by the worst factor (for the
   torque, its part above the start pose's gravity against the room left by that gravity; for the
   speed, the ratio; times :data:`SAFETY`), and the run repeats (at most :data:`MAX_ROUNDS` runs).
   Still over after them: refused, naming the joint, its peak against its limit and the window's
   joint. A refusal removes the files written so far.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..controllers.ladrc import DEFAULT_WO_RATIO
from ..errors import InputError
from ..files import write_output
from ..files import MAX_CSV_BYTES
from ..limits import MAX_AMPLITUDE, MAX_EXCITE_DURATION
from ..scenario.budget import CSV_BYTES_PER_NUMBER

EXCITE_NAME = "EXCITE"
#: The files :func:`excitation_scenario` writes in its output folder: the scenario, its reference.
EXCITE_FILES = ("excite.toml", "excite_reference.csv")
#: Simulated runs of the excitation at most (the first and its amplitude corrections).
MAX_ROUNDS = 6
#: The excitation keeps every joint's peak torque and speed below this share of its limit.
LIMIT_SHARE = 0.8
#: Poses of the coupled-loop check per joint window.
POSES_PER_JOINT = 20
#: A correction overshoots by this factor, so that the next run lands under the limits, not on them.
SAFETY = 1.05


@dataclass(frozen=True)
class Excitation:
    """The excitation's design and what its simulated run reached.

    Attributes
    ----------
    joints : list of int (1-based), excited in this order
    law : str: ``EXCITE``'s law, ``"decentralized"``, ``"inverse-dynamics"`` or ``"the scenario's NAME"``
    amplitude : ndarray, shape (n,), rad (0 for joints not excited)
    max_acceleration : ndarray, shape (n,), rad/s² (``inf``: none)
    max_velocity : ndarray, shape (n,), rad/s: the reference's velocity bound (``inf``: none)
    duration : float, s per joint
    f0, f1, f_ctrl : float, Hz
    peak_torque : ndarray, shape (n,), N·m: each joint's peak ``|tau|`` over the whole run (last run)
    torque_limit : ndarray, shape (n,), N·m (``inf``: none)
    peak_velocity : ndarray, shape (n,), rad/s: each joint's peak ``|v|`` over the whole run
    velocity_limit : ndarray, shape (n,), rad/s (URDF; ``inf``: none)
    poses : int: poses of the coupled-loop check (the start pose included)
    max_real_s : float, 1/s: the slowest closed-loop mode over them (< 0: stable)
    rounds : int: simulated runs made
    """

    joints: list
    law: str
    amplitude: np.ndarray
    max_acceleration: np.ndarray
    max_velocity: np.ndarray
    duration: float
    f0: float
    f1: float
    f_ctrl: float
    peak_torque: np.ndarray
    torque_limit: np.ndarray
    peak_velocity: np.ndarray
    velocity_limit: np.ndarray
    poses: int
    max_real_s: float
    rounds: int

    def lines(self, units=None) -> list[str]:
        """What ``ladrc identify --excite`` prints: the coupled-loop check, then per joint its stroke and its
        peaks against its limits (``units(j)``: (position, velocity, torque) unit names of 0-based joint ``j``)."""
        units = units or (lambda j: ("rad", "rad/s", "N·m"))
        ratio = lambda peak, lim: (f"{100 * peak / lim:.0f} % of {lim:.4g}" if math.isfinite(lim)  # noqa: E731
                                   else "no limit")
        out = [f"  {EXCITE_NAME}: {self.law} LADRC with feedforward; coupled loop stable at all {self.poses} poses "
               f"along the excitation (slowest mode Re(s) = {self.max_real_s:+.4g} 1/s); simulated on the compiled "
               f"engine ({self.rounds} run(s)): every joint within {100 * LIMIT_SHARE:.0f} % of its velocity and "
               f"torque limits"]
        for j in range(self.amplitude.size):
            p, v, t = units(j)
            what = f"stroke {self.amplitude[j]:.4g} {p}" if j + 1 in self.joints else "held"
            out.append(f"  joint {j + 1} ({what}): peak speed {self.peak_velocity[j]:.4g} {v} "
                       f"({ratio(self.peak_velocity[j], self.velocity_limit[j])}), "
                       f"peak torque {self.peak_torque[j]:.4g} {t} "
                       f"({ratio(self.peak_torque[j], self.torque_limit[j])})")
        return out


def chirp_table(q0: np.ndarray, joints: list[int], amplitude: np.ndarray, duration: float, f0: float, f1: float,
                sample_time: float, max_acceleration: np.ndarray | None = None,
                max_velocity: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The reference table ``t, q`` (shape (m,), (m, n)): each joint of ``joints`` (1-based) in its window.

    The amplitude at instantaneous frequency ``f`` is the smooth minimum
    ``(A_j⁻² + ((2πf)²/a_max)² + (2πf/v_max)²)^(−1/2)`` of ``A_j``, ``a_max/(2πf)²`` and ``v_max/(2πf)``
    (rad; ``max_acceleration`` rad/s², ``max_velocity`` rad/s, each shape (n,), ``inf`` for none).
    """
    n = np.asarray(q0).size
    a_max = np.full(n, np.inf) if max_acceleration is None else np.asarray(max_acceleration, dtype=float)
    v_max = np.full(n, np.inf) if max_velocity is None else np.asarray(max_velocity, dtype=float)
    m = int(round(len(joints) * duration / sample_time)) + 1
    t = np.arange(m) * sample_time
    q = np.tile(np.asarray(q0, dtype=float), (m, 1))
    k = math.log(f1 / f0) / duration
    for w, j in enumerate(joints):
        tl = t - w * duration
        inside = (tl >= 0) & (tl <= duration)
        x = tl[inside]
        phase = 2 * math.pi * f0 * (np.exp(k * x) - 1.0) / k
        om = 2 * math.pi * f0 * np.exp(k * x)
        with np.errstate(divide="ignore"):  # a smooth minimum (no kink, no spike in the reference's acceleration)
            amp = (amplitude[j - 1] ** -2.0 + (om**2 / a_max[j - 1]) ** 2 + (om / v_max[j - 1]) ** 2) ** -0.5
        ramp = np.clip(np.minimum(x, duration - x) / (0.05 * duration), 0.0, 1.0)
        taper = 0.5 * (1.0 - np.cos(math.pi * ramp))  # smooth: no kink for the reference's spline
        q[inside, j - 1] += amp * taper * np.sin(phase)
    return t, q




def _ratios(peak: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """``peak / (LIMIT_SHARE · limit)`` where the limit is finite, else 0 (shape (..., n))."""
    lim = np.where(np.isfinite(limit), LIMIT_SHARE * limit, 1.0)
    return np.where(np.isfinite(limit), peak / lim, 0.0)


def excitation_scenario(setup, out: Path, joints: list[int] | None = None, duration: float = 20.0,
                        amplitude: float = 1.0, f0: float = 0.1, f1: float = 8.0, f_ctrl: float | None = None,
                        progress: Callable[[str, float], None] | None = None) -> tuple[Path, Excitation]:
    """Write ``out/excite.toml`` and ``out/excite_reference.csv`` (see the module docstring).

    Parameters
    ----------
    setup : Setup
        The scenario whose robot, start pose, drives and sensor are excited.
    out : Path
        Output folder.
    joints : list of int (1-based), optional
        Default: every joint.
    duration : float, s per joint
    amplitude : float, rad
    f0, f1 : float, Hz
    f_ctrl : float, Hz, optional (default ``f1/2``)
    progress : callable(stage, fraction), optional
        Told before each simulated round (``stage`` ``"run k of at most MAX_ROUNDS"``, ``fraction``
        ``(k - 1)/MAX_ROUNDS``) and at the end (``"done"``, 1).

    Returns
    -------
    (path of the scenario, Excitation)

    Raises
    ------
    InputError
        Bad arguments; the coupled loop unstable somewhere along the excitation; a run that diverged
        or still exceeds 80 % of a limit after :data:`MAX_ROUNDS` runs.
    """
    from ..analysis.coupled import coupled_stability
    from ..controllers.registry import type_named
    from ..compiled import setup_cases, simulate_batch
    from ..escaping import csv_header, toml_document
    from ..robot.dynamics import gravity_torque, mass_matrix
    from ..scenario import build, load_scenario
    from ..simulation.timing import Timing

    n, h = setup.n, setup.scenario.sample_time
    joints = list(range(1, n + 1)) if joints is None else list(joints)
    bad = [j for j in joints if not 1 <= j <= n]
    if bad or not joints:
        raise InputError(f"--joints: expected joint numbers 1..{n}, got {joints}")
    f_ctrl = 0.5 * f1 if f_ctrl is None else f_ctrl
    for name, value in (("--excite-duration", duration), ("--amplitude", amplitude), ("--f0", f0), ("--f1", f1),
                        ("--f-ctrl", f_ctrl)):
        if not (value > 0 and math.isfinite(value)):
            raise InputError(f"{name}: must be > 0, got {value}")
    if not f1 > f0:
        raise InputError(f"--f1: must be above --f0 ({f0:g} Hz), got {f1:g}")
    if f1 >= 0.25 / h:
        raise InputError(f"--f1: must be below a quarter of the sampling rate ({0.25 / h:g} Hz), got {f1:g}")
    if not duration <= MAX_EXCITE_DURATION:
        raise InputError(f"--excite-duration: must be at most {MAX_EXCITE_DURATION:g} s, got {duration:g}")
    if not amplitude <= MAX_AMPLITUDE:
        raise InputError(f"--amplitude: must be at most {MAX_AMPLITUDE:.4g} rad, got {amplitude:g}")
    table_bytes = len(joints) * duration / h * (n + 1) * CSV_BYTES_PER_NUMBER
    if table_bytes > MAX_CSV_BYTES:  # the reference table must stay readable by the scenario it is written for
        raise InputError(f"--excite-duration: {len(joints)} joint(s) × {duration:g} s at sample_time {h:g} s is a "
                         f"reference table of about {table_bytes / 2**20:.0f} MiB, more than the limit "
                         f"{MAX_CSV_BYTES / 2**20:.0f} MiB of a CSV input: shorten --excite-duration or excite "
                         f"fewer --joints")
    q0 = np.array(setup.q0, dtype=float)
    model = setup.robot.urdf_model
    lo, hi = np.array(model.lowerPositionLimit), np.array(model.upperPositionLimit)
    room = np.minimum(q0 - lo, hi - q0)
    if np.any(room[[j - 1 for j in joints]] <= 0):
        raise InputError(f"initial.q: the start pose is on or beyond a position limit ({q0.tolist()})")
    amp = np.zeros(n)
    for j in joints:
        amp[j - 1] = min(amplitude, LIMIT_SHARE * room[j - 1])
    d = np.diag(mass_matrix(setup.robot, q0))
    limit = (np.array(setup.torque_limit, dtype=float) if setup.torque_limit is not None
             else np.array(setup.robot.effort_limit, dtype=float))
    vlimit = np.array(setup.robot.velocity_limit, dtype=float)
    g0 = np.abs(gravity_torque(setup.robot, q0))  # what holding the start pose already takes
    budget = np.maximum(LIMIT_SHARE * limit - g0, 0.1 * limit)
    a_max = np.where(np.isfinite(limit), 0.5 * budget / d, np.inf)
    v_max = LIMIT_SHARE * vlimit
    out.mkdir(parents=True, exist_ok=True)
    ref_path = out / EXCITE_FILES[1]
    data = setup.resolved()
    data["name"] = f"{setup.scenario.name}-excite"
    data["duration"] = float(len(joints) * duration)
    data["initial"] = {"q": q0.tolist(), "v": [0.0] * n}
    data["disturbance"] = {"kind": "none"}
    data["reference"] = {"kind": "csv", "file": str(ref_path.resolve())}
    base = {"type": "ladrc", "wc": 2 * math.pi * f_ctrl, "wo_ratio": DEFAULT_WO_RATIO, "feedforward": True}
    laws = {"decentralized": {**base, "model": "gravity", "b0": [float(x) for x in 1.0 / d]},
            "inverse-dynamics": {**base, "model": "inverse-dynamics"}}
    for name, spec in data.get("controllers", {}).items():  # then the scenario's own controllers that can
        if "feedforward" in type_named(spec["type"]).spec.model_fields:  # track the chirp with feed-forward
            laws[f"the scenario's {name}"] = {**spec, "feedforward": True}

    def use(law: str) -> None:
        data["controllers"] = {EXCITE_NAME: laws[law]}
        data["description"] = (f"Excitation for ladrc identify: joints {joints} one after another, chirp {f0:g}-{f1:g} "
                               f"Hz over {duration:g} s each, {law} LADRC with feedforward")

    sim = data.setdefault("simulation", {})
    if sim.get("substeps", "auto") == "auto":  # resolved once (the free-motion pilot is slow on a 7-joint arm)
        sim["substeps"] = Timing.resolve(setup.plant, q0, np.zeros(n), data["duration"], sample_time=h).substeps
    heavy = np.flatnonzero(np.isfinite(limit) & (g0 >= LIMIT_SHARE * limit))
    if heavy.size:
        k = int(heavy[0])
        raise InputError(f"initial.q: holding the start pose takes {g0[k]:.4g} N·m on joint {k + 1}, above "
                         f"{100 * LIMIT_SHARE:.0f} % of its torque limit {limit[k]:.4g}: start the excitation from "
                         f"a pose that needs less torque")
    path = out / EXCITE_FILES[0]
    windows = [(w * duration, (w + 1) * duration) for w in range(len(joints))]

    def write() -> object:
        t, q = chirp_table(q0, joints, amp, duration, f0, f1, h, a_max, v_max)
        header = csv_header(["t"] + [f"q_{j}" for j in range(1, n + 1)])
        table = np.column_stack([t, q])
        write_output(ref_path, lambda tmp: np.savetxt(tmp, table, delimiter=",", header=header, comments="",
                                                      fmt="%.17g"))
        write_output(path, "# ladrc identify --excite: run it, then identify its log\n" + toml_document(data))
        return build(load_scenario(path))

    def check_stability(s) -> tuple[float, int]:
        poses = coupled_stability(s, EXCITE_NAME, POSES_PER_JOINT * len(joints))
        worst = max(poses, key=lambda p: p.max_real_s)
        if not worst.stable:
            w = min(int(worst.t // duration), len(joints) - 1)
            raise InputError(f"--excite: the coupled loop of {EXCITE_NAME} is unstable with every law tried "
                             f"({', '.join(laws)}; the last at t = {worst.t:g} s while joint {joints[w]} is excited, "
                             f"Re(s) = {worst.max_real_s:+.3g} 1/s, mostly joint {worst.worst_joint}): change --f1 "
                             f"(wc = 2π·f1/2) or give the scenario a stable LADRC (ladrc analyze)")
        return worst.max_real_s, len(poses)

    try:
        for rounds in range(1, MAX_ROUNDS + 1):
            if progress is not None:
                progress(f"run {rounds} of at most {MAX_ROUNDS}", (rounds - 1) / MAX_ROUNDS)
            if rounds == 1:  # the first law whose coupled loop is stable, before spending a run on it
                for law in laws:
                    use(law)
                    s = write()
                    try:
                        max_real_s, poses = check_stability(s)
                        break
                    except InputError:
                        if law == list(laws)[-1]:
                            raise
            else:
                s = write()
            r = simulate_batch(setup_cases(s, [EXCITE_NAME]))[0]
            if r.diverged:
                raise InputError(f"--excite: the excitation run diverged ({r.diverged}); try a smaller --amplitude")
            peak_tau, peak_v = np.abs(r.tau).max(axis=0), np.abs(r.v).max(axis=0)
            # Each window's worst ratio to 80 % of a limit, over every joint (the excited joint's stroke is its
            # cause), and the factor that brings it under: the torque's part above the start pose's gravity
            # scales with the stroke's acceleration, the speed with the stroke.
            worst, factor = np.zeros(len(joints)), np.ones(len(joints))
            for w, (t0, t1) in enumerate(windows):
                inside = (r.t >= t0) & (r.t <= t1)
                pt, pv = np.abs(r.tau[inside]).max(axis=0), np.abs(r.v[inside]).max(axis=0)
                tr, vr = _ratios(pt, limit), _ratios(pv, vlimit)
                worst[w] = max(tr.max(), vr.max())
                room = LIMIT_SHARE * limit - g0
                with np.errstate(divide="ignore", invalid="ignore"):
                    ft = np.where(tr > 1.0, np.where(room > 0, (pt - g0) / room, np.inf), 1.0)
                factor[w] = SAFETY * max(ft.max(), vr.max(), 1.0)
            if np.all(worst <= 1.0):
                break
            if rounds == MAX_ROUNDS:
                tr, vr = _ratios(peak_tau, limit), _ratios(peak_v, vlimit)
                k = int(np.argmax(np.maximum(tr, vr)))
                w = int(np.argmax(worst))
                what = (f"torque {peak_tau[k]:.4g} against its limit {limit[k]:.4g}" if tr[k] >= vr[k]
                        else f"speed {peak_v[k]:.4g} against its limit {vlimit[k]:.4g}")
                raise InputError(f"--excite: joint {k + 1} still peaks above {100 * LIMIT_SHARE:.0f} % of "
                                 f"its limits ({what}) after {MAX_ROUNDS} runs, while joint {joints[w]} is excited: "
                                 f"lower --amplitude or --f1, or start from a pose that needs less torque (initial.q)")
            for w, j in enumerate(joints):
                if worst[w] > 1.0:
                    amp[j - 1] /= factor[w]
                    a_max[j - 1] /= factor[w]
                    v_max[j - 1] /= factor[w]
        if rounds > 1:
            max_real_s, poses = check_stability(s)  # the path that is written
    except InputError:  # nothing unsafe is left behind to run
        path.unlink(missing_ok=True)
        ref_path.unlink(missing_ok=True)
        raise
    if progress is not None:
        progress("done", 1.0)
    return path, Excitation(joints, law, amp, a_max, v_max, float(duration), f0, f1, f_ctrl, peak_tau, limit,
                            peak_v, vlimit, poses, max_real_s, rounds)
