"""A working scenario for a URDF arm (``ladrc init``): start pose, reference, limits, sensor,
uncertainty set and two tuned controllers.

Each function computes one part: :func:`start_pose` (inside the limits, away from singular
Jacobians), :func:`sine_reference` (within half the velocity and effort limits, checked with
Pinocchio's RNEA along the path), :func:`scenario_dict` (the untuned scenario) and
:func:`init_scenario` (tuning both controllers with :func:`ladrc.studies.tune.tune`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from ..controllers.ladrc import DEFAULT_WO_RATIO
from ..robot.model import Robot, load_urdf

#: Shares of the URDF limits the reference may use (peak speed, peak inverse-dynamics torque).
SPEED_SHARE, TORQUE_SHARE = 0.5, 0.5
#: Start amplitude (rad or m, capped by the range) and frequency (rad/s) of the reference.
START_AMPLITUDE, START_OMEGA = 0.3, 1.0
#: Budget (rad) of the summed rms lag that the sensor's delay alone gives on the reference,
#: ``Σ_j A_j ω d h / √2``: 40 % of ``ladrc certify``'s nominal bound (summed rms ≤ 1e-3 rad).
LAG_BUDGET = 4e-4
#: Position margin: the reference keeps this share of each finite range free at both ends.
RANGE_MARGIN = 0.1
#: Smallest singular value of the flange Jacobian (share of its largest) accepted at q0.
MIN_JACOBIAN_RATIO = 0.05
#: Largest :func:`coupling` accepted at q0 (decentralized gains ∝ D_jj stay within 2× their bandwidth).
MAX_COUPLING = 4.0
#: Largest share of a joint's effort limit its gravity torque may take at q0 (half the reference's
#: TORQUE_SHARE: room for the motion, the payload and the mass scale of the uncertainty set). PAL's
#: Talos arm at mid range held its arm out sideways at 75 % of the shoulder's 22.3 N·m.
GRAVITY_SHARE = 0.25
#: Smallest rise of :func:`_regularity` a nudge must bring (its logs; below it the rise is rounding:
#: the Gen3's base joint turned three times by 0.5 rad for a ratio unchanged to 3 digits).
MIN_GAIN = 1e-3
#: Points of the reference period at which the RNEA torque is checked.
PATH_SAMPLES = 200
DURATION, SAMPLE_TIME = 10.0, 0.001
ENCODER_BITS, DELAY_SAMPLES = 16, 1
UNCERTAINTY = {"payload_mass": [0.0, 1.0], "mass_scale": [0.77, 1.3], "delay_samples": [0, 1],
               "encoder_bits": ENCODER_BITS}
#: Search-run length of the tuning (s): ``ladrc tune``'s default cap, half the 10 s scenario (2 s
#: runs left the Panda's PID at 0.096 rad summed rms over 10 s, 5 s runs at 6.7e-4 rad).
TUNE_DURATION = 5.0


@dataclass(frozen=True)
class Reference:
    """A sine reference ``q_ref = q0 + amplitude · sin(omega t + π/2)``.

    Attributes
    ----------
    amplitude : ndarray, shape (n,), rad (m on a prismatic joint)
    omega : float, rad/s
    peak_speed_ratio : ndarray, shape (n,): ``amplitude·omega`` over the velocity limit (0 where none)
    peak_torque_ratio : ndarray, shape (n,): the largest ``|RNEA|`` along the path over the effort limit
    notes : list of str
        How the amplitude and frequency were reduced.
    """

    amplitude: np.ndarray
    omega: float
    peak_speed_ratio: np.ndarray
    peak_torque_ratio: np.ndarray
    notes: list[str] = field(default_factory=list)


def _finite(x: np.ndarray) -> np.ndarray:
    return np.isfinite(x) & (x > 0)


def _singular_ratios(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The flange Jacobian's (6×n, world-aligned) singular values at ``q`` over the largest, shape (min(6, n),)."""
    model = robot.urdf_model
    data = model.createData()
    fid = model.getFrameId(robot.flange)
    J = pin.computeFrameJacobian(model, data, np.asarray(q, float), fid, pin.LOCAL_WORLD_ALIGNED)
    J = np.asarray(J).reshape(6, -1)  # (a one-joint arm's comes back as shape (6,))
    s = np.linalg.svd(J, compute_uv=False)[: min(J.shape)]
    return s / s[0] if s[0] > 0 else np.zeros_like(s)


