"""Per-joint input gain, friction, gravity offset and delay from a log of ``t, q_j, tau_j``.

Model of joint ``j`` while it moves and the other joints are (nearly) still, in link units:

    J_j q̈_j + F_v q̇_j + F_c sign(q̇_j) + g_j = tau_j(k − d) − c_j(q, q̇, q̈)

with ``J_j = 1/b_j`` the effective inertia (``b_j``, 1/(kg·m²), is what LADRC's ``b0`` should be),
viscous ``F_v`` (N·m·s/rad) and Coulomb ``F_c`` (N·m) friction, ``c_j`` the scenario model's torque
from gravity, velocity terms and the other joints' accelerations (0 when no model is given) and
``g_j`` a constant offset: the gravity the model does not give. ``d`` is the delay, in whole
samples, between the logged torque and the logged angle (``q_log(k) = q(k − d)``: a sensor's
transport delay).

Every term is passed through the same linear filter ``S`` (:func:`_common`: Savitzky–Golay
smoothing, SciPy ``savgol_filter``, polynomial order 3, window ``window``, default about 0.3 s,
applied twice), so that the regression is exact for linear terms whatever the filter does to them:
``S q`` is differenced (central differences) for ``q̇`` and ``q̈``; the logged torque is shifted by
the half sample of a zero-order hold (``(tau(k−1) + tau(k))/2``: for a held torque a double
integrator obeys ``q(k+1) − 2q(k) + q(k−1) = b h² (tau(k−1) + tau(k))/2``) and filtered; the
Coulomb regressor is ``S sign(q̇)`` (or the scenario's smooth sign ``tanh(q̇/ε)``) with ``q̇`` from a
light smoothing (window :data:`LIGHT_WINDOW`); the model's terms (:func:`coupling_torque`:
gravity, velocity terms and the coupling of the other joints' accelerations) are evaluated on the
filtered angle. The wide common filter is what makes the quantized angle's second derivative
usable; the second pass matters because the second difference multiplies what leaks through a
single pass's sidelobes by up to ``4/h²`` (on the paper arm: 8 N·m of residual with one pass,
0.05–0.08 N·m with two).

Only the samples where the joint moves (smoothed speed above :data:`ACTIVE_SHARE` of its peak, and
a window around them) enter: held, a joint's torque is mostly the controller's answer to the
quantization of its angle. The four parameters are the linear least-squares solution
(``scipy.linalg.lstsq``) or, when the log holds the reference the controller followed (``q_ref_j`` columns, as this toolkit's CSV does),
the instrumental-variable solution with the reference's acceleration as the instrument of the
acceleration (the other regressors are their own instruments): the data are closed loop (the
controller turns the angle's quantization and noise into torque) and the acceleration of a
quantized angle is noisy, both of which bias plain least squares (towards a smaller inertia, a
larger ``b``); the reference is correlated with the motion and not with the noise. The delay is
chosen first, as the trial ``d = 0..max_delay`` with the smallest residual of the least-squares
regression (the model's torque, computed once on the logged angle, shifted with it). The 95 %
intervals come from a moving-block bootstrap over the rows (blocks of ``10·window`` samples, 400 resamples, seeded): the residuals of smoothed signals are correlated,
so the textbook ``σ²(AᵀA)⁻¹`` would be too narrow.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..escaping import csv_header
from ..files import MAX_CSV_BYTES, read_input_text
from ..limits import MAX_DELAY_SAMPLES, MAX_WINDOW

#: Savitzky–Golay window of the regression's common filter, in seconds (rounded to an odd sample count).
DEFAULT_WINDOW_S = 0.3
#: Window (samples) of the light smoothing behind the velocity's sign and the model's coupling terms.
LIGHT_WINDOW = 21
DEFAULT_MAX_DELAY = 10
#: The largest ``--max-delay``: the scenario's own limit on ``sensors.delay_samples``. The widest
#: ``--window`` is :data:`MAX_WINDOW` (:mod:`ladrc.limits`; the log must also hold four windows and the delay).
MAX_DELAY = MAX_DELAY_SAMPLES
#: What a log may hold: angles within ±MAX_LOG_ANGLE rad, torques within ±MAX_LOG_TORQUE N·m, a sample
#: time within LOG_SAMPLE_TIME_RANGE s (the regression divides by h² and squares the torques).
MAX_LOG_ANGLE = 1e6
MAX_LOG_TORQUE = 1e9
LOG_SAMPLE_TIME_RANGE = (1e-7, 10.0)
BOOTSTRAP_SAMPLES = 400
#: A joint is "excited" when at least this many samples pass the velocity test.
MIN_SAMPLES = 200
#: The regression keeps the samples within a window of those where the joint's smoothed speed exceeds
#: this share of its peak: where it is excited, not where it is held while others move.
ACTIVE_SHARE = 0.05
#: Lower bounds of ``θ = [J, F_v, F_c, g]``: inertia and friction are physical (≥ 0), the offset is free.
LOWER_BOUNDS = np.array([0.0, 0.0, 0.0, -np.inf])
#: "Unexcited": ``b``'s 95 % interval is wider than ``±`` this share of ``b``.
UNEXCITED_SPREAD = 0.1
#: "Off the rigid model": ``b`` outside ``[1/B_RATIO, B_RATIO]`` times the model's ``1/D_jj`` at the log's poses.
B_RATIO = 1.25
#: "Off the rigid model": the residual holds more than this share of the torque's variation (rms).
RESIDUAL_SHARE = 0.05
#: "Friction at zero": the negative friction's torque (rms) is above this share of the torque's rms.
FRICTION_SHARE = 0.01
#: Poses of the log (evenly spaced among the rows used) at which the model's ``1/D_jj`` is averaged.
MODEL_POSES = 50


@dataclass(frozen=True)
class Log:
    """A measured log.

    Attributes
    ----------
    t : ndarray, shape (N,), s (uniformly sampled)
    q : ndarray, shape (N, n), rad
    tau : ndarray, shape (N, n), N·m
    source : str
    q_ref : ndarray, shape (N, n), rad, or None
        The reference the controller followed, when the log has it (``q_ref_j`` columns): the
        instruments of the regression (see the module docstring).
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    source: str = "<log>"
    q_ref: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.q.shape[1]

    @property
    def sample_time(self) -> float:
        return float(np.median(np.diff(self.t)))


