"""The coupled closed-loop linearization (``ladrc analyze``, the ``ladrc run`` warning): the plant against
a finite difference of the simulator's own integrator, the controller realizations against the controller
classes, the assembled loop against a brute-force simulation, and the paper arm's verdicts."""

from __future__ import annotations

import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ladrc import LADRC, PID
from ladrc.analysis.coupled import (analyze_coupled, closed_loop, controller_ss, joint_margins, ladrc_joint_ss,
                                    linearize_plant, pid_joint_ss, start_pose_stability, zoh)
from ladrc.cli.main import main
from ladrc.scenario import build, load_scenario
from ladrc.scenario.load import LoadedScenario, parse_scenario
from ladrc.signals import ConstantDisturbance
from ladrc.simulation.sensors import Sensor, SensorSpec
from ladrc.simulation.simulate import rk4_interval

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BARE = textwrap.dedent("""
    name = "bare"
    duration = 20.0
    sample_time = 0.001
    [robot]
    model = "paper-arm"
    viscous_friction = [0.3, 0.4, 0.5, 0.5, 0.4, 0.3]
    [initial]
    q = [0.6, 0.5, 0.8, 0.7, 0.0, 0.0]
    v = [0.3, 0.5, 0.4, 0.5, 0.0, 0.0]
    [reference]
    kind = "sine"
    offset = [0.0, 0.0, 1.0, 1.0, 1.0, 0.0]
    amplitude = [1.0, 1.0, 0.2, 0.2, 0.3, 0.2]
    omega = 1.5707963267948966
    phase = [0.0, 1.5707963267948966, 0.0, -1.5707963267948966, -1.5707963267948966, 0.0]
    [controllers.LADRC]
    type = "ladrc"
    wc = [70, 15, 10, 10, 10, 10]
    wo_ratio = 5
""")


def _setup_from(text: str):
    return build(LoadedScenario(parse_scenario(tomllib.loads(text), "test"), Path("."), "test"))


def _flexible_no_coulomb():
    """paper-experiment without Coulomb/Stribeck friction (the linear model leaves those out)."""
    from ladrc.scenario import builtin_text

    d = tomllib.loads(builtin_text("paper-experiment"))
    d["robot"]["joints"].pop("coulomb_friction")
    d["robot"]["joints"].pop("stribeck_friction")
    return build(LoadedScenario(parse_scenario(d, "flex"), Path("."), "flex"))


@pytest.fixture(scope="module")
def bare():
    return _setup_from(BARE)


def _plant_step(plant, x, u, h, substeps=100):
    """One sample of the nonlinear plant under held torque ``u``, with the simulator's RK4."""
    n = plant.n
    fi = np.flatnonzero(plant.flexible)
    q, v = x[:n], x[n:2 * n]
    th, w = q.copy(), v.copy()
    th[fi] = x[2 * n:2 * n + fi.size]
    w[fi] = x[2 * n + fi.size:]
    out = rk4_interval(plant, q, v, u, ConstantDisturbance(np.zeros(n)), 0.0, h, substeps, theta=th, w=w)
    if len(out) == 2:
        return np.concatenate(out)
    return np.concatenate([out[0], out[1], out[2][fi], out[3][fi]])


@pytest.mark.parametrize("which", ["bare", "flexible"])
def test_zoh_plant_is_the_finite_difference_of_the_simulators_own_integration(bare, which):
    setup = bare if which == "bare" else _flexible_no_coulomb()
    plant, n, h = setup.plant, setup.n, 1e-3
    q = setup.q0 + 0.1
    lin = linearize_plant(plant, q)
    Ad, Bd = zoh(lin.A, lin.B, h)
    tau0 = np.array(pin.rnea(plant.robot.model, plant.robot.model.createData(), q, np.zeros(n), np.zeros(n)))
    fi = np.flatnonzero(plant.flexible)
    x0 = np.concatenate([q, np.zeros(n), q[fi] + tau0[fi] / plant.drives.stiffness[fi], np.zeros(fi.size)])
    np.testing.assert_allclose(_plant_step(plant, x0, tau0, h), x0, atol=1e-12)  # an equilibrium
    eps = 1e-6
    J = np.column_stack([(_plant_step(plant, x0 + eps * e, tau0, h) - _plant_step(plant, x0 - eps * e, tau0, h))
                         / (2 * eps) for e in np.eye(x0.size)])
    Ju = np.column_stack([(_plant_step(plant, x0, tau0 + 1e-4 * e, h) - _plant_step(plant, x0, tau0 - 1e-4 * e, h))
                          / 2e-4 for e in np.eye(n)])
    assert np.abs(J - Ad).max() <= 1e-7 * np.abs(Ad).max()
    assert np.abs(Ju - Bd).max() <= 1e-5 * np.abs(Bd).max()
    if which == "bare":
        assert np.any(np.abs(Ad[:n, :n] - np.eye(n)) > 1e-9)  # gravity and coupling are in it


