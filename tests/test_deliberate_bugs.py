"""Tests a deliberate-bug run showed missing (issue 21): each fails if its one-line bug is put back.

* The divergence check includes the motor speed: a runaway motor on a flexible joint whose link
  barely moves is flagged, by both engines (``first_diverged`` with ``|v|`` only: never flagged).
* The identification's delay search includes its largest value (``range(max_delay)``: a true delay
  equal to ``max_delay`` is missed).
* Friction opposes the motion, with the closed forms of a rotor coasting (viscous: exponential decay;
  Coulomb: a constant deceleration), in both engines.
* What the LESO is fed under torque saturation: the applied, limited torque (``anti_windup = true``,
  docs/controllers.md), and the command itself with ``anti_windup = false``.
* ``b0 = "scheduled"``: the controller equals an independent LESO and law written here with
  ``b0_j = [D(q)⁻¹]_jj`` from Pinocchio's CRBA at each measured ``q`` (the observer's input gains
  ``h²/2·b0`` and ``h·b0`` included).
"""

from __future__ import annotations

import textwrap

import numpy as np
import pinocchio as pin
import pytest

from ladrc.controllers import LADRC
from ladrc.controllers.ladrc import leso_matrices
from ladrc.scenario import build, load_scenario_text, run_setup
from ladrc.simulation.integrate import STATE_ROWS, THETA, V, W, first_diverged

from conftest import DATA

H = 1e-3
ROTOR = textwrap.dedent(f"""
    name = "rotor"
    duration = {{duration}}
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'rotor.urdf'}"
    viscous_friction = {{viscous}}
    [robot.joints]
    {{joints}}
    [initial]
    q = 0.0
    v = {{v0}}
    [reference]
    kind = "step"
    value = {{target}}
    [controllers.C]
    {{controller}}
    [simulation]
    substeps = 4
""")
#: A controller that applies no torque (PID with zero gains).
NO_TORQUE = 'type = "pid"\nkp = 0.0'


def _rotor(tmp_path, *, duration=1.0, viscous=0.0, joints="", v0=0.0, target=0.0, controller=NO_TORQUE):
    text = ROTOR.format(duration=duration, viscous=viscous, joints=joints, v0=v0, target=target,
                        controller=controller)
    return build(load_scenario_text(text, "t", tmp_path))


# --------------------------------------------------------------------------- the motor speed in the divergence check


def test_first_diverged_flags_a_motor_speed_beyond_the_limit():
    x = np.zeros((STATE_ROWS, 3))
    x[V] = [1.0, -2.0, 0.5]
    x[W] = [1.0, -2.0, -150.0]  # joint 3's motor runs away, its link does not
    assert first_diverged(x, True, 100.0)[:2] == (2, 150.0)
    x[W, 2] = -99.0
    assert first_diverged(x, True, 100.0)[0] == -1
    x[THETA, 1] = np.inf  # a non-finite motor angle
    j, _, finite = first_diverged(x, True, 100.0)
    assert (j, finite) == (1, False)


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
def test_a_runaway_motor_on_a_soft_joint_is_flagged(tmp_path, engine):
    """A very soft transmission (1 N·m/rad): the PID's torque spins the motor past max_speed while
    the link, behind the spring, stays slow. Only the motor speed says the run diverged."""
    s = _rotor(tmp_path, duration=0.5, target=1.0, joints="gear_ratio = 1\nmotor_inertia = 1e-3\nstiffness = 1.0",
               controller='type = "pid"\nkp = 200.0')
    r = run_setup(s, engine=engine)["C"]
    assert r.diverged is not None, "the motor ran away unflagged"
    assert "joint 1" in r.diverged and "max_speed 100" in r.diverged
    assert r.diverged_time < 0.5
    assert np.abs(r.v).max() < 10.0  # the link was nowhere near the limit: the motor speed was


# --------------------------------------------------------------------------- the delay search's largest value