def read_log(path: str | Path) -> Log:
    """Read ``t``, ``q_1..q_n``, ``tau_1..tau_n`` from a CSV with a header (other columns are ignored).

    Raises
    ------
    InputError
        Unreadable file, missing columns, fewer than 3 rows, non-uniform sampling.
    """
    p = Path(path)
    # the project's checked reader: a regular file, UTF-8, at most MAX_CSV_BYTES (no FIFO, no /dev/zero)
    head, _, body = read_input_text(p, "LOG", MAX_CSV_BYTES).partition("\n")
    header = [h.strip() for h in head.strip().split(",")]
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(f"LOG: {str(p)!r} is not a numeric CSV ({str(exc)[:200]})") from None
    if "t" not in header:
        raise InputError(f"LOG: {str(p)!r} has no column 't' (columns: {','.join(header)})")
    n = 0
    while f"q_{n + 1}" in header and f"tau_{n + 1}" in header:
        n += 1
    if n == 0:
        raise InputError(f"LOG: {str(p)!r} needs columns q_1, tau_1, ... (columns: {','.join(header)})")
    if data.shape[0] < 3 or data.shape[1] != len(header):
        raise InputError(f"LOG: {str(p)!r} needs at least 3 rows of {len(header)} numbers, got shape {data.shape}")
    col = lambda name: data[:, header.index(name)]  # noqa: E731
    t = col("t")
    dt = np.diff(t)
    if not np.all(dt > 0) or np.ptp(dt) > 1e-6 * np.median(dt) + 1e-12:
        raise InputError(f"LOG: {str(p)!r}: t must be uniformly sampled and increasing")
    q = np.column_stack([col(f"q_{j}") for j in range(1, n + 1)])
    tau = np.column_stack([col(f"tau_{j}") for j in range(1, n + 1)])
    q_ref = (np.column_stack([col(f"q_ref_{j}") for j in range(1, n + 1)])
             if all(f"q_ref_{j}" in header for j in range(1, n + 1)) else None)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(tau))):
        raise InputError(f"LOG: {str(p)!r} holds non-finite q or tau values")
    lo, hi = LOG_SAMPLE_TIME_RANGE
    if not lo <= float(np.median(dt)) <= hi:
        raise InputError(f"LOG: {str(p)!r}: its sample time {float(np.median(dt)):.3g} s is outside [{lo:g}, {hi:g}] s")
    for prefix, values, limit, unit in (("q", q, MAX_LOG_ANGLE, "rad"), ("tau", tau, MAX_LOG_TORQUE, "N·m"),
                                        ("q_ref", q_ref, MAX_LOG_ANGLE, "rad")):
        if values is None:
            continue
        bad = ~(np.abs(values) <= limit)  # non-finite too
        if bad.any():
            row, j = (int(x) for x in np.argwhere(bad)[0])
            raise InputError(f"LOG: {str(p)!r}: {prefix}_{j + 1} = {float(values[row, j])!r} on data row {row + 1} is not a "
                             f"number within ±{limit:g} {unit}")
    return Log(t, q, tau, str(p), q_ref)


