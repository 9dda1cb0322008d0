"""Hardware effects: actuator limits, anti-windup, flexible joints, friction, sensors, scenario plumbing.

Most checks run on the 1-DOF rotor fixture (``tests/data/rotor.urdf``: ``J q̈ = tau``,
``J = 0.05`` kg·m², no gravity, no friction), where the expected motion has a closed form:

* a flexible rotor (motor inertia ``B_m``, spring ``k``, damper ``d``) oscillates in
  ``q - theta`` at ``ω = sqrt(k (1/B_m + 1/J))``;
* as ``k → ∞`` it becomes the rigid rotor with inertia ``J + B_m``, the difference
  being of the order of the spring deflection ``tau/k``;
* under a constant torque and smoothed Coulomb/Stribeck friction the joint creeps at
  the root of ``F(v) = tau`` or accelerates at ``(tau - F_c)/J``.

The paper arm (6 DOF) is used only where the coupled, gravity-loaded arm matters, for
at most 0.3 s of simulated time.
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from ladrc.analysis.metrics import SETTLING_BAND, compute_metrics, overshoot_pct
from ladrc.controllers import LADRC, PID, model_b0
from ladrc.errors import ScenarioError
from ladrc.robot import gravity_torque, load_builtin, load_urdf
from ladrc.scenario import build, load_scenario, load_scenario_text, run_setup
from ladrc.signals import ConstantDisturbance, StepReference
from ladrc.engines import simulate
from ladrc.simulation import DEFAULT_FRICTION_SMOOTHING, Drives, Plant, SensorSpec, auto_substeps
from ladrc.simulation.plant import AUTO_STEP_TARGET

DATA = Path(__file__).parent / "data"
ROTOR_URDF = DATA / "rotor.urdf"
H = 1e-3
J = 0.05  # rotor.urdf inertia, kg·m²
G = 9.81


@pytest.fixture(scope="module")
def rotor():
    return load_urdf(ROTOR_URDF)


@pytest.fixture(scope="module")
def paper_arm():
    return load_builtin("paper-arm")


# --------------------------------------------------------------------------- helpers

def drives(n: int = 1, *, rotor_inertia=0.0, stiffness=math.inf, damping=0.0, viscous=0.0, coulomb=0.0,
           stribeck=0.0, stribeck_velocity=0.05, smoothing=DEFAULT_FRICTION_SMOOTHING,
           side="motor") -> Drives:
    """Drives with every per-joint parameter given as a scalar (applied to all ``n`` joints)."""
    vec = lambda x: np.array(np.broadcast_to(np.asarray(x, dtype=float), (n,)))  # noqa: E731
    return Drives(vec(rotor_inertia), vec(stiffness), vec(damping), vec(viscous), vec(coulomb), vec(stribeck),
                  vec(stribeck_velocity), smoothing, side)


def none(n: int = 1) -> ConstantDisturbance:
    return ConstantDisturbance(np.zeros(n))


def step(value) -> StepReference:
    return StepReference(np.atleast_1d(np.asarray(value, dtype=float)))


class Recorder:
    """Wraps a controller and records what it was given (the sensor reading) and its state."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.y: list[np.ndarray] = []
        self.calls: list[tuple] = []
        self.integral: list[np.ndarray] = []

    def reset(self, q0, v0) -> None:
        self.y.clear()
        self.calls.clear()
        self.integral.clear()
        self.inner.reset(q0, v0)

    def update(self, t, q, q_ref, v_ref, a_ref):
        self.y.append(np.array(q, dtype=float))
        self.calls.append((t, np.array(q), np.array(q_ref), np.array(v_ref), np.array(a_ref)))
        tau = self.inner.update(t, q, q_ref, v_ref, a_ref)
        if hasattr(self.inner, "integral"):
            self.integral.append(self.inner.integral)
        return tau

    @property
    def measurements(self) -> np.ndarray:
        return np.array(self.y)


class ConstantTorque:
    """Applies the same drive torque at every sample."""

    def __init__(self, tau) -> None:
        self.tau = np.atleast_1d(np.asarray(tau, dtype=float))

    def reset(self, q0, v0) -> None:
        pass

    def update(self, t, q, q_ref, v_ref, a_ref):
        return self.tau.copy()


class ClippedPID:
    """A PID that knows nothing of the actuator limit; its output is clipped afterwards
    (what an actuator that saturates on its own does to an unaware controller)."""

    def __init__(self, pid: PID, limit: float) -> None:
        self.pid = pid
        self.limit = limit

    def reset(self, q0, v0) -> None:
        self.pid.reset(q0, v0)

    def update(self, t, q, q_ref, v_ref, a_ref):
        return np.clip(self.pid.update(t, q, q_ref, v_ref, a_ref), -self.limit, self.limit)


def rotor_scenario(tmp_path: Path, body: str, name: str = "hw") -> Path:
    """A scenario file on the rotor fixture; ``body`` supplies everything after ``[robot]``'s urdf."""
    text = textwrap.dedent(f"""
        name = "{name}"
        duration = 0.2
        sample_time = 0.001
        [robot]
        urdf = "{ROTOR_URDF.resolve().as_posix()}"
    """) + textwrap.dedent(body)
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


# --------------------------------------------------------------------------- 1. torque limits, LADRC anti-windup

