"""``ladrc identify`` on a real arm: ``--excite`` keeps a published 7-joint arm within its velocity and
torque limits and refuses what it cannot make safe; the estimate keeps friction physical (>= 0) and says
when a log is outside its method (unexcited joint, delay beyond the search, not the rigid model); on the
iiwa and on the Kinova Gen3 (published as is: ``identify --excite`` then ``identify``, the commands) it
recovers ``b = 1/D_jj(q)`` (Pinocchio's CRBA, the other joints held) on every joint."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ladrc.cli.main import main
from ladrc.identify import Log, excitation_scenario, identify_joint, measured_log, write_log
from ladrc.identify.excite import LIMIT_SHARE, chirp_table
from ladrc.robot.dynamics import inverse_inertia_diagonal
from ladrc.scenario import build, load_scenario, run_setup
from ladrc.simulation import SensorSpec

DATA = Path(__file__).parent / "data"

ROTOR = textwrap.dedent(f"""
    name = "rotor"
    duration = 1.0
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'rotor.urdf'}"
    [reference]
    kind = "step"
    value = 0.0
    [controllers.LADRC]
    type = "ladrc"
    wc = 20
""")

FLEXIBLE_ROTOR = ROTOR.replace("[reference]", "[robot.joints]\ngear_ratio = 10\nmotor_inertia = 5e-4\n"
                                "stiffness = 50.0\ndamping = 0.02\n[reference]")

H = 1e-3


def lone_joint_log(J: float, fv: float, fc: float, delay: int = 0, seconds: float = 6.0, n: int = 1) -> Log:
    """A log of joint 1 of ``n`` lone joints (no model) following a chirp exactly: ``tau = J q̈ + F_v q̇ +
    F_c sign(q̇)`` (the torque held over each sample its mean there), the angle logged ``delay`` samples
    late; the other joints held, their torque small noise."""
    t, q = chirp_table(np.zeros(n), [1], np.ones(n), seconds, 0.2, 3.0, H, np.full(n, 100.0), np.full(n, 4.0))
    v = np.gradient(q[:, 0], H)
    tau = np.zeros_like(q)
    f = J * np.gradient(v, H) + fv * v + fc * np.sign(v)
    tau[:, 0] = 0.5 * (f + np.append(f[1:], f[-1]))  # held over [t_k, t_k+1): its mean there
    rng = np.random.default_rng(1)
    tau[:, 1:] = 1e-3 * rng.standard_normal((t.size, n - 1))
    q[:, 1:] += 1e-7 * rng.standard_normal((t.size, n - 1))
    if delay:
        q = np.vstack([np.repeat(q[:1], delay, axis=0), q[:-delay]])
    return Log(t, q, tau, "synthetic")


def test_friction_is_held_at_zero_where_the_unconstrained_fit_is_negative():
    # A log whose "friction" pushes (a viscous term of -0.05 N·m·s/rad): not physical.
    e = identify_joint(lone_joint_log(0.05, -0.05, 0.02), 0, max_delay=0)
    assert e.unconstrained["viscous_friction"] == pytest.approx(-0.05, rel=0.02)
    assert e.viscous_friction == 0.0 and e.coulomb_friction >= 0.0
    assert e.ci95["viscous_friction"][0] >= 0.0   # the bootstrap is bounded too
    assert "friction_at_zero" in e.outside_method and "viscous -0.05" in e.outside_method["friction_at_zero"]
    # A physical log is untouched by the bounds, and says nothing.
    ok = identify_joint(lone_joint_log(0.05, 0.02, 0.01), 0, max_delay=0)
    assert ok.viscous_friction == pytest.approx(ok.unconstrained["viscous_friction"], rel=1e-12)
    assert ok.viscous_friction == pytest.approx(0.02, rel=0.01) and ok.b == pytest.approx(20.0, rel=0.01)
    assert ok.outside_method == {}


def test_an_unexcited_joint_is_said_to_be():
    log = lone_joint_log(0.05, 0.02, 0.01, n=2)
    assert identify_joint(log, 0, max_delay=0).outside_method == {}
    held = identify_joint(log, 1, max_delay=0)
    assert list(held.outside_method) == ["unexcited"]
    assert "joint 2: too little excitation" in held.outside_method["unexcited"]


def test_a_delay_longer_than_searched_is_said_to_be():
    log = lone_joint_log(0.05, 0.02, 0.01, delay=5)
    assert identify_joint(log, 0, max_delay=8).delay_samples == 5
    short = identify_joint(log, 0, max_delay=2)
    assert short.delay_samples == 2
    assert "delay_beyond_search" in short.outside_method
    assert "--max-delay 4" in short.outside_method["delay_beyond_search"]


@pytest.mark.slow
def test_a_b_far_off_the_model_is_said_to_be_and_the_command_prints_each_line_and_json(tmp_path, capsys):
    scen = tmp_path / "rotor.toml"
    scen.write_text(ROTOR)
    setup = build(load_scenario(scen))
    b_rotor = 1.0 / pin.crba(setup.robot.model, setup.robot.model.createData(), setup.q0)[0, 0]
    # twice the rotor's inertia, a 5-sample delay searched up to 2, and pushing friction
    log = lone_joint_log(2.0 / b_rotor, -0.01, 0.01, delay=5)
    e = identify_joint(log, 0, setup.robot, max_delay=2)
    assert e.b_model == pytest.approx(b_rotor, rel=1e-9)
    assert set(e.outside_method) == {"delay_beyond_search", "rigid_model", "friction_at_zero"}
    path = tmp_path / "log.csv"
    write_log(path, log)
    assert main(["identify", str(path), "--scenario", str(scen), "--out", str(tmp_path / "id"), "--max-delay", "2",
                 "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    said = [x for x in lines if x.startswith("  outside the method: ")]
    assert len(said) == 3 and any("the rigid model does not fit (b is 0.5" in x for x in said)
    j1 = json.loads(lines[-1])["joints"]["1"]
    assert set(j1["outside_method"]) == {"delay_beyond_search", "rigid_model", "friction_at_zero"}
    assert j1["viscous_friction"] == 0.0


@pytest.mark.slow
def test_a_flexible_arm_excited_through_its_rigid_model_is_outside_the_method(tmp_path):
    # The scenario models the rotor rigid (drive inertia as armature); the "hardware" that runs the
    # excitation has a soft transmission (50 N·m/rad, resonance about 7 Hz, inside the 0.1-8 Hz chirp)
    # and a motor encoder: the identification must not pass its b off as the rigid gain.
    import tomli_w
    import tomllib

    scen = tmp_path / "rigid.toml"
    scen.write_text(ROTOR.replace("[reference]", "[robot.joints]\ngear_ratio = 10\nmotor_inertia = 5e-4\n[reference]"))
    setup = build(load_scenario(scen))
    path, ex = excitation_scenario(setup, tmp_path / "excite", duration=8.0)
    hardware = tomllib.loads(path.read_text())
    hardware["robot"]["joints"].update(stiffness=[50.0], damping=[0.3])
    hardware["sensors"]["measure"] = "motor"
    hw = tmp_path / "hardware.toml"
    hw.write_text(tomli_w.dumps(hardware))
    r = run_setup(build(load_scenario(hw)), engine="compiled")["EXCITE"]
    assert r.diverged is None
    e = identify_joint(measured_log(r, SensorSpec(measure="motor")), 0, setup.robot)
    assert list(e.outside_method) == ["rigid_model"], e.outside_method
    assert "the rigid model does not fit (b is 0.7" in e.outside_method["rigid_model"]
    # The same excitation on the rigid rotor is inside the method.
    rigid = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
    e = identify_joint(measured_log(rigid, SensorSpec()), 0, setup.robot)
    assert e.outside_method == {} and e.b == pytest.approx(e.b_model, rel=1e-3)


def test_excite_refuses_a_start_pose_whose_gravity_leaves_no_room(tmp_path, capsys):
    arm = (DATA / "scenarios" / "iiwa_sine.toml").read_text().replace('urdf = "../iiwa.urdf"',
                                                                        f'urdf = "{DATA / "iiwa.urdf"}"')
    arm = arm.replace("[initial]", "[robot.joints]\ntorque_limit = [300, 20, 300, 300, 300, 300, 300]\n[initial]")
    scen = tmp_path / "weak.toml"
    scen.write_text(arm)
    assert main(["identify", "--excite", str(scen), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "joint 2" in err and "initial.q" in err


def test_excite_refuses_a_bandwidth_whose_coupled_loop_is_unstable(tmp_path, capsys):
    # The rotor behind a soft transmission (resonance about 7 Hz), its link angle measured: LADRC at
    # wc = 2π·4 rad/s is unstable on it with every law, the scenario's wc = 20 too (the coupled analysis
    # says so before any run).
    scen = tmp_path / "flex.toml"
    scen.write_text(FLEXIBLE_ROTOR)
    assert main(["identify", "--excite", str(scen), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "coupled loop of EXCITE is unstable with every law tried (decentralized, " \
        "inverse-dynamics, the scenario's LADRC; the last at t = " in err
    assert "change --f1" in err
    assert not (tmp_path / "o" / "excite.toml").exists() and not (tmp_path / "o" / "excite_reference.csv").exists()


def _within_limits(setup, ex, r):
    """The run's peaks, measured here from the engine's log, against 80 % of the URDF's limits."""
    vlim = np.array(setup.robot.velocity_limit)
    tlim = np.array(setup.robot.effort_limit) if setup.torque_limit is None else np.array(setup.torque_limit)
    assert np.all(np.abs(r.v).max(axis=0) <= LIMIT_SHARE * vlim)
    assert np.all(np.abs(r.tau).max(axis=0) <= LIMIT_SHARE * tlim)
    np.testing.assert_allclose(ex.peak_velocity, np.abs(r.v).max(axis=0), rtol=1e-12)
    assert ex.max_real_s < 0 and ex.poses == 1 + 20 * len(ex.joints)