def write_log(path: str | Path, log: Log) -> None:
    """Write ``t, q_1..q_n, tau_1..tau_n`` (and ``q_ref_1..q_ref_n`` when the log has them): the columns
    :func:`read_log` reads."""
    n = log.n
    names = ["t"] + [f"q_{j}" for j in range(1, n + 1)] + [f"tau_{j}" for j in range(1, n + 1)]
    blocks = [log.t[:, None], log.q, log.tau]
    if log.q_ref is not None:
        names += [f"q_ref_{j}" for j in range(1, n + 1)]
        blocks.append(log.q_ref)
    np.savetxt(path, np.hstack(blocks), delimiter=",", header=csv_header(names), comments="", fmt="%.17g")


def measured_log(result, sensor) -> Log:
    """What a hardware log of a simulated run would hold: the torque applied and the angle the sensor
    read (:class:`~ladrc.simulation.sensors.Sensor`: delay, encoder quantization, noise; the motor
    angle when ``sensor.measure`` is ``"motor"`` and the run has one).

    Parameters
    ----------
    result : SimulationResult
    sensor : SensorSpec
    """
    from ..simulation.sensors import Sensor

    x = result.theta if (sensor.measure == "motor" and result.theta is not None) else result.q
    s = Sensor(sensor, result.n)
    s.reset(x[0])
    q = np.array([s.read(row) for row in x])
    return Log(result.t.copy(), q, result.tau.copy(), f"{result.controller} (measured)", result.q_ref.copy())


@dataclass(frozen=True)
class JointEstimate:
    """The identified parameters of one joint.

    Attributes
    ----------
    joint : int (1-based)
    b : float, 1/(kg·m²)
    viscous_friction : float, N·m·s/rad
    coulomb_friction : float, N·m
    gravity_offset : float, N·m (what the model's gravity leaves)
    delay_samples : int
    ci95 : dict of str to (float, float)
        Bootstrap 95 % intervals of ``b``, ``viscous_friction``, ``coulomb_friction``, ``gravity_offset``.
    samples : int
        Samples used.
    rms_residual : float, N·m
    delay_residuals : ndarray, shape (max_delay + 1,), N·m: rms residual of each trial delay
    b_model : float, 1/(kg·m²), or nan without a model
        The model's ``1/D_jj(q)`` (CRBA) averaged over the log's poses in the rows used: the gain of
        joint ``j`` with the other joints held, which is what the estimate is of.
    unconstrained : dict of str to float
        The fit without the bounds ``J, F_v, F_c ≥ 0`` (``b``, ``viscous_friction``, ``coulomb_friction``).
    outside_method : dict of str to str
        The checks that found the log outside the method, code → one line (:func:`method_checks`):
        ``"unexcited"``, ``"delay_beyond_search"``, ``"rigid_model"``, ``"friction_at_zero"``; empty when none.
    """

    joint: int
    b: float
    viscous_friction: float
    coulomb_friction: float
    gravity_offset: float
    delay_samples: int
    ci95: dict
    samples: int
    rms_residual: float
    delay_residuals: np.ndarray
    b_model: float = float("nan")
    unconstrained: dict = None
    outside_method: dict = None

    def to_dict(self) -> dict:
        """The ``--json`` entry: ``b``, ``viscous_friction``, ``coulomb_friction``, ``delay_samples``, ``ci95``,
        ``outside_method`` (code → line)."""
        keys = ("b", "viscous_friction", "coulomb_friction")
        return {"b": self.b, "viscous_friction": self.viscous_friction, "coulomb_friction": self.coulomb_friction,
                "delay_samples": self.delay_samples, "ci95": {k: [float(x) for x in self.ci95[k]] for k in keys},
                "outside_method": dict(self.outside_method or {})}