def test_torque_limit_bounds_the_applied_torque_and_the_plant_gets_exactly_it(rotor):
    limit = 0.5
    c = LADRC(H, [10.0], [1.0 / J], torque_limit=[limit])
    r = simulate(rotor, c, step(1.0), none(), np.zeros(1), np.zeros(1), 1.0, H)
    assert r.tau_cmd is not None
    assert np.max(np.abs(r.tau)) <= limit
    # Not vacuous: the law asked for kp·e/b0 = 100·1/20 = 5 N·m, ten times the limit.
    assert np.max(np.abs(r.tau_cmd)) > 5 * limit
    assert np.any(np.abs(r.tau) == limit)
    # The rotor is J q̈ = tau and tau is held over each sample, so the logged tau fixes the motion
    # exactly (RK4 is exact for constant acceleration): the plant received the limited torque.
    q, v, tau = r.q[:, 0], r.v[:, 0], r.tau[:, 0]
    np.testing.assert_allclose(q[1:], q[:-1] + H * v[:-1] + 0.5 * H * H * tau[:-1] / J, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[1:], v[:-1] + H * tau[:-1] / J, rtol=0, atol=1e-12)


def test_ladrc_anti_windup_removes_most_of_the_overshoot_under_saturation(rotor):
    # A 1 rad step with the torque limited to 0.5 N·m (a tenth of the 5 N·m the law first asks for):
    # the move takes ~0.6 s at the limit. Fed the unlimited command, the observer sees the rotor
    # accelerate at 10 rad/s² where it expected 100 and attributes the missing 90 rad/s² to the
    # disturbance; that estimate (z3) keeps the command saturated long after it should brake, so
    # the rotor overshoots by more than the step itself (measured 111 %). Fed the applied torque,
    # z3 stays ≈ 0 (b0 = 1/J is exact here, f = 0) and the loop is a saturated PD on the true
    # state, which brakes in time (measured 0.0 %). A factor 3 leaves a wide margin.
    limit = 0.5
    ov = {}
    for aw in (True, False):
        c = LADRC(H, [10.0], [1.0 / J], torque_limit=[limit], anti_windup=aw)
        r = simulate(rotor, c, step(1.0), none(), np.zeros(1), np.zeros(1), 3.0, H)
        assert np.max(np.abs(r.tau)) <= limit
        ov[aw] = overshoot_pct(r.q[:, 0], r.q_ref[:, 0])
    msg = f"overshoot with anti_windup: {ov[True]:.2f} %, without: {ov[False]:.2f} %"
    assert ov[False] > 50.0, msg  # the saturation really winds the observer up
    assert ov[True] < 5.0, msg
    assert ov[True] * 3.0 <= ov[False], msg


def test_torque_rate_limit_bounds_every_change_starting_from_zero(rotor):
    rate, limit = 50.0, 2.0  # N·m/s: 0.05 N·m per sample; the first command is 5 N·m
    c = LADRC(H, [10.0], [1.0 / J], torque_limit=[limit], torque_rate_limit=[rate])
    r = simulate(rotor, c, step(1.0), none(), np.zeros(1), np.zeros(1), 1.0, H)
    tau = r.tau[:, 0]
    bound = rate * H * (1 + 1e-12)
    assert abs(tau[0]) <= bound  # the drive starts unpowered: tau(-1) = 0
    assert np.max(np.abs(np.diff(tau))) <= bound
    assert np.max(np.abs(tau)) <= limit
    # Not vacuous: the rate limit binds (the command is far from the applied torque at the start).
    assert np.isclose(tau[0], rate * H, rtol=1e-12)
    assert np.any(np.abs(r.tau_cmd[:, 0] - tau) > 10 * rate * H)


# --------------------------------------------------------------------------- 2. PID anti-windup

PID_GAINS = dict(kp=[10.0], ki=[20.0], kd=[2.0])
PID_LIMIT = 0.2  # N·m: the 1 rad step asks for 10 N·m; the first stretch at the limit lasts 0.53 s


def test_pid_integral_is_frozen_while_saturated_toward_the_error(rotor):
    rec = Recorder(PID(H, **PID_GAINS, torque_limit=[PID_LIMIT]))
    r = simulate(rotor, rec, step(1.0), none(), np.zeros(1), np.zeros(1), 2.0, H)
    tau, e = r.tau[:, 0], (r.q_ref - r.q)[:, 0]
    integral = np.array(rec.integral)[:, 0]
    saturated = np.abs(tau) == PID_LIMIT
    end = int(np.argmin(saturated))  # first unsaturated sample: the saturated interval is [0, end)
    assert end * H > 0.4, f"saturated for only {end * H:.3f} s"
    assert np.all(np.sign(tau[:end]) == np.sign(e[:end]))  # saturated in the direction of the error
    # Conditional integration: the integral never leaves its initial 0 over the whole interval ...
    np.testing.assert_array_equal(integral[:end], 0.0)
    # ... whereas the same PID without limits, fed the same measurements, integrates h·Σe.
    free = PID(H, **PID_GAINS)
    free.reset(np.zeros(1), np.zeros(1))
    for t, y, qr, vr, ar in rec.calls[:end]:
        free.update(t, y, qr, vr, ar)
    grown = float(free.integral[0])
    np.testing.assert_allclose(grown, H * np.sum(e[:end]), rtol=1e-12)
    assert grown > 0.3, f"unlimited PID integral over the saturated interval: {grown:.3f} rad·s"
    # And integration resumes once the output leaves the limit (the freeze is conditional).
    assert np.any(integral[end:] != 0.0)