def _run_ss(css, y, w0=None):
    A, B, C, D = css
    w = np.zeros(A.shape[0]) if w0 is None else np.array(w0, dtype=float)
    out = []
    for yk in y:
        out.append(C @ w + D * yk)
        w = A @ w + B * yk
    return np.array(out)


def test_controller_realizations_reproduce_the_controller_classes():
    rng = np.random.default_rng(3)
    y = 1e-3 * rng.standard_normal((300, 2))
    h = 1e-3
    for ctrl, fn in ((LADRC(h, [20.0, 50.0], [0.5, 2.0], wo_ratio=[4.0, 6.0], xi=[1.0, 0.8], pd_gains="exact"),
                      ladrc_joint_ss),
                     (PID(h, [200.0, 50.0], [10.0, 3.0], [20.0, 2.0]), pid_joint_ss),
                     (PID(h, [200.0, 50.0], [10.0, 3.0], [20.0, 2.0], derivative="measurement"), pid_joint_ss)):
        ctrl.reset(np.zeros(2), np.zeros(2))
        zero = np.zeros(2)
        got = np.array([ctrl.update(k * h, yk, zero, zero, zero) for k, yk in enumerate(y)])
        for j in range(2):
            # the PID's first derivative uses v0 = 0 (no kick): as if y(-1) = y(0)
            w0 = [0.0, y[0, j]] if isinstance(ctrl, PID) else None
            np.testing.assert_allclose(_run_ss(fn(ctrl, j), y[:, j], w0), got[:, j], rtol=1e-9, atol=1e-12)


def _growth_rate(setup, name: str, seconds: float) -> float:
    """Brute force: the real controller object and the real (delaying) sensor on the linearized plant,
    the deviation's growth rate from a least-squares fit of log |x| over the second half (1/s)."""
    h, n = setup.scenario.sample_time, setup.n
    lin = linearize_plant(setup.plant, setup.q0, measure=setup.sensor.measure)
    Ad, Bd = zoh(lin.A, lin.B, h)
    ctrl = setup.make_controller(name)
    ctrl.reset(np.zeros(n), np.zeros(n))
    sensor = Sensor(SensorSpec(delay_samples=setup.sensor.delay_samples), n)
    sensor.reset(np.zeros(n))
    x = 1e-6 * np.random.default_rng(0).standard_normal(Ad.shape[0])
    zero = np.zeros(n)
    steps = int(round(seconds / h))
    logs = np.empty(steps)
    for k in range(steps):
        u = ctrl.update(k * h, sensor.read(lin.C @ x), zero, zero, zero)
        x = Ad @ x + Bd @ u
        logs[k] = math.log(np.linalg.norm(x[:n]))
    t = np.arange(steps) * h
    half = steps // 2
    return float(np.polyfit(t[half:], logs[half:], 1)[0])


@pytest.mark.parametrize("which", ["bare", "flexible"])
def test_predicted_start_pose_eigenvalues_match_a_brute_force_simulation(bare, which):
    setup = bare if which == "bare" else _flexible_no_coulomb()
    predicted = start_pose_stability(setup, "LADRC").max_real_s
    measured = _growth_rate(setup, "LADRC", 12.0)
    assert measured == pytest.approx(predicted, rel=0.05, abs=0.02)


def test_bare_paper_arm_is_unstable_at_start_and_the_paper_scenario_with_drive_inertia_is_stable(bare):
    a = analyze_coupled(bare, "LADRC", poses=4)
    assert not a.stable_along_reference
    start = a.poses[0]
    assert start.pose == "start" and start.t == 0.0 and start.max_real_s > 0
    assert start.max_real_s == pytest.approx(0.9, abs=0.1)  # the independently found ≈ +0.9 /s
    ok = analyze_coupled(build(load_scenario("paper-tracking")), "LADRC", poses=8)
    assert ok.stable_along_reference and all(p.stable for p in ok.poses)