def _smooth(x: np.ndarray, window: int, deriv: int = 0, h: float = 1.0) -> np.ndarray:
    from scipy.signal import savgol_filter

    return savgol_filter(x, window, 3, deriv=deriv, delta=h, axis=0, mode="interp")


def _common(x: np.ndarray, window: int) -> np.ndarray:
    """The regression's common filter ``S``: Savitzky–Golay smoothing applied twice (the cascade
    squares the filter's stopband, which matters: the second difference multiplies what leaks
    through at high frequency by up to ``4/h²``)."""
    return _smooth(_smooth(x, window), window)


def coupling_torque(robot, q: np.ndarray, h: float, j: int, window: int) -> np.ndarray:
    """The model's torque on joint ``j`` (0-based) from everything but its own acceleration:
    ``[rnea(q, q̇, q̈ with q̈_j = 0)]_j`` = gravity, Coriolis and centrifugal terms and the other joints'
    accelerations through ``D_jk``; shape (N,), N·m, evaluated on the angle smoothed by the regression's
    own filter ``S`` (``q̇``, ``q̈`` its central differences, as for the regressors), so that it stands
    for ``S`` of the model torque without differentiating a noisy angle twice on a short window.
    ``q``: shape (N, n), rad; the two end samples repeat their neighbours."""
    import pinocchio as pin

    qs = _common(q, window)
    v = np.empty_like(qs)
    a = np.empty_like(qs)
    v[1:-1] = (qs[2:] - qs[:-2]) / (2.0 * h)
    a[1:-1] = (qs[2:] - 2.0 * qs[1:-1] + qs[:-2]) / (h * h)
    v[0], v[-1], a[0], a[-1] = v[1], v[-2], a[1], a[-2]
    a[:, j] = 0.0
    model = robot.model
    data = model.createData()
    return np.array([pin.rnea(model, data, qs[k], v[k], a[k])[j] for k in range(q.shape[0])])


def _rows(x: np.ndarray, h: float, window: int, smoothing: float | None) -> np.ndarray:
    """``S[ẍ, ẋ, sign ẋ, 1]`` of one angle signal ``x`` (shape (N,)), rows for samples 1..N-2."""
    qs = _common(x, window)
    acc = (qs[2:] - 2.0 * qs[1:-1] + qs[:-2]) / (h * h)
    vel = (qs[2:] - qs[:-2]) / (2.0 * h)
    v_light = _smooth(x, LIGHT_WINDOW, 1, h)
    sign = np.sign(v_light) if smoothing is None else np.tanh(v_light / smoothing)
    return np.column_stack([acc, vel, _common(sign, window)[1:-1], np.ones_like(vel)])


