"""An excitation scenario whose log identifies well (``ladrc identify --excite``).

There is no open-loop torque input in a scenario (a disturbance would not be in the logged
``tau``), so the joints are excited through a controller, ``EXCITE``, on a chirp reference: joint
``j`` (of the chosen ones, in order) sweeps ``q0_j + A_j sin(φ(t))`` during its own window of
``duration`` seconds while the other joints hold their start angles. The chirp's frequency rises
exponentially from ``f0`` to ``f1`` (Hz), so that every decade gets the same time; its amplitude is
about ``min(A_j, a_j/(2πf)², v_j/(2πf))`` (a smooth minimum; constant stroke at low frequency, constant acceleration ``a_j``
and at most 80 % of the URDF velocity limit ``v_j`` above), tapered (raised cosine) over the first
and last 5 % of the window.

The controller is LADRC with the tracking law (``feedforward = true``, ``b0 = "model"``),
``wc = 2π f_ctrl`` (default ``f_ctrl = f1/2``), ``wo_ratio = 5``: the reference's acceleration is
fed forward, so the joint follows the chirp over most of its range (large accelerations against
the angle's quantization, long strokes at many velocities for the friction). A PID on the same
chirp was tried first, as the obvious choice: on joint 1 of the paper arm with a 16-bit encoder its
derivative turns each encoder step into about 90 N·m of torque, and the closed-loop correlation
biased the viscous friction by 2–180 % depending on the window (``docs/identify.md``).

Limits: ``A_j`` starts at ``amplitude`` (rad), capped to 80 % of the room to the joint's position
limits; ``a_j = 0.5 (0.8 · torque limit − |G_j(q0)|) / D_jj`` (at least a tenth of the limit's
worth; ``D_jj`` the inertia diagonal and ``G_j`` the gravity torque at ``q0``; the scenario's limit,
else the URDF effort; none without either). The scenario is then simulated, and while a joint's peak torque within its own window
(past the first taper: the start-up transient, while the observer learns gravity, is not the
excitation's) is above 80 % of its limit, its ``a_j`` and ``A_j`` are divided by the ratio and
the run repeated (at most :data:`MAX_ROUNDS` times; a joint whose gravity load changes along the
stroke may end between 80 % and 100 % of its limit: the command says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..files import MAX_CSV_BYTES
from ..limits import MAX_AMPLITUDE, MAX_EXCITE_DURATION
from ..scenario.budget import CSV_BYTES_PER_NUMBER

EXCITE_NAME = "EXCITE"
MAX_ROUNDS = 4
LIMIT_SHARE = 0.8


@dataclass(frozen=True)
class Excitation:
    """The excitation's design.

    Attributes
    ----------
    joints : list of int (1-based), excited in this order
    amplitude : ndarray, shape (n,), rad (0 for joints not excited)
    max_acceleration : ndarray, shape (n,), rad/s² (``inf``: none)
    duration : float, s per joint
    f0, f1, f_ctrl : float, Hz
    peak_torque : ndarray, shape (n,), N·m: each excited joint's peak in its own window (last run)
    torque_limit : ndarray, shape (n,), N·m
    """

    joints: list
    amplitude: np.ndarray
    max_acceleration: np.ndarray
    duration: float
    f0: float
    f1: float
    f_ctrl: float
    peak_torque: np.ndarray
    torque_limit: np.ndarray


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


def excitation_scenario(setup, out: Path, joints: list[int] | None = None, duration: float = 20.0,
                        amplitude: float = 1.0, f0: float = 0.1, f1: float = 8.0, f_ctrl: float | None = None
                        ) -> tuple[Path, Excitation]:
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

    Returns
    -------
    (path of the scenario, Excitation)
    """
    import tomli_w

    from ..compiled import setup_cases, simulate_batch
    from ..robot.dynamics import gravity_torque, mass_matrix
    from ..scenario import build, load_scenario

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
    g0 = np.abs(gravity_torque(setup.robot, q0))  # what holding the start pose already takes
    budget = np.maximum(LIMIT_SHARE * limit - g0, 0.1 * limit)
    a_max = np.where(np.isfinite(limit), 0.5 * budget / d, np.inf)
    v_max = LIMIT_SHARE * np.array(setup.robot.velocity_limit, dtype=float)
    out.mkdir(parents=True, exist_ok=True)
    ref_path = out / "excite_reference.csv"
    data = setup.resolved()
    data["name"] = f"{setup.scenario.name}-excite"
    data["description"] = (f"Excitation for ladrc identify: joints {joints} one after another, chirp "
                           f"{f0:g}-{f1:g} Hz over {duration:g} s each, LADRC-FF at {f_ctrl:g} Hz")
    data["duration"] = float(len(joints) * duration)
    data["initial"] = {"q": q0.tolist(), "v": [0.0] * n}
    data["disturbance"] = {"kind": "none"}
    data["reference"] = {"kind": "csv", "file": str(ref_path.resolve())}
    data["controllers"] = {EXCITE_NAME: {"type": "ladrc", "wc": 2 * math.pi * f_ctrl, "wo_ratio": 5.0,
                                         "feedforward": True, "b0": "model"}}
    path = out / "excite.toml"
    peak = np.zeros(n)
    for _ in range(MAX_ROUNDS):
        t, q = chirp_table(q0, joints, amp, duration, f0, f1, h, a_max, v_max)
        header = "t," + ",".join(f"q_{j}" for j in range(1, n + 1))
        np.savetxt(ref_path, np.column_stack([t, q]), delimiter=",", header=header, comments="", fmt="%.17g")
        path.write_text("# ladrc identify --excite: run it, then identify its log\n" + tomli_w.dumps(data))
        s = build(load_scenario(path))
        r = simulate_batch(setup_cases(s, [EXCITE_NAME]))[0]
        if r.diverged:
            raise InputError(f"--excite: the excitation run diverged ({r.diverged}); try a smaller --amplitude")
        # Each joint's peak within its own window, past its first taper: the start-up transient (the
        # observer learning gravity) and the other joints' windows are not its excitation's doing.
        peak = np.zeros(n)
        for w, j in enumerate(joints):
            inside = (r.t >= (w + 0.05) * duration) & (r.t <= (w + 1) * duration)
            peak[j - 1] = np.abs(r.tau[inside, j - 1]).max()
        over = np.where(np.isfinite(limit) & (peak > 0), peak / (LIMIT_SHARE * limit), 0.0)
        if np.all(over <= 1.0):
            break
        amp = np.where(over > 1.0, amp / over, amp)
        a_max = np.where(over > 1.0, a_max / over, a_max)
    return path, Excitation(joints, amp, a_max, float(duration), f0, f1, f_ctrl, peak, limit)