@pytest.mark.slow
def test_panda_excitation_stays_within_its_velocity_and_torque_limits(tmp_path):
    setup = build(load_scenario(DATA / "scenarios" / "panda_sine.toml"))
    path, ex = excitation_scenario(setup, tmp_path / "excite", duration=3.0, f0=0.3)
    r = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
    _within_limits(setup, ex, r)
    assert np.all(ex.amplitude > 0.3)   # still a long stroke on every joint


#: The Kinova Gen3 (tests/data/gen3.urdf, ros2_kortex's GEN3_URDF_V12_vision.urdf) at ``ladrc init``'s pose:
#: a 16-bit encoder with one sample of delay, the URDF's torque limits, init's inverse-dynamics LADRC.
GEN3 = textwrap.dedent(f"""
    name = "gen3"
    duration = 1.0
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'gen3.urdf'}"
    [robot.joints]
    torque_limit = "urdf"
    [sensors]
    measure = "link"
    encoder_counts = 65536
    delay_samples = 1
    [initial]
    q = [1.705812, -0.919188, 0.205812, 1.580812, -0.919188, 1.330812, -0.169188]
    [reference]
    kind = "step"
    value = [1.705812, -0.919188, 0.205812, 1.580812, -0.919188, 1.330812, -0.169188]
    [controllers.LADRC]
    type = "ladrc"
    model = "inverse-dynamics"
    feedforward = true
    wc = 20.0
""")