def _regression(q: np.ndarray, tau: np.ndarray, other: np.ndarray | None, j: int, h: float, window: int,
                smoothing: float | None = None, q_ref: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Rows ``A = S[q̈, q̇, sign q̇, 1]``, right-hand side ``S[tau] − S[other]`` of joint ``j``, with
    ``q_ref`` the instruments ``Z`` (the same rows of the reference), and the indices (into ``q``) of
    the rows kept: every signal smoothed by the same filter ``S`` (aligned samples, the filter's ends
    dropped)."""
    A = _rows(q[:, j], h, window, smoothing)
    tau_mid = 0.5 * (tau[:-1, j] + tau[1:, j])  # held torque of the intervals before and after sample k
    rhs = _common(tau_mid, window)[:-1] - (0.0 if other is None else other[1:-1])  # other: already S-smoothed
    # Rows where the joint itself moves (and the window around them); not the filter's ends.
    speed = np.abs(A[:, 1])
    moving = speed > ACTIVE_SHARE * speed.max() if speed.size else speed.astype(bool)
    keep = np.convolve(moving.astype(float), np.ones(2 * window + 1), mode="same") > 0
    keep[:window] = False
    keep[A.shape[0] - window:] = False
    Z = None
    if q_ref is not None:  # the acceleration is the noisy regressor: its instrument is the reference's
        Z = A.copy()
        Z[:, 0] = _rows(q_ref[:, j], h, window, smoothing)[:, 0]
        Z = Z[keep]
    return A[keep], rhs[keep], Z, np.flatnonzero(keep) + 1


def _solve(A: np.ndarray, y: np.ndarray, Z: np.ndarray | None, bounded: bool = True) -> np.ndarray:
    """Least squares ``min |A θ − y|`` or, with instruments, the instrumental-variable ``(ZᵀA) θ = Zᵀy``;
    ``bounded``: subject to ``θ ≥`` :data:`LOWER_BOUNDS` (``J, F_v, F_c ≥ 0``), a bounded least squares
    (``scipy.optimize.lsq_linear``, method ``"bvls"``) on the same system where the plain solution
    leaves the bounds (for least squares, on its QR triangle: the same minimizer)."""
    from scipy.linalg import lstsq
    from scipy.optimize import lsq_linear

    M, r = (A, y) if Z is None else (Z.T @ A, Z.T @ y)
    theta = lstsq(M, r)[0]
    if not bounded or np.all(theta >= LOWER_BOUNDS):
        return theta
    if M.shape[0] > M.shape[1]:
        Q, R = np.linalg.qr(M)
        M, r = R, Q.T @ r
    return lsq_linear(M, r, bounds=(LOWER_BOUNDS, np.inf), method="bvls").x


def identify_joint(log: Log, j: int, robot=None, window: int | None = None, max_delay: int = DEFAULT_MAX_DELAY,
                   friction_smoothing: float | None = None, seed: int = 0,
                   progress: Callable[[str, float], None] | None = None) -> JointEstimate:
    """Identify joint ``j`` (0-based) from ``log`` (see the module docstring).

    Parameters
    ----------
    log : Log
    j : int
    robot : Robot, optional
        The model whose gravity, velocity terms and coupling (:func:`coupling_torque`) are taken as
        known (default: none, a lone joint).
    window : int, optional
        Savitzky–Golay window (odd, samples; default about 0.3 s).
    max_delay : int
        Largest delay tried, samples.
    friction_smoothing : float, rad/s, optional
        ``ε`` of the scenario's smooth sign ``tanh(q̇/ε)`` (``robot.joints.friction_smoothing``);
        default: the plain sign.
    seed : int
        Seed of the bootstrap.
    progress : callable(stage, fraction), optional
        Told as the work goes: ``stage`` one of ``"model torque"``, ``"delay d/max_delay"``,
        ``"bootstrap"``, ``"done"``; ``fraction`` of this joint's work done, 0 to 1, non-decreasing
        (weights from a measured run: the model torque 20 %, the delay search 60 %, the bootstrap 20 %).

    Raises
    ------
    InputError
        A bad window or delay, or a log too short for them.
    """
    h = log.sample_time
    if window is None:
        window = max(5, int(round(DEFAULT_WINDOW_S / h)) | 1)
    if not 5 <= window <= MAX_WINDOW or window % 2 == 0:
        raise InputError(f"--window: must be odd, from 5 to {MAX_WINDOW}, got {window}")
    if not 0 <= max_delay <= MAX_DELAY:
        raise InputError(f"--max-delay: expected an integer from 0 to {MAX_DELAY}, got {max_delay}")
    N = log.t.size
    if N - max_delay < 4 * window + MIN_SAMPLES:
        raise InputError(f"LOG: {N} samples are too few for a {window}-sample window and {max_delay} samples of delay")
    tell = progress if progress is not None else (lambda stage, fraction: None)
    tell("model torque", 0.0)
    # The model's torque is a function of the angle's path: computed once on the logged angle, then
    # shifted with it for each trial delay.
    other_all = None if robot is None else coupling_torque(robot, log.q, h, j, window)
    residuals = np.full(max_delay + 1, np.inf)
    for d in range(max_delay + 1):  # q_log(k + d) is the angle the torque tau(k) moved
        tell(f"delay {d}/{max_delay}", 0.2 + 0.6 * d / (max_delay + 1))
        other = None if other_all is None else other_all[d:]
        A, y, _, _ = _regression(log.q[d:], log.tau[:N - d], other, j, h, window, friction_smoothing)
        r = y - A @ _solve(A, y, None, bounded=False)
        residuals[d] = float(np.sqrt(np.mean(r**2)))
    d = int(np.argmin(residuals))
    tell("bootstrap", 0.8)
    A, y, Z, rows = _regression(log.q[d:], log.tau[:N - d], None if other_all is None else other_all[d:], j, h,
                                window, friction_smoothing, None if log.q_ref is None else log.q_ref[:N - d])
    free = _solve(A, y, Z, bounded=False)
    theta = _solve(A, y, Z)
    rms = float(np.sqrt(np.mean((y - A @ theta) ** 2)))
    m = A.shape[0]
    block = min(m, 10 * window)
    rng = np.random.default_rng(seed)
    boots = np.empty((BOOTSTRAP_SAMPLES, 4))
    nblocks = max(1, m // block)
    for i in range(BOOTSTRAP_SAMPLES):
        if i % 40 == 0:
            tell("bootstrap", 0.8 + 0.2 * i / BOOTSTRAP_SAMPLES)
        idx = (rng.integers(0, m - block + 1, nblocks)[:, None] + np.arange(block)).reshape(-1)
        boots[i] = _solve(A[idx], y[idx], None if Z is None else Z[idx])
    J, fv, fc, g = (float(x) for x in theta)
    if not np.all(np.isfinite(theta)):
        raise InputError(f"LOG: joint {j + 1} of {log.source!r}: the regression gives no usable inertia (J = {J:.3g} "
                         f"kg·m²): the log does not excite the joint's acceleration")
    with np.errstate(divide="ignore"):
        bb = 1.0 / boots[:, 0]
    b = 1.0 / J if J > 0 else np.inf
    b_free = 1.0 / float(free[0]) if free[0] != 0 else np.inf
    pct = lambda x: (float(np.percentile(x, 2.5)), float(np.percentile(x, 97.5)))  # noqa: E731
    ci = {"b": pct(bb), "viscous_friction": pct(boots[:, 1]), "coulomb_friction": pct(boots[:, 2]),
          "gravity_offset": pct(boots[:, 3])}
    b_model = float("nan")
    if robot is not None:
        from ..robot.dynamics import mass_matrix

        pick = rows[np.linspace(0, rows.size - 1, min(MODEL_POSES, rows.size)).astype(int)] + d
        b_model = float(np.mean([1.0 / mass_matrix(robot, log.q[k])[j, j] for k in pick]))
    unconstrained = {"b": b_free, "viscous_friction": float(free[1]), "coulomb_friction": float(free[2])}
    rms_of = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    fit = {"inertial_rms": rms_of(J * A[:, 0]),
           "unconstrained_rms": {"viscous_friction": rms_of(free[1] * A[:, 1]),
                                 "coulomb_friction": rms_of(free[2] * A[:, 2])},
           "torque_rms": float(np.std(y)), "residual": y - A @ theta}
    tell("done", 1.0)
    est = JointEstimate(j + 1, b, fv, fc, g, d, ci, m, rms, residuals, b_model, unconstrained, {})
    return dataclasses.replace(est, outside_method=method_checks(est, fit, max_delay, h))


def _resonance(residual: np.ndarray, h: float) -> float:
    """The frequency (Hz) of the largest peak of the residual's spectrum per log-frequency, ``f·P(f)`` (``P`` a
    Hann-windowed periodogram): a chirp spends the same time in every decade, so its power per hertz falls
    as ``1/f`` and ``P`` alone would peak at the chirp's start."""
    r = residual - residual.mean()
    f = np.fft.rfftfreq(r.size, h)
    spec = f * np.abs(np.fft.rfft(r * np.hanning(r.size))) ** 2
    return float(f[int(np.argmax(spec))]) if spec.size > 1 else 0.0