@pytest.mark.slow
def test_pid_anti_windup_overshoots_less_than_an_unaware_clipped_pid(rotor):
    # The unaware PID goes on integrating while clipped: ~0.46 rad·s over its first 0.8 s at the limit,
    # i.e. ~9 N·m of integral torque, 45 times the limit, which only negative error can unwind. The
    # rotor swings to 2.56 rad (measured overshoot 156 %; left running, the swings grow). With
    # conditional integration the integral starts from 0 when the output desaturates and the
    # overshoot is that of the saturated PD part (measured 17 %): factor 9; we require 4.
    ov = {}
    for label, ctrl in (("anti-windup", PID(H, **PID_GAINS, torque_limit=[PID_LIMIT])),
                        ("unaware", ClippedPID(PID(H, **PID_GAINS), PID_LIMIT))):
        r = simulate(rotor, ctrl, step(1.0), none(), np.zeros(1), np.zeros(1), 4.0, H)
        assert np.max(np.abs(r.tau)) <= PID_LIMIT
        ov[label] = overshoot_pct(r.q[:, 0], r.q_ref[:, 0])
    msg = f"overshoot with anti-windup: {ov['anti-windup']:.1f} %, unaware clipped PID: {ov['unaware']:.1f} %"
    assert ov["unaware"] > 100.0, msg
    assert ov["anti-windup"] * 4.0 <= ov["unaware"], msg


# --------------------------------------------------------------------------- 3. flexible joint → rigid limit

def test_stiff_flexible_rotor_reproduces_the_rigid_rotor_with_armature(rotor):
    bm, k = 0.05, 1e6
    flex = Plant(rotor, drives(rotor_inertia=bm, stiffness=k, damping=20.0))
    rigid = Plant(rotor, drives(rotor_inertia=bm))
    runs = [simulate(p, LADRC(H, [10.0], [1.0 / (J + bm)]), step(0.5), none(), np.zeros(1), np.zeros(1), 0.3, H)
            for p in (flex, rigid)]
    assert runs[0].substeps > 1 and runs[1].substeps == 1
    diff = float(np.max(np.abs(runs[0].q - runs[1].q)))
    # The link trails the motor by the spring deflection tau_J/k; the loop reacts to it, so the
    # difference is of the order of max|tau|/k = 5e-6 rad (measured 1.1e-6 rad).
    scale = float(np.max(np.abs(runs[0].tau))) / k
    assert diff < 1e-4 and diff < 2 * scale, f"max |q_flex - q_rigid| = {diff:.3g} rad (tau/k = {scale:.3g})"
    # Not vacuous: the motor really is a separate body (its angle differs from the link's).
    assert np.max(np.abs(runs[0].theta - runs[0].q)) > 0


def test_flexible_paper_arm_approaches_the_rigid_arm_like_one_over_k(paper_arm):
    # Paper arm, 160:1 gears with 2e-4 kg·m² rotors (B_m = 5.12 kg·m²), transmission damping 20,
    # LADRC wc = 10 and a 0.1 rad step from a gravity-loaded pose. The largest difference is the
    # early sag: the arm starts with relaxed springs and zero torque, so each spring must first
    # deflect by ≈ G/k (G_2 ≈ 97 N·m) to carry the links. Measured max |q_flex - q_rigid| over
    # 0.3 s: 4.9e-4 rad (k = 1e5) and 5.5e-5 rad (k = 1e6), ratio 8.8 for a tenfold k.
    q0 = np.array([0.1, 0.2, 0.3, 0.1, 0.0, 0.0])
    bm = 160.0**2 * 2e-4
    vf = paper_arm.viscous_friction
    plants = {k: Plant(paper_arm, drives(6, rotor_inertia=bm, stiffness=k, damping=0.0 if math.isinf(k) else 20.0,
                                         viscous=vf))
              for k in (math.inf, 1e5, 1e6)}
    b0 = model_b0(plants[math.inf].rigid_equivalent, q0)
    runs = {k: simulate(p, LADRC(H, np.full(6, 10.0), b0), step(q0 + 0.1), none(6), q0, np.zeros(6), 0.3, H)
            for k, p in plants.items()}
    d5, d6 = (float(np.max(np.abs(runs[k].q - runs[math.inf].q))) for k in (1e5, 1e6))
    msg = f"max |q_flex - q_rigid|: k=1e5 {d5:.3g} rad, k=1e6 {d6:.3g} rad, ratio {d5 / d6:.2f}"
    assert d6 < 2e-4, msg
    assert d5 / d6 >= 5.0, msg


# --------------------------------------------------------------------------- 4. natural frequency, sensor torque