def jacobian_ratio(robot: Robot, q: np.ndarray) -> float:
    """Smallest over largest singular value of the flange's 6×n Jacobian at ``q`` (rad); 0 = singular."""
    return float(_singular_ratios(robot, q)[-1])


def coupling(robot: Robot, q: np.ndarray) -> float:
    """``λ_max(D(q)⁻¹ diag(D(q)))``: how much faster than each joint alone the stiffest joint-space
    direction of a decentralized loop (gains ∝ ``D_jj``) is, squared; 1 for a decoupled arm. Joints
    whose axes line up (the Panda's 1 and 3 at ``q2 = 0``) make it large."""
    D = pin.crba(robot.model, robot.model.createData(), np.asarray(q, float))
    D = 0.5 * (D + D.T)
    return float(np.max(np.linalg.eigvals(np.linalg.solve(D, np.diag(np.diag(D)))).real))


def gravity_share(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``|g_j(q)|`` over the effort limit per joint, shape (n,) (0 where the joint has none): the share of
    each actuator that holding the pose ``q`` (rad) takes, nominal model, no payload."""
    g = np.abs(np.asarray(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), np.asarray(q, float))))
    elim = robot.effort_limit
    return np.where(_finite(elim), g / np.where(_finite(elim), elim, 1.0), 0.0)


def _regularity(robot: Robot, q: np.ndarray) -> float:
    """Σ log(max(σ_i/σ_1, 1e-9)) − log(coupling) − Σ log(max(1, gravity share / GRAVITY_SHARE)): rises
    with each singular direction a nudge removes, as the joints' inertias decouple and as the gravity
    torque of a joint above :data:`GRAVITY_SHARE` of its effort limit falls."""
    held = np.sum(np.log(np.maximum(1.0, gravity_share(robot, q) / GRAVITY_SHARE)))
    return float(np.sum(np.log(np.maximum(_singular_ratios(robot, q), 1e-9))) - np.log(coupling(robot, q)) - held)


def start_pose(robot: Robot) -> tuple[np.ndarray, list[str]]:
    """A start pose, shape (n,), rad: the middle of each finite range (0 on a continuous joint),
    nudged by up to a fifth of the range (0.5 rad at most, and where unlimited; half and a quarter of
    that when no full step helps) on one joint at a time while the flange Jacobian's singular-value
    ratio is below :data:`MIN_JACOBIAN_RATIO`, the :func:`coupling` above :data:`MAX_COUPLING` or a
    joint's gravity torque above :data:`GRAVITY_SHARE` of its effort limit. Returns it with notes."""
    lo, hi = robot.lower_limit, robot.upper_limit
    bounded = np.isfinite(lo) & np.isfinite(hi)
    q0 = np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0) + np.where(bounded, hi, 0.0)), 0.0)
    notes: list[str] = []
    ratio, score = jacobian_ratio(robot, q0), _regularity(robot, q0)
    step = np.where(bounded, np.minimum(0.5, 0.2 * (np.where(bounded, hi - lo, 0.0))), 0.5)
    for _ in range(3 * robot.n):
        if (ratio >= MIN_JACOBIAN_RATIO and coupling(robot, q0) <= MAX_COUPLING
                and np.all(gravity_share(robot, q0) <= GRAVITY_SHARE)):
            break
        best = None
        for scale in (1.0, 0.5, 0.25):  # a shorter step only where no longer one helps
            for j in range(robot.n):
                for sign in (1.0, -1.0):
                    trial = q0.copy()
                    trial[j] += sign * scale * step[j]
                    if bounded[j] and abs(trial[j] - 0.5 * (lo[j] + hi[j])) > 0.3 * (hi[j] - lo[j]):
                        continue  # stays in the middle 60 % of the range, room for the reference
                    r = _regularity(robot, trial)
                    if r > score + MIN_GAIN and (best is None or r > best[0]):
                        best = (r, j, sign * scale * step[j], trial)
            if best is not None:
                break
        if best is None:
            break
        score, j, dq, trial = best
        r = jacobian_ratio(robot, trial)
        notes.append(f"joint {j + 1} moved {dq:+.3g} "
                     f"(flange Jacobian singular-value ratio {ratio:.3g} -> {r:.3g}, inertia coupling now "
                     f"{coupling(robot, trial):.3g}, gravity ≤ {gravity_share(robot, trial).max():.0%} of the "
                     f"effort limits)")
        q0, ratio = trial, r
    if ratio < MIN_JACOBIAN_RATIO:
        notes.append(f"the flange Jacobian stays near singular at the start pose (ratio {ratio:.3g})")
    notes.append(f"start pose: flange Jacobian singular-value ratio {ratio:.3g}, "
                 f"mass-matrix condition number {np.linalg.cond(pin.crba(robot.model, robot.model.createData(), q0)):.3g}, "
                 f"inertia coupling λmax(D⁻¹ diag D) {coupling(robot, q0):.3g}")
    return q0, notes