@pytest.mark.slow
def test_gen3_excitation_within_limits_and_identify_recovers_one_over_the_crba_diagonal_on_every_joint(tmp_path,
                                                                                                        capsys):
    """Issue 20's done-when on a published 7-joint arm as published: ``ladrc identify --excite`` keeps every
    joint within 80 % of the URDF's velocity and torque limits, and ``ladrc identify`` on the run's measured
    log (16-bit encoder, noise, one sample of delay) gives ``b`` within 3 % of ``1/D_jj`` (Pinocchio's CRBA
    along the joint's own excitation, the other joints held; the value docs/identify.md defines) on every
    joint, the delay, nothing outside the method; ``[D⁻¹]_jj`` (the others free) is another number here."""
    scen = tmp_path / "gen3.toml"
    scen.write_text(GEN3)
    seconds = 1.5
    assert main(["identify", "--excite", str(scen), "--out", str(tmp_path / "ex"), "--excite-duration", str(seconds),
                 "--f0", "0.3"]) == 0
    said = capsys.readouterr().out
    assert "every joint within 80 % of its velocity and torque limits" in said
    setup = build(load_scenario(scen))
    r = run_setup(build(load_scenario(tmp_path / "ex" / "excite.toml")), engine="compiled")["EXCITE"]
    vlim, tlim = np.array(setup.robot.velocity_limit), np.array(setup.robot.effort_limit)
    assert np.all(np.abs(r.v).max(axis=0) <= LIMIT_SHARE * vlim)
    assert np.all(np.abs(r.tau).max(axis=0) <= LIMIT_SHARE * tlim)
    assert np.all(np.abs(r.v).max(axis=0) >= 0.5 * vlim)  # still a long, fast stroke on every joint
    log = tmp_path / "log.csv"
    write_log(log, measured_log(r, SensorSpec(2**16, 1e-5, 1, 5)))  # the "hardware"
    assert main(["identify", str(log), "--scenario", str(scen), "--out", str(tmp_path / "id"), "--json"]) == 0
    got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["joints"]
    model, data = setup.robot.model, setup.robot.model.createData()
    minv = inverse_inertia_diagonal(setup.robot, setup.q0)
    far_from_minv = 0
    for j in range(7):
        e = got[str(j + 1)]
        inside = (r.t >= j * seconds) & (r.t <= (j + 1) * seconds)
        crba = np.array([1.0 / pin.crba(model, data, q)[j, j] for q in r.q[inside][::50]])  # along the path
        assert np.ptp(crba) < 0.01 * crba.mean(), j  # D_jj hardly moves: the other joints are held
        assert e["b"] == pytest.approx(crba.mean(), rel=0.03), j
        assert e["delay_samples"] == 1, j
        assert e["outside_method"] == {}, (j, e["outside_method"])
        far_from_minv += abs(e["b"] / minv[j] - 1.0) > 0.03
    assert far_from_minv >= 3