def half_period_crossings(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times where ``x`` crosses its mid-range, by linear interpolation between samples."""
    x = x - 0.5 * (x.max() + x.min())
    i = np.flatnonzero(np.sign(x[:-1]) != np.sign(x[1:]))
    return t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])


@pytest.mark.parametrize("k", [1e3, 2e4, 1e5])
def test_free_oscillation_of_a_flexible_joint_has_the_two_mass_frequency(rotor, k):
    # Zero controller torque (PID with zero gains), no friction, no transmission damping; a constant
    # 1 N·m on the link from t = 0 accelerates both bodies and excites the two-mass mode, so
    # q - theta = A (1 - cos ωt) with ω = sqrt(k (1/B_m + 1/J)). The sample time is set to 40 samples
    # per period (it only sets the logging rate here) and 12 periods are logged.
    # Measured relative error: 5e-6 (RK4's phase error, (ωh)⁴/120 with ωh = 2π/40). The nearest
    # wrong answers, the motor or the link alone on the spring, are 15 % and 47 % away.
    bm = 0.02
    omega = math.sqrt(k * (1.0 / bm + 1.0 / J))
    h = 2 * math.pi / omega / 40
    plant = Plant(rotor, drives(rotor_inertia=bm, stiffness=k))
    r = simulate(plant, PID(h, [0.0]), step(0.0), ConstantDisturbance(np.array([1.0])), np.zeros(1),
                 np.zeros(1), 12 * 2 * math.pi / omega, h)
    assert np.all(r.tau == 0.0)
    x = (r.q - r.theta)[:, 0]
    # Quasi-static part: the spring pulls the motor along, k (q - theta) oscillates about B_m/(B_m + J) · 1 N·m.
    np.testing.assert_allclose(0.5 * (x.max() + x.min()), bm / (bm + J) / k, rtol=1e-3)
    tc = half_period_crossings(r.t, x)
    assert tc.size >= 20
    measured = math.pi * (tc.size - 1) / (tc[-1] - tc[0])
    err = measured / omega - 1.0
    assert abs(err) < 0.01, f"k = {k:g}: ω measured {measured:.6g}, expected {omega:.6g} rad/s ({err:+.2e})"


def test_logged_sensor_torque_is_spring_plus_damper(rotor):
    # tau_sensor = k (theta - q) + d (theta' - q'); theta' is recovered from the logged theta by a
    # central difference (relative error (ωh)²/6 ≈ 2e-4 at 200 samples per period), q' is the logged v.
    # The damper term is ~25 % of the reading here, so dropping it fails by far.
    bm, k, d = 0.02, 1e3, 2.0
    omega = math.sqrt(k * (1.0 / bm + 1.0 / J))
    h = 2 * math.pi / omega / 200
    plant = Plant(rotor, drives(rotor_inertia=bm, stiffness=k, damping=d))
    r = simulate(plant, PID(h, [0.0]), step(0.0), ConstantDisturbance(np.array([1.0])), np.zeros(1),
                 np.zeros(1), 3 * 2 * math.pi / omega, h)
    theta, q, v, ts = r.theta[:, 0], r.q[:, 0], r.v[:, 0], r.tau_sensor[:, 0]
    w = np.gradient(theta, h)
    expected = k * (theta - q) + d * (w - v)
    scale = float(np.max(np.abs(ts)))
    np.testing.assert_allclose(ts[1:-1], expected[1:-1], rtol=0, atol=1e-3 * scale)
    assert np.max(np.abs(ts - k * (theta - q))) > 0.1 * scale  # the damper term is present


# --------------------------------------------------------------------------- 5. auto_substeps

def test_auto_substeps_is_one_for_the_rigid_paper_arm():
    setup = build(load_scenario("paper-tracking"))
    assert not setup.plant.any_flexible
    assert auto_substeps(setup.plant, setup.q0, setup.scenario.sample_time) == 1


@pytest.mark.parametrize("k", [1e4, 1e5, 1e6])
def test_auto_substeps_follows_the_transmission_frequency(rotor, k):
    # Two inertias of 0.05 kg·m² on a lightly damped spring: the mode's root magnitude is
    # sqrt(k/M) with M = B_m J/(B_m + J) = 0.025, and RK4 steps are sized so that rate·step <= 0.2.
    bm = 0.05
    n = auto_substeps(Plant(rotor, drives(rotor_inertia=bm, stiffness=k, damping=2.0)), np.zeros(1), H)
    rate = math.sqrt(k / (bm * J / (bm + J)))
    assert n == math.ceil(rate * H / AUTO_STEP_TARGET) and n > 1


def test_auto_substeps_is_accurate_not_just_stable(rotor):
    # Undamped k = 1e5 rotor (the worst case for accumulated phase error) under LADRC, and the
    # flexible, frictional paper-experiment arm with its sensors: auto substeps vs 4x as many.
    # Measured differences: 9.7e-8 rad (rotor) and 4e-12 rad (arm; its springs are damped).
    # Half the auto substeps gives 1.5e-6 rad on the rotor, so 1e-6 rad is a real bound.
    plant = Plant(rotor, drives(rotor_inertia=0.05, stiffness=1e5))
    n = auto_substeps(plant, np.zeros(1), H)
    assert n > 1
    q = [simulate(plant, LADRC(H, [10.0], [10.0]), step(0.5), none(), np.zeros(1), np.zeros(1), 0.3, H,
                  substeps=m).q for m in (n, 4 * n)]
    assert np.max(np.abs(q[0] - q[1])) < 1e-6, f"rotor: {np.max(np.abs(q[0] - q[1])):.3g} rad"

    s = build(load_scenario("paper-experiment"))
    h = s.scenario.sample_time
    n = auto_substeps(s.plant, s.q0, h)
    assert n > 1
    runs = [simulate(s.plant, s.make_controller("LADRC"), s.reference, s.disturbance, s.q0, s.v0, 0.3, h,
                     sensor=s.sensor, substeps=m) for m in (n, 4 * n)]
    assert runs[0].substeps == n
    for name in ("q", "theta"):
        d = np.max(np.abs(getattr(runs[0], name) - getattr(runs[1], name)))
        assert d < 1e-6, f"paper-experiment {name}: {d:.3g} rad"


# --------------------------------------------------------------------------- 6. friction

FC, FS, WS = 1.0, 0.5, 0.05  # Coulomb, Stribeck (N·m), Stribeck velocity (rad/s); ε is the default 1e-2


def friction_rotor(rotor, **kw) -> Plant:
    return Plant(rotor, drives(coulomb=FC, stribeck=FS, stribeck_velocity=WS, **kw))


def test_torque_below_breakaway_only_creeps_at_the_regularized_speed(rotor):
    # With the smooth sign tanh(v/ε) a held torque below the static friction does not stop the joint:
    # it creeps at the root of F(v) = tau, of order ε·atanh(tau/(F_c + F_s)) (here 0.0114 rad/s for
    # tau = 0.8 (F_c + F_s); ε·tau/(F_c+F_s) = 0.008). The joint reaches it within a few ms (J/slope).
    # Note: with w_s/ε = 5 the smoothed curve peaks at max F = 1.378 N·m, not F_c + F_s = 1.5 (tanh has
    # not reached 1 before the Stribeck term decays), so the breakaway torque is 8 % low; 0.8 (F_c + F_s)
    # stays below both.
    tau = 0.8 * (FC + FS)
    plant = friction_rotor(rotor)
    r = simulate(plant, ConstantTorque(tau), step(0.0), none(), np.zeros(1), np.zeros(1), 0.2, H)
    eps = DEFAULT_FRICTION_SMOOTHING
    creep = brentq(lambda w: plant.drives.friction(np.array([w]))[0] - tau, 0.0, 2 * eps)
    np.testing.assert_allclose(r.v[-100:, 0], creep, rtol=1e-6)
    assert np.max(np.abs(r.v)) < 2 * eps
    assert abs(r.q[-1, 0]) < 2 * eps * 0.2  # under 4 mrad in 0.2 s: it "barely moves"


def test_torque_above_breakaway_accelerates_at_the_kinetic_rate(rotor):
    # Above F_c + F_s the joint breaks away; once v >> w_s the friction is F_c alone and
    # J q̈ = tau - F_c (20 rad/s² here).
    tau = 2.0  # N·m, above F_c + F_s = 1.5
    plant = friction_rotor(rotor)
    r = simulate(plant, ConstantTorque(tau), step(0.0), none(), np.zeros(1), np.zeros(1), 0.4, H)
    v = r.v[:, 0]
    assert v[-1] > 100 * DEFAULT_FRICTION_SMOOTHING
    assert np.all(np.diff(v) > 0)
    a_late = (v[-1] - v[-201]) / (200 * H)
    np.testing.assert_allclose(a_late, (tau - FC) / J, rtol=1e-3)


def test_stribeck_friction_at_rest_exceeds_kinetic_friction(rotor):
    plant = friction_rotor(rotor)
    eps = DEFAULT_FRICTION_SMOOTHING
    low, high = 2 * eps, 20 * WS  # just past the smoothing; far past the Stribeck velocity
    f_low, f_high = plant.drives.friction(np.array([low]))[0], plant.drives.friction(np.array([high]))[0]
    np.testing.assert_allclose(f_low, (FC + FS * math.exp(-(low / WS) ** 2)) * math.tanh(low / eps), rtol=1e-12)
    np.testing.assert_allclose(f_high, FC, rtol=1e-12)
    assert f_low > f_high + 0.3 * FS
    # The torque under which the joint only creeps from rest (previous test) keeps it accelerating
    # at (tau - F_c)/J = 4 rad/s² once it already moves at 1 rad/s: kinetic friction is lower.
    tau = 0.8 * (FC + FS)
    moving = simulate(plant, ConstantTorque(tau), step(0.0), none(), np.zeros(1), np.ones(1), 0.2, H)
    assert np.all(np.diff(moving.v[:, 0]) > 0)
    np.testing.assert_allclose((moving.v[-1, 0] - moving.v[-101, 0]) / (100 * H), (tau - FC) / J, rtol=1e-3)


def test_friction_side_matters_on_a_flexible_joint_only(rotor):
    # Constant drive torque 2 N·m against Coulomb friction 0.5 N·m (no Stribeck). Once sliding
    # (v, w >> ε) both bodies accelerate at a = (tau - F_c)/(B_m + J) = 15 rad/s², and the spring
    # carries what the link needs: J a + F_c = 1.25 N·m with friction on the link, J a = 0.75 N·m with
    # friction on the motor. The damped spring mode (ζ = 0.2, ω = 200 rad/s) has died out by 0.3 s.
    bm, k, fc, tau = 0.05, 1e3, 0.5, 2.0
    a = (tau - fc) / (bm + J)
    expected = {"link": J * a + fc, "motor": J * a}
    runs = {}
    for side in ("link", "motor"):
        plant = Plant(rotor, drives(rotor_inertia=bm, stiffness=k, damping=2.0, coulomb=fc, side=side))
        runs[side] = r = simulate(plant, ConstantTorque(tau), step(0.0), none(), np.zeros(1), np.zeros(1), 0.3, H)
        np.testing.assert_allclose(r.tau_sensor[-1, 0], expected[side], rtol=1e-3, err_msg=side)
        np.testing.assert_allclose(np.diff(r.v[-3:, 0]) / H, a, rtol=1e-3, err_msg=side)
    assert np.max(np.abs(runs["link"].q - runs["motor"].q)) > 0.25 * fc / k
    # On a rigid joint motor and link move together: the side changes nothing at all.
    rigid = [simulate(Plant(rotor, drives(rotor_inertia=bm, coulomb=fc, side=side)), ConstantTorque(tau), step(0.0),
                      none(), np.zeros(1), np.zeros(1), 0.3, H) for side in ("link", "motor")]
    np.testing.assert_array_equal(rigid[0].q, rigid[1].q)
    np.testing.assert_array_equal(rigid[0].v, rigid[1].v)
    np.testing.assert_allclose(rigid[0].v[-1, 0], a * 0.3, rtol=1e-2)


# --------------------------------------------------------------------------- 7. sensors

def test_quantized_measurements_are_multiples_of_the_encoder_step(rotor):
    counts = 4096
    quantum = 2 * math.pi / counts
    rec = Recorder(LADRC(H, [10.0], [1.0 / J]))
    r = simulate(rotor, rec, step(0.5), none(), np.zeros(1), np.zeros(1), 0.5, H,
                 sensor=SensorSpec(encoder_counts=counts))
    y = rec.measurements[:, 0]
    counts_read = y / quantum
    np.testing.assert_allclose(counts_read, np.round(counts_read), rtol=0, atol=1e-9)
    assert np.max(np.abs(y - r.q[:, 0])) <= quantum / 2 * (1 + 1e-9)  # nearest step (mid-tread)
    # Not vacuous: the readings differ from the truth and take many distinct values.
    assert np.max(np.abs(y - r.q[:, 0])) > quantum / 4
    assert np.unique(np.round(counts_read)).size > 100


@pytest.mark.parametrize("d", [1, 3])
def test_delay_shows_the_controller_q_from_d_samples_earlier(rotor, d):
    rec = Recorder(PID(H, [2.0], [0.0], [0.2]))
    r = simulate(rotor, rec, step(0.5), none(), np.zeros(1), np.zeros(1), 0.3, H,
                 sensor=SensorSpec(delay_samples=d))
    y, q = rec.measurements[:, 0], r.q[:, 0]
    np.testing.assert_array_equal(y[:d], q[0])  # at rest at q(0) before t = 0
    np.testing.assert_array_equal(y[d:], q[:-d])
    assert np.all(np.diff(q[1:]) != 0)  # q changes every sample, so a delay off by one would fail


def test_noise_has_the_configured_std_and_zero_mean(rotor):
    # The rotor stays exactly at rest (zero-gain PID, no disturbance), so y - q is the noise alone.
    # With N = 5001 samples the sample std has a relative standard error 1/sqrt(2N) = 1 %: 4 % is 4σ.
    std = 1e-3
    rec = Recorder(PID(H, [0.0]))
    r = simulate(rotor, rec, step(0.0), none(), np.zeros(1), np.zeros(1), 5.0, H,
                 sensor=SensorSpec(noise_std=std, seed=5))
    assert np.all(r.q == 0.0)
    noise = rec.measurements[:, 0] - r.q[:, 0]
    n = noise.size
    assert abs(noise.std() / std - 1.0) < 0.04, f"sample std {noise.std():.4g} for noise_std {std:g}"
    assert abs(noise.mean()) < 5 * std / math.sqrt(n)


DETERMINISM = """
    [robot.joints]
    motor_inertia = 0.05
    stiffness = 2e4
    damping = 5.0
    coulomb_friction = 0.05
    torque_limit = 2.0
    torque_rate_limit = 500.0
    [sensors]
    encoder_counts = 65536
    noise_std = 1e-4
    delay_samples = 1
    seed = {seed}
    [reference]
    kind = "step"
    value = 0.5
    [controllers.LADRC]
    type = "ladrc"
    wc = 10
    [controllers.PID]
    type = "pid"
    kp = 5
    kd = 0.5
"""


def _csv_bytes(path: Path, out: Path) -> dict[str, bytes]:
    out.mkdir()
    results = run_setup(build(load_scenario(path)), on_divergence="raise")
    blobs = {}
    for name, res in results.items():
        res.to_csv(out / f"{name}.csv")
        blobs[name] = (out / f"{name}.csv").read_bytes()
    return blobs


def test_same_seed_gives_byte_identical_csv_and_another_seed_does_not(tmp_path):
    sc = rotor_scenario(tmp_path, DETERMINISM.format(seed=11), "seed11")
    first = _csv_bytes(sc, tmp_path / "a")
    second = _csv_bytes(sc, tmp_path / "b")
    assert set(first) == {"LADRC", "PID"}
    for name in first:
        assert first[name] == second[name], name
    other = _csv_bytes(rotor_scenario(tmp_path, DETERMINISM.format(seed=12), "seed12"), tmp_path / "c")
    for name in first:
        assert other[name] != first[name], name


def test_measure_motor_feeds_theta_to_the_controller(rotor):
    plant = Plant(rotor, drives(rotor_inertia=0.05, stiffness=1e3, damping=1.0))
    rec = Recorder(PID(H, [2.0], [0.0], [0.2]))
    r = simulate(plant, rec, step(0.5), none(), np.zeros(1), np.zeros(1), 0.3, H,
                 sensor=SensorSpec(measure="motor"))
    y = rec.measurements[:, 0]
    np.testing.assert_array_equal(y, r.theta[:, 0])
    assert np.max(np.abs(r.theta - r.q)) > 1e-4  # theta is not q here, so this tells them apart


def test_measure_motor_on_a_rigid_scenario_is_an_error(tmp_path):
    sc = rotor_scenario(tmp_path, """
        [sensors]
        measure = "motor"
        [reference]
        kind = "step"
        value = 0.5
        [controllers.PID]
        type = "pid"
        kp = 5
    """)
    with pytest.raises(ScenarioError, match="sensors.measure"):
        build(load_scenario(sc))


# --------------------------------------------------------------------------- 8. scenario plumbing

PAPER_HEAD = """
    name = "paper-hw"
    duration = 0.02
    sample_time = 0.001
    [robot]
    model = "paper-arm"
"""
PAPER_TAIL = """
    [initial]
    q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]
    [reference]
    kind = "step"
    value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]
    [controllers.LADRC]
    type = "ladrc"
    wc = 10