def path_torque(robot: Robot, q0: np.ndarray, amplitude: np.ndarray, omega: float,
                samples: int = PATH_SAMPLES) -> np.ndarray:
    """The largest ``|RNEA(q, v, a)|`` per joint, shape (n,), N·m, over one period of the
    reference ``q0 + amplitude·cos(omega t)`` at ``samples`` points (the nominal model, no payload)."""
    model = robot.model
    data = model.createData()
    peak = np.zeros(robot.n)
    for t in np.linspace(0.0, 2 * np.pi / omega, samples, endpoint=False):
        c, s = np.cos(omega * t), np.sin(omega * t)
        tau = pin.rnea(model, data, q0 + amplitude * c, -amplitude * omega * s, -amplitude * omega ** 2 * c)
        peak = np.maximum(peak, np.abs(np.asarray(tau)))
    return peak


def sine_reference(robot: Robot, q0: np.ndarray) -> Reference:
    """Amplitude and frequency of a reference around ``q0`` (rad) within :data:`RANGE_MARGIN` of the
    position limits, :data:`SPEED_SHARE` of the velocity limits and :data:`TORQUE_SHARE` of the effort
    limits (RNEA along the path); the frequency, then the amplitude, is cut by 0.8 until it holds.

    Raises
    ------
    ValueError
        The gravity torque at ``q0`` alone is above the torque share of an effort limit.
    """
    lo, hi = robot.lower_limit, robot.upper_limit
    room = np.minimum(q0 - lo, hi - q0) - RANGE_MARGIN * np.where(np.isfinite(hi - lo), hi - lo, 0.0)
    amp = np.minimum(START_AMPLITUDE, np.maximum(room, 0.0))
    vlim, elim = robot.velocity_limit, robot.effort_limit
    vmax = np.where(_finite(vlim), SPEED_SHARE * vlim, np.inf)
    omega = float(min(START_OMEGA, np.min(np.where(amp > 0, vmax / np.where(amp > 0, amp, 1.0), np.inf))))
    notes = []
    if omega < START_OMEGA:
        notes.append(f"omega {omega:.3g} rad/s (not {START_OMEGA:g}): peak speed ≤ {SPEED_SHARE:.0%} of the velocity limits")
    lag = float(np.sum(amp) * omega * DELAY_SAMPLES * SAMPLE_TIME / np.sqrt(2))
    if lag > LAG_BUDGET:
        amp = amp * (LAG_BUDGET / lag)
        notes.append(f"amplitudes cut by {LAG_BUDGET / lag:.3g}: the {DELAY_SAMPLES}-sample delay's lag on the reference "
                     f"(summed rms Σ A ω h / √2) ≤ {LAG_BUDGET:g} rad, {LAG_BUDGET / 1e-3:.0%} of ladrc certify's "
                     f"nominal bound 1e-3 rad")
    tmax = np.where(_finite(elim), TORQUE_SHARE * elim, np.inf)
    for k in range(60):
        peak = path_torque(robot, q0, amp, omega)
        if np.all(peak <= tmax):
            break
        if k == 0:
            grav = np.abs(path_torque(robot, q0, np.zeros_like(amp), 1.0, samples=1))
            if np.any(grav > tmax):
                j = int(np.argmax(grav / tmax))
                raise ValueError(f"joint {j + 1}: gravity torque {grav[j]:.3g} at the start pose is above "
                                 f"{TORQUE_SHARE:.0%} of its effort limit {elim[j]:.3g}")
        if omega > 0.5:
            omega *= 0.8
        else:
            amp = amp * 0.8
    else:
        raise ValueError("no reference within the effort limits")
    if k:
        notes.append(f"reduced to omega {omega:.3g} rad/s, amplitude ≤ {amp.max():.3g}: inverse-dynamics torque "
                     f"along the path ≤ {TORQUE_SHARE:.0%} of the effort limits ({k} cuts)")
    speed_ratio = np.where(_finite(vlim), amp * omega / np.where(_finite(vlim), vlim, 1.0), 0.0)
    torque_ratio = np.where(_finite(elim), peak / np.where(_finite(elim), elim, 1.0), 0.0)
    return Reference(amp, omega, speed_ratio, torque_ratio, notes)