def test_an_inverse_dynamics_ladrc_sees_b_through_its_model_and_keeps_its_b0(tmp_path, capsys):
    """``model = "inverse-dynamics"`` multiplies the law's output by ``D̂(q)``: its loop sees the joint's
    ``b`` as ``b·D̂_jj`` against its unit ``b0``, so an exact model puts the ratio at 1 (it was reported
    as ``b/b0 = 1/D_jj``, 78-1483 on the Kinova Gen3's wrist, "OUTSIDE"), and the fragment does not
    write the identified ``b`` over the unit ``b0`` (that would be its inertia's inverse times too fast)."""
    scen = tmp_path / "rotor.toml"
    scen.write_text(ROTOR.replace('wc = 20', 'wc = 20\nmodel = "inverse-dynamics"\n'
                                  '[controllers.LADRC-DEC]\ntype = "ladrc"\nwc = 20\nb0 = 5.0'))
    setup = build(load_scenario(scen))
    J = pin.crba(setup.robot.model, setup.robot.model.createData(), setup.q0)[0, 0]
    path = tmp_path / "log.csv"
    write_log(path, lone_joint_log(1.25 * J, 0.0, 0.0))  # the "hardware": 25 % more inertia than the model
    assert main(["identify", str(path), "--scenario", str(scen), "--out", str(tmp_path / "id"), "--json"]) == 0
    out = capsys.readouterr().out
    b = json.loads(out.strip().splitlines()[-1])["joints"]["1"]["b"]
    assert b == pytest.approx(1.0 / (1.25 * J), rel=1e-3)
    line = next(x for x in out.splitlines() if x.startswith("  LADRC (LADRC), joint 1"))
    assert f"D̂_jj(q0) = {J:.5g} kg·m²" in line and "b0 = 1," in line
    assert f"the estimate b/b0 = {b * J:.4g} is inside" in line  # 0.8: b·D̂_jj, not b
    dec = next(x for x in out.splitlines() if x.startswith("  LADRC-DEC (LADRC), joint 1"))
    assert "D̂_jj" not in dec and f"the estimate b/b0 = {b / 5.0:.4g}" in dec
    fragment = (tmp_path / "id" / "identified.toml").read_text()
    assert 'LADRC: model = "inverse-dynamics": its b0 is 1' in fragment
    assert "[controllers.LADRC-DEC]" in fragment and "[controllers.LADRC]\n" not in fragment