"""


def paper(tmp_path: Path, middle: str):
    text = textwrap.dedent(PAPER_HEAD) + textwrap.dedent(middle) + textwrap.dedent(PAPER_TAIL)
    return load_scenario_text(text, "paper-hw.toml", tmp_path)


def test_torque_limit_urdf_takes_the_urdf_effort_limits(tmp_path):
    setup = build(paper(tmp_path, """
        [robot.joints]
        torque_limit = "urdf"
    """))
    effort = [300.0, 300.0, 200.0, 100.0, 50.0, 20.0]
    np.testing.assert_array_equal(setup.torque_limit, effort)
    c = setup.make_controller("LADRC")
    np.testing.assert_array_equal(c.limits.torque_limit, effort)
    assert np.all(np.isinf(c.limits.rate_limit))


def test_stiffness_without_motor_inertia_is_an_error_naming_motor_inertia(tmp_path):
    with pytest.raises(ScenarioError, match=r"robot\.joints\.motor_inertia"):
        build(paper(tmp_path, """
            [robot.joints]
            stiffness = 1e4
        """))


def test_csv_of_a_flexible_limited_run_has_the_documented_columns(tmp_path):
    setup = build(paper(tmp_path, """
        [robot.joints]
        gear_ratio = 160
        motor_inertia = 2e-4
        stiffness = 2e4
        damping = 20
        torque_limit = "urdf"
    """))
    res = run_setup(setup, on_divergence="raise")["LADRC"]
    path = tmp_path / "run.csv"
    res.to_csv(path)
    header = path.read_text().splitlines()[0].split(",")
    js = range(1, 7)
    expected = ["t"]
    for label in ("q_ref", "q", "v", "tau", "tau_cmd", "theta", "tau_sensor", "z1", "z2", "z3", "f"):
        expected += [f"{label}_{j}" for j in js]
    assert header == expected
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    col = {name: i for i, name in enumerate(header)}
    for label, arr in (("tau_cmd", res.tau_cmd), ("theta", res.theta), ("tau_sensor", res.tau_sensor)):
        np.testing.assert_array_equal(table[:, [col[f"{label}_{j}"] for j in js]], arr)


def test_payload_adds_m_g_lever_to_the_gravity_torque(tmp_path):
    # Payload m at tool0, 0.1 m beyond joint 6 along the link. With joint 5 at 0 every pitch joint
    # (2, 3, 4, 6: y axes) lies in one vertical plane; the payload's height is
    # z = const + Σ L_s cos φ_s over the segments after each joint, so ∂(m g z)/∂q_i = -m g x_i,
    # x_i the horizontal distance from joint i's axis to the payload. Joint 1 is vertical and
    # joint 5's axis is along the (planar) chain: no payload torque.
    m = 2.0
    base = build(paper(tmp_path, ""))
    loaded = build(paper(tmp_path, f"payload_mass = {m}\n"))
    np.testing.assert_array_equal(loaded.robot.payload_point, [0.0, 0.0, 0.1])
    segments = [0.39, 0.53, 0.53, 0.39, 0.1]  # joint 2→3→4→5→6→tool0, m
    for q in ([0.0, math.pi / 2, 0, 0, 0, 0], [0.3, 0.4, 0.3, 0.2, 0.0, 0.5]):
        q = np.array(q, dtype=float)
        phi = np.cumsum([q[1], q[2], q[3], 0.0, q[5]])  # direction of each segment from the vertical
        x = np.array(segments) * np.sin(phi)
        lever = np.array([0.0, x.sum(), x[1:].sum(), x[2:].sum(), 0.0, x[4]])
        expected = -m * G * lever
        for which in ("robot", "plant"):
            with_p = loaded.robot if which == "robot" else loaded.plant.robot
            without = base.robot if which == "robot" else base.plant.robot
            added = gravity_torque(with_p, q) - gravity_torque(without, q)
            np.testing.assert_allclose(added, expected, rtol=1e-12, atol=1e-12, err_msg=f"{which} at q = {q}")
    # At the horizontal pose the hand numbers are m g · [0, 1.94, 1.55, 1.02, 0, 0.1].
    added = gravity_torque(loaded.robot, [0, math.pi / 2, 0, 0, 0, 0]) - gravity_torque(base.robot,
                                                                                        [0, math.pi / 2, 0, 0, 0, 0])
    np.testing.assert_allclose(added, -m * G * np.array([0, 1.94, 1.55, 1.02, 0, 0.1]), atol=1e-12)


def test_ramped_step_reaches_the_target_at_ramp_time_at_rest_and_settles_against_it(tmp_path):
    T, target = 0.3, 0.5
    setup = build(load_scenario(rotor_scenario(tmp_path, f"""
        [reference]
        kind = "step"
        value = {target}
        ramp_time = {T}
        [controllers.LADRC]
        type = "ladrc"
        wc = 20
        feedforward = true
    """)))
    ref = setup.reference
    for t in (0.0, T, T + 0.1):
        qr, vr, ar = ref.evaluate(t)
        np.testing.assert_array_equal(vr, 0.0)
        np.testing.assert_array_equal(ar, 0.0)
    np.testing.assert_array_equal(ref.evaluate(T)[0], target)
    np.testing.assert_allclose(ref.evaluate(T / 2), ([target / 2], [1.875 * target / T], [0.0]), atol=1e-12)
    # Continuity into the hold: near T, v ~ 30 δ²Δ/T³ and a ~ 60 δΔ/T³ (δ = T - t).
    delta = 1e-4 * T
    qr, vr, ar = ref.evaluate(T - delta)
    assert abs(qr[0] - target) < 1e-10 and abs(vr[0]) < 1e-6 and abs(ar[0]) < 1.01 * 60 * delta * target / T**3
    # The derivatives are those of q_ref (central differences over the ramp).
    ts = np.linspace(0.01, T - 0.01, 50)
    dt = 1e-6
    for t in ts:
        qp, vp, _ = ref.evaluate(t + dt)
        qm, vm, _ = ref.evaluate(t - dt)
        _, v, a = ref.evaluate(t)
        np.testing.assert_allclose((qp - qm) / (2 * dt), v, atol=1e-6)
        np.testing.assert_allclose((vp - vm) / (2 * dt), a, atol=1e-4)

    res = simulate(setup.plant, setup.make_controller("LADRC"), ref, setup.disturbance, setup.q0, setup.v0,
                   1.0, setup.scenario.sample_time, reference_kind="step")
    met = compute_metrics(res)
    q = res.q[:, 0]
    outside = np.abs(q - target) > SETTLING_BAND * target  # judged against the final target
    settle = res.t[np.flatnonzero(outside)[-1] + 1]
    np.testing.assert_allclose(met.settling_time[0], settle)
    # The reference itself enters the 2 % band only at s(τ) = 0.98, τ ≈ 0.865 (t ≈ 0.26 s); measured against the
    # moving q_ref the well-tracked rotor would be "settled" from the start.
    tau98 = brentq(lambda u: u**3 * (10 - 15 * u + 6 * u**2) - (1 - SETTLING_BAND), 0.5, 1.0)
    assert met.settling_time[0] >= 0.9 * tau98 * T
    assert np.max(np.abs(res.q_ref - res.q)) < SETTLING_BAND * target
    np.testing.assert_allclose(met.overshoot_pct[0], 100 * max(0.0, np.max(q - target)) / target)


def test_the_plant_gets_the_scenarios_viscous_friction_not_only_the_robot(tmp_path):
    """``robot.viscous_friction = 0.9 x`` the model's: the simulated plant uses it (checked through the
    accelerations it integrates), and so does the controller designer's rigid-equivalent arm."""
    base = build(load_scenario("paper-tracking"))
    scaled = 0.9 * base.robot.viscous_friction
    assert np.all(scaled > 0)
    text = (Path(__file__).parents[1] / "src/ladrc/scenario/builtin/paper-tracking.toml").read_text()
    line = "viscous_friction = [0.3, 0.4, 0.5, 0.5, 0.4, 0.3]"
    assert line in text
    text = text.replace(line, "viscous_friction = [" + ", ".join(repr(float(x)) for x in scaled) + "]")
    setup = build(load_scenario_text(text, "scaled.toml", tmp_path))
    np.testing.assert_array_equal(setup.robot.viscous_friction, scaled)
    np.testing.assert_array_equal(setup.plant.drives.viscous, scaled)
    q, v, tau = setup.q0, np.linspace(-1.0, 1.0, setup.n), np.zeros(setup.n)
    a, _ = setup.plant.accelerations(q, v, q, v, tau, np.zeros(setup.n))
    from ladrc.robot import forward_dynamics

    np.testing.assert_allclose(a, forward_dynamics(setup.robot.replace(viscous_friction=np.zeros(setup.n)), q, v,
                                                   -scaled * v), rtol=1e-12, atol=1e-12)
    a_base, _ = base.plant.accelerations(q, v, q, v, tau, np.zeros(setup.n))
    assert not np.allclose(a, a_base, rtol=1e-6, atol=0)