def _floats(x: np.ndarray) -> list[float]:
    return [float(round(v, 6)) for v in x]


#: Natural frequency (rad/s) of the PID's start gains.
PID_START_WN = 20.0


def pid_start(robot: Robot, q0: np.ndarray, wn: float = PID_START_WN, h: float = SAMPLE_TIME,
              encoder_bits: int = ENCODER_BITS) -> dict:
    """PID start gains from the diagonal of the mass matrix at ``q0``: ``kp = D_jj w²``, ``kd = 2 D_jj w``,
    ``ki = kp w / 10`` (N·m/rad, N·m·s/rad, N·m/(rad·s)), ``w = min(wn, w_noise)`` per joint, where
    ``w_noise`` keeps one encoder count's derivative step ``kd · q_step / h`` at
    ``tune.DEFAULT_NOISE_SHARE / 2`` of the effort limit (the search's torque-noise bound); the search starts there."""
    from .tune import DEFAULT_NOISE_SHARE

    d = np.diag(pin.crba(robot.model, robot.model.createData(), np.asarray(q0, float)))
    q_step = 2 * np.pi / 2 ** encoder_bits
    elim = np.where(_finite(robot.effort_limit), robot.effort_limit, np.inf)
    w = np.minimum(wn, 0.5 * DEFAULT_NOISE_SHARE * elim * h / (q_step * 2 * d))
    return {"type": "pid", "kp": _floats(d * w ** 2), "ki": _floats(d * w ** 3 / 10), "kd": _floats(2 * d * w)}


def scenario_dict(robot: Robot, urdf: str, q0: np.ndarray, ref: Reference, name: str,
                  controlled: Sequence[str] | None = None) -> dict:
    """The untuned scenario (a TOML-ready dict) for ``robot`` loaded from ``urdf`` (the path as
    written in the file, relative to it): start at the reference's start ``q0 + amplitude`` at rest."""
    amp = np.array(_floats(ref.amplitude))
    offset = np.array(_floats(q0))
    robot_t: dict = {"urdf": urdf}
    if controlled:
        robot_t["controlled"] = list(controlled)
    robot_t["joints"] = {"torque_limit": "urdf"}
    return {
        "name": name,
        "description": f"{robot.name}: a sine around a mid-range pose, tuned by ladrc init",
        "duration": DURATION,
        "sample_time": SAMPLE_TIME,
        "robot": robot_t,
        "sensors": {"measure": "link", "encoder_counts": 2 ** ENCODER_BITS, "delay_samples": DELAY_SAMPLES},
        "initial": {"q": _floats(offset + amp), "v": [0.0] * robot.n},
        "reference": {"kind": "sine", "offset": _floats(offset), "amplitude": _floats(amp),
                      "omega": float(round(ref.omega, 6)), "phase": float(np.pi / 2)},
        "uncertainty": dict(UNCERTAINTY),
        "controllers": {
            "LADRC": {"type": "ladrc", "model": "inverse-dynamics", "feedforward": True, "wc": 20.0,
                      "wo_ratio": DEFAULT_WO_RATIO},
            "PID": pid_start(robot, q0),
        },
    }


@dataclass(frozen=True)
class InitResult:
    """What :func:`init_scenario` made.

    Attributes
    ----------
    scenario : dict
        The tuned scenario (TOML-ready, the URDF path relative to the output file).
    header : list of str
        The comment lines for the top of the file (commands, how the reference was chosen, the tuning).
    """

    scenario: dict
    header: list[str]