def test_delay_is_in_the_loop_and_in_the_margins():
    ctrl = LADRC(1e-3, [10.0], [1.0], wo_ratio=5.0)
    css = ladrc_joint_ss(ctrl, 0)
    m0, m1, m3 = (joint_margins(css, 1.0, 1e-3, d, 0.0) for d in (0, 1, 3))
    # a delay of d samples costs d·h·ω_gc of phase at an unchanged crossover
    assert m1.crossover_rad_s == pytest.approx(m0.crossover_rad_s, rel=1e-9)
    for m, d in ((m1, 1), (m3, 3)):
        assert m0.phase_margin_deg - m.phase_margin_deg == pytest.approx(
            math.degrees(d * 1e-3 * m0.crossover_rad_s), rel=1e-6)
    assert m3.gain_margin_db < m1.gain_margin_db < m0.gain_margin_db
    # the loop's eigenvalues move with the delay: a long enough delay destabilizes it
    Ad, Bd = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 1e-3)
    rho = [np.abs(closed_loop(Ad, Bd, np.array([[1.0, 0.0]]), [css], d, 1e-3).eigenvalues()).max()
           for d in (0, 1, 40)]
    assert rho[0] < 1 and rho[1] < 1 and rho[2] > 1


def test_torque_noise_uses_the_encoder_step_and_noise():
    css = pid_joint_ss(PID(1e-3, [100.0], [0.0], [10.0]), 0)
    m = joint_margins(css, 1.0, 1e-3, 0, math.sqrt((2 * math.pi / 4096) ** 2 / 12 + 1e-8))
    assert m.noise_gain_nyquist == pytest.approx(100 + 2 * 10 / 1e-3)
    assert m.torque_noise == pytest.approx(m.noise_gain_nyquist * math.sqrt((2 * math.pi / 4096) ** 2 / 12 + 1e-8))


def test_analyze_json_reports_the_coupled_loop_for_ladrc_and_pid(tmp_path, capsys):
    p = tmp_path / "bare.toml"
    p.write_text(BARE + '[controllers.PID]\ntype = "pid"\nkp = 20\nki = 1\nkd = 8\n')
    assert main(["analyze", str(p), "--json", "--poses", "3", "--out", str(tmp_path / "an")]) == 0
    out = capsys.readouterr().out
    data = json.loads(out.strip().splitlines()[-1])
    assert data["stable_along_reference"] is False
    assert data["coupled"][0]["t"] == 0.0 and data["coupled"][0]["max_real_s"] > 0
    assert len(data["coupled"]) == 4 and len(data["coupled"][0]["q"]) == 6
    assert "start pose q0: coupled loop UNSTABLE" in out and "mostly joint" in out
    assert (tmp_path / "an" / "analysis.json").exists()
    assert main(["analyze", str(p), "--controller", "PID", "--json", "--no-plots", "--poses", "2"]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"coupled", "stable_along_reference", "margins_with_delay"} <= set(data)


def test_run_warns_on_stderr_when_the_start_pose_is_unstable(tmp_path, capsys):
    p = tmp_path / "bare.toml"
    p.write_text(BARE.replace("duration = 20.0", "duration = 0.05"))
    assert main(["run", str(p), "--out", str(tmp_path / "r"), "--no-plots", "--engine", "pinocchio"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "unstable at the start pose" in ln]
    assert len(lines) == 1 and "joint 3" in lines[0] and "running anyway" in lines[0]
    assert (tmp_path / "r").exists()


def test_controller_ss_refuses_unknown_controllers():
    from ladrc.errors import InputError

    with pytest.raises(InputError, match="no linear model"):
        controller_ss(object())


def test_the_nonlinear_simulation_grows_at_the_predicted_rate():
    """paper-experiment without Coulomb/Stribeck friction, holding the upright start pose: the linear
    analysis predicts a slowly growing oscillation (Re(s) ≈ +0.28 /s, mostly joint 3); the real
    simulator, from a 1 mrad nudge of joint 3, shows its envelope growing at that rate."""
    from ladrc.scenario import builtin_text, run_setup

    d = tomllib.loads(builtin_text("paper-experiment"))
    d["robot"]["joints"].pop("coulomb_friction")
    d["robot"]["joints"].pop("stribeck_friction")
    d["reference"] = {"kind": "step", "value": 0.0}
    d["initial"] = {"q": [0.0, 0.0, 1e-3, 0.0, 0.0, 0.0]}
    d["sensors"] = {"measure": "motor", "delay_samples": 1}
    setup = build(LoadedScenario(parse_scenario(d, "nudge"), Path("."), "nudge"))
    p = start_pose_stability(setup, "LADRC")
    assert p.max_real_s > 0 and p.worst_joint == 3
    r = run_setup(setup, engine="compiled")["LADRC"]
    assert r.diverged is None
    env = np.abs(r.q[:20000, 2]).reshape(20, 1000).max(axis=1)  # the oscillation's envelope, per second
    t = np.arange(20) + 0.5
    window = slice(6, 20)  # after the start transient
    rate = np.polyfit(t[window], np.log(env[window]), 1)[0]
    assert rate == pytest.approx(p.max_real_s, rel=0.05)  # measured 0.2785 /s against 0.2789 /s
