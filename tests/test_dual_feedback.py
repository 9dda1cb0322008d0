"""Dual feedback on flexible joints: the motor encoder blended with the link encoder or the joint
torque sensor through a low-pass (``measure = "motor+link" | "motor+torque"``,
:mod:`ladrc.simulation.sensors`).

Closed forms used: a flexible rotor (``tests/data/rotor.urdf``, ``J = 0.05`` kg·m², no gravity)
held at ``q_ref`` against a constant link disturbance ``tau_d`` rests with ``tau_J = −tau_d``, so the
link sits ``tau_d / k`` away from the motor angle. A controller fed the motor angle leaves exactly
that static error on the link; the blended measurement at rest is ``q`` itself, so the controller's
integral action (the LESO's ``z3``) removes it.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ladrc.analysis import compute_metrics
from ladrc.controllers import LADRC
from ladrc.errors import InputError, ScenarioError
from ladrc.robot import load_urdf
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup
from ladrc.signals import ConstantDisturbance, StepReference
from ladrc.engines import simulate
from ladrc.simulation import Drives, Plant, Sensor, SensorSpec
from ladrc.simulation.integrate import Q, STATE_ROWS, THETA, V, W
from ladrc.simulation.sensors import CHANNELS, initial_deflection, true_channels

DATA = Path(__file__).parent / "data"
H = 1e-3
K, DAMP, BM = 1e3, 1.0, 0.05  # N·m/rad, N·m·s/rad, kg·m²
TAU_D = 2.0  # N·m on the link
Q_REF = 0.3


def _drives(n: int = 1) -> Drives:
    v = lambda x: np.full(n, float(x))  # noqa: E731
    return Drives(v(BM), v(K), v(DAMP), v(0.0), v(0.0), v(0.0), v(0.05))


def _packed(q, theta, v=0.0, w=0.0) -> np.ndarray:
    x = np.zeros((STATE_ROWS, np.size(q)))
    x[Q], x[THETA], x[V], x[W] = q, theta, v, w
    return x


@pytest.fixture(scope="module")
def rotor_plant():
    return Plant(load_urdf(DATA / "rotor.urdf"), _drives())


# ------------------------------------------------------------------ the sensor model on its own

@pytest.mark.parametrize("measure", ["motor+link", "motor+torque"])
def test_at_rest_the_blended_measurement_is_the_link_angle(measure):
    drives = _drives(3).as_array()
    q = np.array([0.4, -1.1, 2.0])
    theta = q + np.array([2e-3, -5e-4, 1e-2])  # a deflected transmission, nothing moving
    x = _packed(q, theta)
    spec = SensorSpec(measure=measure, wf=5.0)
    sensor = Sensor(spec, 3, drives, H)
    ch = np.zeros((CHANNELS, 3))
    true_channels(spec.code, drives, x, ch)
    sensor.reset(ch, np.zeros(3))  # the low-pass starts away from the deflection ...
    first = sensor.read(ch)
    np.testing.assert_allclose(first, theta, atol=0.01 * 1e-2)  # ... so at first y ≈ θ
    for _ in range(10000):  # 10 s = 50 time constants of the low-pass: exp(−50) is below rounding
        y = sensor.read(ch)
    np.testing.assert_allclose(y, q, rtol=0, atol=1e-15)
    # started at the true deflection, it reads q from the first sample
    sensor.reset(ch, initial_deflection(spec, drives, x))
    np.testing.assert_allclose(sensor.read(ch), q, rtol=0, atol=1e-15)


def test_the_low_pass_is_first_order_with_the_mapped_pole():
    drives = _drives(1).as_array()
    spec = SensorSpec(measure="motor+link", wf=20.0)
    sensor = Sensor(spec, 1, drives, H)
    sensor.reset(np.zeros((2, 1)))
    # a unit step of the link encoder with the motor at 0: p(k) = 1 − exp(−wf h)^(k+1)
    y = np.array([sensor.read(np.array([[0.0], [1.0]]))[0] for _ in range(200)])
    expected = 1.0 - np.exp(-20.0 * H) ** np.arange(1, 201)
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-13)


def test_the_torque_channel_is_divided_by_the_stiffness_and_its_own_resolution_applies():
    drives = _drives(1).as_array()
    spec = SensorSpec(measure="motor+torque", wf=1e9, torque_resolution=0.5)  # a = 1: y = m_θ − m_τ / k
    sensor = Sensor(spec, 1, drives, H)
    sensor.reset(np.zeros((2, 1)))
    y = sensor.read(np.array([[0.1], [1.3]]))  # θ = 0.1 rad, tau_J = 1.3 N·m, read as 1.5
    np.testing.assert_allclose(y, [0.1 - 1.5 / K], rtol=0, atol=1e-15)


def _with_sensors(sensors: str) -> str:
    """The built-in paper-experiment with its ``measure`` line (and ``wf``, ``torque_*`` lines) replaced by
    ``sensors``."""
    text = re.sub(r"^(wf|torque_resolution|torque_noise_std) = .*\n", "", builtin_text("paper-experiment"),
                  flags=re.M)
    return re.sub(r"^measure = .*$", lambda _: sensors, text, flags=re.M)


def test_blended_measures_need_wf_and_the_torque_keys_belong_to_the_torque_sensor(tmp_path):
    with pytest.raises(InputError, match="sensors.wf"):
        SensorSpec(measure="motor+link")
    with pytest.raises(InputError, match="sensors.measure"):
        SensorSpec(measure="torque")
    with pytest.raises(InputError, match="sensors.torque_noise_std"):
        SensorSpec(measure="motor+torque", wf=5.0, torque_noise_std=-0.1)
    for sensors, match in (('measure = "motor+link"', "wf"),
                           ('measure = "motor"\nwf = 5.0', "wf"),
                           ('measure = "motor+link"\nwf = 5.0\ntorque_noise_std = 0.1', "torque_noise_std"),
                           ('measure = "motor+torque"\nwf = -1.0', "wf"),
                           ('measure = "torque"', "measure")):
        with pytest.raises(ScenarioError, match=match):
            build(load_scenario_text(_with_sensors(sensors), "bad", tmp_path))


# ------------------------------------------------------------------ closed loop on the rotor

def _hold(plant, measure, engine="compiled"):
    ctrl = LADRC(H, [10.0], [1.0 / (0.05 + BM)], wo_ratio=5)
    spec = SensorSpec(measure=measure, wf=5.0 if "+" in measure else None)
    return simulate(plant, ctrl, StepReference(np.array([Q_REF])), ConstantDisturbance(np.array([TAU_D])),
                    np.array([Q_REF]), np.zeros(1), 6.0, H, sensor=spec, engine=engine)


def test_motor_feedback_leaves_the_deflection_and_blending_removes_it(rotor_plant):
    motor = _hold(rotor_plant, "motor")
    assert motor.q[-1, 0] - Q_REF == pytest.approx(TAU_D / K, rel=1e-6)  # the transmission's deflection
    np.testing.assert_allclose(motor.theta[-1], [Q_REF], atol=1e-9)
    for measure in ("motor+link", "motor+torque"):
        r = _hold(rotor_plant, measure)
        assert abs(r.q[-1, 0] - Q_REF) < 1e-9, measure
        assert r.theta[-1, 0] - Q_REF == pytest.approx(-TAU_D / K, rel=1e-6)  # now the motor carries it


@pytest.mark.parametrize("measure", [pytest.param("motor+link", marks=pytest.mark.slow), "motor+torque"])
def test_both_engines_agree_on_the_rotor(rotor_plant, measure):
    rc = _hold(rotor_plant, measure)
    rp = _hold(rotor_plant, measure, engine="pinocchio")
    for name in ("q", "theta"):
        err = float(np.max(np.abs(getattr(rc, name) - getattr(rp, name))))
        assert err <= 1e-9, f"{name}: {err:.3g}"
    np.testing.assert_allclose(rc.tau, rp.tau, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(rp.tau)))))


# ------------------------------------------------------------------ the paper experiment

def _experiment(sensors: str | None = None, duration: float | None = None):
    text = builtin_text("paper-experiment") if sensors is None else _with_sensors(sensors)
    if duration is not None:
        text = re.sub(r"^duration = .*$", f"duration = {duration}", text, flags=re.M)
    setup = build(load_scenario_text(text, "experiment", Path.cwd()))
    return setup, run_setup(setup)["LADRC"]


def test_the_built_in_experiment_blends_the_link_encoder_and_has_no_static_error():
    setup, r = _experiment()
    assert setup.sensor.measure == "motor+link"
    assert r.diverged is None
    m = compute_metrics(r)
    assert np.all(m.steady_state_error < 1e-4), m.steady_state_error
    assert np.all(np.isfinite(m.settling_time)), m.settling_time


def test_the_experiment_with_the_torque_sensor_has_no_static_error_either():
    _, r = _experiment('measure = "motor+torque"\nwf = 5.0\ntorque_resolution = 0.01\ntorque_noise_std = 0.05')
    m = compute_metrics(r)
    assert np.all(m.steady_state_error < 1e-4), m.steady_state_error


def test_motor_feedback_alone_keeps_the_transmission_deflection():
    _, r = _experiment('measure = "motor"')
    m = compute_metrics(r)
    assert np.max(m.steady_state_error) > 1e-3  # |tau_J|/k of joint 2 under gravity: 2.2e-3 rad


def test_the_link_encoder_alone_at_wc_70_limit_cycles_on_joint_1():
    # the oscillation grows from the start until only the torque limit (300 N·m) bounds joint 1
    # (from t ≈ 3.5 s); the blended loop stays far from it
    _, link = _experiment('measure = "link"', duration=5.0)
    assert link.diverged is None
    tail = link.t > 4.5
    assert np.max(np.abs(link.tau[tail, 0])) == pytest.approx(300.0)
    assert np.ptp(link.tau[tail, 0]) > 500.0  # swinging between the limits
    _, blended = _experiment(duration=5.0)
    assert np.max(np.abs(blended.tau[:, 0])) < 50.0