@pytest.fixture(scope="module")
def rotor_excited(tmp_path_factory):
    """The rotor's excitation run (4 s of chirp), its setup and its result."""
    from ladrc.identify import excitation_scenario
    from ladrc.scenario import load_scenario

    folder = tmp_path_factory.mktemp("rotor")
    setup = _rotor(folder, viscous=0.02, joints="coulomb_friction = 0.05")
    path, _ = excitation_scenario(setup, folder / "excite", joints=[1], duration=4.0)
    result = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
    assert result.diverged is None
    return setup, result


@pytest.mark.parametrize("delay", [3, 4])
def test_a_true_delay_equal_to_max_delay_is_found(rotor_excited, delay):
    from ladrc.identify import identify_joint, measured_log
    from ladrc.simulation import SensorSpec

    setup, result = rotor_excited
    log = measured_log(result, SensorSpec(2**16, 1e-5, delay, 3))
    eps = setup.plant.drives.friction_smoothing
    at_max = identify_joint(log, 0, setup.robot, max_delay=delay, friction_smoothing=eps)
    assert at_max.delay_samples == delay
    assert at_max.delay_residuals.shape == (delay + 1,) and np.all(np.isfinite(at_max.delay_residuals))
    wider = identify_joint(log, 0, setup.robot, max_delay=delay + 3, friction_smoothing=eps)
    assert wider.delay_samples == delay  # the truth, not the edge of the range