def method_checks(e: JointEstimate, fit: dict, max_delay: int, h: float) -> dict:
    """Where the log of joint ``e.joint`` is outside the method, code → one line (empty: inside it).

    * ``"unexcited"``: ``J ≤ 0``, the fitted inertial torque ``J S q̈`` smaller (rms) than the residual,
      or a fit that is good (residual within :data:`RESIDUAL_SHARE` of the torque) but leaves ``b``'s
      95 % interval wider than ``±``:data:`UNEXCITED_SPREAD`: the joint did not move (or accelerate)
      enough for ``b``;
    * ``"delay_beyond_search"``: the best delay is the search's largest (``max_delay > 0``): the true
      one may be longer;
    * ``"rigid_model"``: ``b`` outside ``[1/B_RATIO, B_RATIO]`` times the model's ``1/D_jj`` at the
      log's poses, or a residual above :data:`RESIDUAL_SHARE` of the torque's rms: the arm is not the
      rigid model (flexible joints, a payload or inertias the URDF lacks); the residual's spectral
      peak is named (a resonance there is a flexible joint's);
    * ``"friction_at_zero"``: a friction the unconstrained fit gave negative, held at 0, where that
      negative friction's torque (rms) is above the residual's and :data:`FRICTION_SHARE` of the torque's
      (not the scatter of a friction that is 0).

    Parameters
    ----------
    e : JointEstimate
    fit : dict with ``inertial_rms`` (N·m), ``unconstrained_rms`` (the unconstrained friction terms' torque
        rms, N·m, by name), ``torque_rms`` (N·m), ``residual`` (ndarray, N·m)
    max_delay : int, samples
    h : float, s
    """
    out = {}
    j = e.joint
    lo, hi = e.ci95["b"]
    spread = (hi - lo) / (2.0 * e.b) if e.b > 0 and math.isfinite(e.b) else math.inf
    share = e.rms_residual / fit["torque_rms"] if fit["torque_rms"] > 0 else 0.0
    if (not e.b > 0 or fit["inertial_rms"] < e.rms_residual
            or (not spread <= UNEXCITED_SPREAD and share <= RESIDUAL_SHARE)):
        out["unexcited"] = (f"joint {j}: too little excitation (b's 95 % interval ±{100 * spread:.3g} %, the inertial "
                            f"torque rms {fit['inertial_rms']:.3g} N·m against a residual of {e.rms_residual:.3g} N·m): "
                            f"b and friction are not determined; "
                            f"excite it (ladrc identify --excite S.toml --joints {j})")
    if max_delay > 0 and e.delay_samples == max_delay:
        out["delay_beyond_search"] = (f"joint {j}: the best delay is the search's largest, {max_delay} samples: the "
                                      f"true delay may be longer (rerun with --max-delay {2 * max_delay})")
    ratio = e.b / e.b_model if math.isfinite(e.b_model) and e.b_model > 0 else 1.0
    if "unexcited" not in out and (not 1.0 / B_RATIO <= ratio <= B_RATIO or share > RESIDUAL_SHARE):
        out["rigid_model"] = (f"joint {j}: the rigid model does not fit (b is {ratio:.3g}× the model's 1/D_jj, the "
                              f"residual {100 * share:.3g} % of the torque, its spectrum peaking at "
                              f"{_resonance(fit['residual'], h):.3g} Hz): a flexible joint (excite below its "
                              f"resonance: lower --f1), a payload or inertias the model lacks; b is not the "
                              f"model's rigid-joint gain")
    clamped = [f"{name} {e.unconstrained[key]:.3g}" for key, name in
               (("viscous_friction", "viscous"), ("coulomb_friction", "Coulomb"))
               if e.unconstrained[key] < 0
               and fit["unconstrained_rms"][key] > max(e.rms_residual, FRICTION_SHARE * fit["torque_rms"])]
    if clamped and "unexcited" not in out:
        out["friction_at_zero"] = (f"joint {j}: friction held at 0 where the unconstrained fit was negative "
                                   f"({', '.join(clamped)}): the log does not determine it, or the friction is not "
                                   f"F_v q̇ + F_c s(q̇)")
    return out


def excited_joints(log: Log, window: int = LIGHT_WINDOW, min_samples: int = MIN_SAMPLES) -> list[int]:
    """Joints (0-based) that move: at least ``min_samples`` samples faster than 20 % of the fastest joint's
    peak velocity (the others are taken as held)."""
    h = log.sample_time
    if log.t.size < window + min_samples:
        raise InputError(f"LOG: {log.source!r} has {log.t.size} rows, too few to identify a joint (at least "
                         f"{window + min_samples})")
    vel = np.abs(np.diff(_smooth(log.q, window), axis=0)) / h
    peak = float(vel.max()) if vel.size else 0.0
    if peak == 0.0:
        return []
    return [j for j in range(log.n) if int(np.sum(vel[:, j] > 0.2 * peak)) >= min_samples]