def init_scenario(urdf: Path, out: Path, controlled: Sequence[str] | None = None, *,
                  tune_duration: float = TUNE_DURATION, progress=None) -> InitResult:
    """The scenario for the arm in ``urdf``, written for the file ``out``: start pose, reference,
    limits, sensor, uncertainty set, and an inverse-dynamics LADRC and a PID tuned by
    :func:`ladrc.studies.tune.tune` on search runs of ``tune_duration`` s.

    Raises
    ------
    InputError
        The URDF does not load, or ``controlled`` names a joint it does not have.
    """
    from ..errors import InputError
    from .tune import tune
    from ..scenario.build import build
    from ..scenario.load import load_scenario_text

    robot = load_urdf(urdf, controlled=controlled)
    q0, pose_notes = start_pose(robot)
    try:
        ref = sine_reference(robot, q0)
    except ValueError as exc:
        raise InputError(f"init: {urdf}: {exc}") from None
    rel = os.path.relpath(Path(urdf).resolve(), Path(out).resolve().parent)
    data = scenario_dict(robot, Path(rel).as_posix(), q0, ref, Path(out).stem, controlled)
    from ..escaping import toml_document

    base = Path(out).resolve().parent
    tuned_lines = []
    for name in ("LADRC", "PID"):
        setup = build(load_scenario_text(toml_document(data), str(out), base))
        res = tune(setup, name, duration=tune_duration, progress=progress)
        data["controllers"][name] = _gains(res.tuned["controllers"][name], data["controllers"][name])
        tuned_lines.append(f"{name}: tuned by ladrc tune's search on {res.duration:g} s search runs "
                           f"({res.evaluations} runs), {'within' if res.best_full.feasible else 'NOT within'} "
                           f"its torque and torque-noise limits")
        tuned_lines += [f"{name}: {note}" for note in res.notes if note.startswith("along the whole reference")]
    from ..scenario.run import run_setup

    final = run_setup(build(load_scenario_text(toml_document(data), str(out), base)), engine="compiled")
    for name, result in final.items():
        rms = _rms_sum(result)
        tuned_lines.append(f"{name}: ladrc run of this file: summed rms error {rms:.4g} rad over {DURATION:g} s"
                           if np.isfinite(rms) else f"{name}: ladrc run of this file diverged")
    header = [
        f"Scenario for {robot.name} ({robot.n} joints), written by ladrc init from {Path(urdf).name}.",
        f"Run it:      ladrc run {out.name}",
        f"Certify it:  ladrc certify {out.name}",
        f"Export it:   ladrc export-c {out.name} --controller LADRC",
        *robot.notes,
        *pose_notes,
        f"reference: q0 + amplitude·cos(omega t), omega {ref.omega:.3g} rad/s; peak speed "
        f"≤ {ref.peak_speed_ratio.max():.0%} of the velocity limits, inverse-dynamics torque along the path "
        f"≤ {ref.peak_torque_ratio.max():.0%} of the effort limits (RNEA at {PATH_SAMPLES} points)",
        *ref.notes,
        *tuned_lines,
    ]
    return InitResult(data, header)


def _gains(tuned: dict, start: dict) -> dict:
    """The tuned controller table restricted to the start table's keys (an inverse-dynamics LADRC
    tunes ``wc`` and ``wo_ratio``, a PID ``kp``, ``ki``, ``kd``): the resolved defaults stay out."""
    out = {k: tuned.get(k, v) for k, v in start.items()}
    if "wo_ratio" in start and "wo_ratio" not in tuned and "wo" in tuned:  # tune writes the resolved wo
        wo = np.asarray(tuned["wo"], dtype=float)
        out["wo_ratio"] = list(wo / np.broadcast_to(np.asarray(tuned.get("wc", start.get("wc")), dtype=float), wo.shape))
    return {k: [float(x) for x in v] if isinstance(v, list) else v for k, v in out.items()}


def _rms_sum(result) -> float:
    """Summed rms tracking error (rad) of a run, ``inf`` when it diverged."""
    from ..analysis.metrics import compute_metrics

    if result.diverged:
        return float("inf")
    return float(np.sum(compute_metrics(result).rms_error))