# --------------------------------------------------------------------------- friction opposes the motion


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
@pytest.mark.parametrize("v0", [2.0, -2.0])
def test_viscous_friction_decays_the_speed_exponentially(tmp_path, engine, v0):
    """J v' = -c v on the rotor (J = 0.05 kg·m², no gravity): v = v0 exp(-c t / J)."""
    s = _rotor(tmp_path, viscous=0.1, v0=v0)
    r = run_setup(s, engine=engine)["C"]
    np.testing.assert_allclose(r.v[:, 0], v0 * np.exp(-0.1 * r.t / 0.05), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
@pytest.mark.parametrize("v0", [2.0, -2.0])
def test_coulomb_friction_is_a_constant_deceleration_against_the_motion(tmp_path, engine, v0):
    """J v' = -F_c tanh(v/ε) (ε = 0.01 rad/s): while |v| >> ε the speed falls linearly by F_c/J toward 0
    whatever its sign, and it never crosses 0."""
    s = _rotor(tmp_path, duration=1.5, joints="coulomb_friction = 0.1\nfriction_side = \"link\"", v0=v0)
    r = run_setup(s, engine=engine)["C"]
    v = r.v[:, 0]
    fast = np.abs(v) > 0.1  # tanh(v/ε) = ±1 to 1e-8
    np.testing.assert_allclose(v[fast], v0 - np.sign(v0) * (0.1 / 0.05) * r.t[fast], rtol=1e-6, atol=1e-6)
    assert np.all(np.sign(v) * np.sign(v0) >= 0) and np.abs(v[-1]) < 0.01  # stopped: 2 rad/s at 2 rad/s² takes 1 s
    assert np.all(np.diff(np.abs(v)) <= 1e-12)


# --------------------------------------------------------------------------- the LESO's input under saturation


def _step_observer(c: LADRC, z: np.ndarray, u: float, y: float) -> np.ndarray:
    """The LESO of one joint, written out: predict with the input ``u`` fed at the last sample, correct
    with ``y`` (the contract of ``ladrc_observe``, checked against the ZOH model in test_controllers)."""
    Phi, Gamma = leso_matrices(float(c.b0[0]), c.sample_time)
    pred = Phi @ z + Gamma * u
    return pred + c.L[:, 0] * (y - pred[0])


@pytest.mark.parametrize("anti_windup", [True, False])
def test_the_observer_is_fed_the_applied_torque_under_saturation(anti_windup):
    """A 2 N·m limit on a law that asks for far more: with anti-windup the observer's next prediction
    uses the limited torque (what the plant got), without it the command."""
    limit = 2.0
    c = LADRC(H, np.array([20.0]), 10.0, torque_limit=np.array([limit]), anti_windup=anti_windup)
    c.reset(np.array([0.0]), np.array([0.0]))
    y = [0.0, 0.0, 1e-5, 4e-5]
    z = c.z[:, 0]
    fed = 0.0
    saturated = 0
    for k, yk in enumerate(y):
        tau = c.update(k * H, np.array([yk]), np.array([1.0]))
        z = _step_observer(c, z, fed, yk) if k else z + c.L[:, 0] * (yk - z[0])
        np.testing.assert_allclose(c.z[:, 0], z, rtol=1e-12, atol=1e-12)
        cmd = float(c.tau_cmd[0])
        assert abs(tau[0]) <= limit
        saturated += abs(cmd) > limit
        fed = float(tau[0]) if anti_windup else cmd
        assert float(c.u_prev[0]) == fed
    assert saturated == len(y)  # every sample was cut: the two contracts differ at each one


def test_the_gravity_law_feeds_the_observer_the_applied_torque_less_the_model(paper_arm):
    """``model = "gravity"`` under a torque limit: the observer's input is ``tau_applied − Ĝ(q)``."""
    from ladrc.controllers import model_b0

    q0 = np.array([0.0, 0.8, 0.6, 0.3, 0.0, 0.0])
    limit = np.full(6, 5.0)
    c = LADRC(H, np.full(6, 30.0), model_b0(paper_arm, q0), torque_limit=limit, model="gravity", nominal=paper_arm)
    c.reset(q0, np.zeros(6))
    tau = c.update(0.0, q0, q0 + 0.5)
    assert np.any(np.abs(c.tau_cmd) > limit)  # the limit cut the command
    np.testing.assert_allclose(c.u_prev, tau - c.tau_model, rtol=0, atol=1e-12)


# --------------------------------------------------------------------------- scheduled b0


def _inverse_inertia_diagonal_crba(robot, q: np.ndarray) -> np.ndarray:
    """``[D(q)⁻¹]_jj`` from Pinocchio's CRBA (upper triangle mirrored), inverted by NumPy."""
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    return np.diag(np.linalg.inv(M))


def test_scheduled_b0_equals_an_independent_leso_and_law(paper_arm):
    arm = paper_arm.replace(armature=np.full(6, 0.05))
    n = 6
    q0 = np.array([0.6, 0.5, 0.8, 0.7, 0.0, 0.0])
    q_ref = q0 + 0.2
    c = LADRC(H, np.full(n, 10.0), _inverse_inertia_diagonal_crba(arm, q0), scheduled_b0=True, nominal=arm)
    c.reset(q0, np.zeros(n))
    rng = np.random.default_rng(5)
    ys = [q0 + 0.4 * np.sin(np.arange(n) + 0.1 * k) + 1e-3 * rng.standard_normal(n) for k in range(12)]
    L, kp, kd = c.L, c.kp, c.kd
    z = c.z.copy()  # (3, n)
    u_prev = np.zeros(n)
    b_prev = None
    for k, y in enumerate(ys):
        b = _inverse_inertia_diagonal_crba(arm, y)
        for j in range(n):  # predict with the last sample's gain and input, then correct
            if k:
                g = np.array([0.5 * H * H * b_prev[j], H * b_prev[j], 0.0])
                Phi = np.array([[1.0, H, 0.5 * H * H], [0.0, 1.0, H], [0.0, 0.0, 1.0]])
                z[:, j] = Phi @ z[:, j] + g * u_prev[j]
            z[:, j] = z[:, j] + L[:, j] * (y[j] - z[0, j])
        tau = (kp * (q_ref - z[0]) - kd * z[1] - z[2]) / b
        got = c.update(k * H, y, q_ref)
        np.testing.assert_allclose(c.b0_now, b, rtol=1e-10)
        np.testing.assert_allclose(c.z, z, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got, tau, rtol=1e-9, atol=1e-9)
        u_prev, b_prev = tau, b  # the observer integrates b0·tau (its gains hold b0)
    spread = np.ptp([_inverse_inertia_diagonal_crba(arm, y) for y in ys], axis=0) / b
    assert spread.max() > 0.05  # the gain really changed along the way
