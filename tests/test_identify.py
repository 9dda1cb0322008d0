"""``ladrc identify``: on logs simulated by this toolkit with known parameters (a single rotor, joint 1 of the
paper arm excited alone), with and without 16-bit quantization, noise and delay, the estimates recover the
truth; the excitation stays within its limits; the command's outputs and errors."""

from __future__ import annotations

import io
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ladrc.cli.main import main
from ladrc.identify import (excitation_scenario, excited_joints, identify_joint, measured_log, read_log,
                            stable_ratio_interval, write_log)
from ladrc.identify.excite import MAX_ROUNDS
from ladrc.robot.dynamics import mass_matrix
from ladrc.scenario import build, load_scenario, run_setup
from ladrc.simulation import SensorSpec

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data"

ROTOR = textwrap.dedent(f"""
    name = "rotor"
    duration = 1.0
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'rotor.urdf'}"
    viscous_friction = 0.02
    [robot.joints]
    coulomb_friction = 0.05
    [reference]
    kind = "step"
    value = 0.0
    [controllers.LADRC]
    type = "ladrc"
    wc = 20
""")

ARM = textwrap.dedent("""
    name = "arm"
    duration = 1.0
    sample_time = 0.001
    [robot]
    model = "paper-arm"
    viscous_friction = [0.3, 0.4, 0.5, 0.5, 0.4, 0.3]
    [robot.joints]
    gear_ratio = 160
    motor_inertia = 2e-4
    coulomb_friction = [4.5, 4.5, 3.0, 1.5, 0.75, 0.3]
    torque_limit = "urdf"
    [initial]
    q = [0.0, 0.5, 0.8, 0.7, 0.0, 0.0]
    [reference]
    kind = "step"
    value = 0.0
    [controllers.LADRC]
    type = "ladrc"
    wc = [70, 15, 10, 10, 10, 10]
""")

#: 16-bit encoder, 1e-5 rad noise, and a transport delay (samples).
NOISY = {"rotor": SensorSpec(2**16, 1e-5, 2, 3), "arm": SensorSpec(2**16, 1e-5, 1, 5)}


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal (tqdm draws its bar only there)."""

    def isatty(self) -> bool:
        return True


@pytest.fixture(scope="module")
def excited(tmp_path_factory):
    """Per case: the setup, the excitation run of joint 1 and the truth (b = 1/D_11 with the others held,
    viscous, Coulomb)."""
    out = {}
    for name, text, truth in (("rotor", ROTOR, (0.02, 0.05)), ("arm", ARM, (0.3, 4.5))):
        folder = tmp_path_factory.mktemp(name)
        p = folder / f"{name}.toml"
        p.write_text(text)
        setup = build(load_scenario(p))
        path, ex = excitation_scenario(setup, folder / "excite", joints=[1])
        result = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
        assert result.diverged is None
        b = 1.0 / mass_matrix(setup.robot, setup.q0)[0, 0]
        out[name] = (setup, ex, result, (b, *truth), p)
    return out


@pytest.mark.parametrize("case", ["rotor", "arm"])
def test_noiseless_log_recovers_b_and_friction_within_half_a_percent(excited, case):
    setup, _, result, (b, fv, fc), _ = excited[case]
    told = []
    e = identify_joint(measured_log(result, SensorSpec()), 0, setup.robot,
                       friction_smoothing=setup.plant.drives.friction_smoothing,
                       progress=lambda stage, frac: told.append((stage, frac)))
    stages = [stage for stage, _ in told]
    fracs = [frac for _, frac in told]
    assert stages[0] == "model torque" and stages[-1] == "done" and "bootstrap" in stages
    assert [x for x in stages if x.startswith("delay ")] == [f"delay {d}/10" for d in range(11)]
    assert fracs[0] == 0.0 and fracs[-1] == 1.0 and fracs == sorted(fracs)
    assert e.delay_samples == 0
    assert e.b == pytest.approx(b, rel=5e-3)
    assert e.viscous_friction == pytest.approx(fv, rel=5e-3)
    assert e.coulomb_friction == pytest.approx(fc, rel=5e-3)
    assert e.ci95["b"][0] <= e.b <= e.ci95["b"][1]


@pytest.mark.parametrize("case", ["rotor", pytest.param("arm", marks=pytest.mark.slow)])
def test_quantized_noisy_delayed_log_recovers_b_3pc_friction_10pc_and_the_delay(excited, case, tmp_path):
    setup, _, result, (b, fv, fc), _ = excited[case]
    sensor = NOISY[case]
    path = tmp_path / "log.csv"
    write_log(path, measured_log(result, sensor))   # through the CSV, as a user's log would come
    log = read_log(path)
    step = 2 * np.pi / 2**16
    off_grid = log.q - np.round(log.q / step) * step   # the encoder grid plus the noise
    assert np.std(off_grid[:, 0]) == pytest.approx(sensor.noise_std, rel=0.1)
    e = identify_joint(log, 0, setup.robot, friction_smoothing=setup.plant.drives.friction_smoothing)
    assert e.delay_samples == sensor.delay_samples
    assert e.b == pytest.approx(b, rel=0.03)
    assert e.viscous_friction == pytest.approx(fv, rel=0.10)
    assert e.coulomb_friction == pytest.approx(fc, rel=0.10)
    lo, hi = e.ci95["viscous_friction"]
    assert lo < e.viscous_friction < hi


def test_excitation_stays_within_torque_and_position_limits(excited):
    setup, ex, result, _, _ = excited["arm"]
    lo = np.array(setup.robot.urdf_model.lowerPositionLimit)
    hi = np.array(setup.robot.urdf_model.upperPositionLimit)
    assert np.all(result.q >= lo) and np.all(result.q <= hi)
    assert ex.peak_torque[0] <= 0.8 * ex.torque_limit[0]
    assert np.abs(result.q[:, 0] - setup.q0[0]).max() > 0.5       # a long stroke on the excited joint
    assert excited_joints(measured_log(result, SensorSpec())) == [0]  # and only it moves


@pytest.mark.slow
def test_stable_ratio_interval_brackets_one_and_shrinks_with_delay():
    from ladrc import LADRC
    from ladrc.analysis.coupled import ladrc_joint_ss

    css = ladrc_joint_ss(LADRC(1e-3, [20.0], [2.0], wo_ratio=5.0), 0)
    r0 = stable_ratio_interval(css, 2.0, 0.0, 0, 1e-3)
    r3 = stable_ratio_interval(css, 2.0, 0.0, 3, 1e-3)
    assert r0[0] < 1 < r0[1] and r3[0] < 1 < r3[1]
    assert r3[1] < r0[1]


@pytest.mark.slow
def test_identify_command_json_fragment_and_b0_interval_with_progress(excited, tmp_path, capsys, monkeypatch):
    setup, _, result, (b, fv, fc), scen = excited["rotor"]
    log = tmp_path / "rotor_log.csv"
    write_log(log, measured_log(result, NOISY["rotor"]))
    out = tmp_path / "id"
    tty = _Terminal()  # the progress bar shows on a terminal only
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["identify", str(log), "--scenario", str(scen), "--out", str(out), "--json"]) == 0
    text = capsys.readouterr().out
    bar = tty.getvalue()
    for stage in ("identify: reading LOG", "identify: joint 1, model torque", "identify: joint 1, delay 10/10",
                  "identify: joint 1, bootstrap", "identify: LADRC: stable b/b0 interval, joint 1"):
        assert stage in bar, stage
    data = json.loads(text.strip().splitlines()[-1])
    assert list(data) == ["joints"] and list(data["joints"]) == ["1"]
    j1 = data["joints"]["1"]
    assert list(j1) == ["b", "viscous_friction", "coulomb_friction", "delay_samples", "ci95", "outside_method"]
    assert j1["outside_method"] == {}
    assert j1["delay_samples"] == 2 and j1["b"] == pytest.approx(b, rel=0.03)
    assert set(j1["ci95"]) == {"b", "viscous_friction", "coulomb_friction"}
    assert "stable for b/b0 in [" in text and "inside" in text
    frag = tomllib.loads((out / "identified.toml").read_text())
    assert frag["sensors"]["delay_samples"] == 2
    assert frag["controllers"]["LADRC"]["b0"][0] == pytest.approx(j1["b"])
    # The fragment merged into the scenario loads.
    d = tomllib.loads(scen.read_text())
    d["robot"]["viscous_friction"] = frag["robot"]["viscous_friction"]
    d["robot"]["joints"].update(frag["robot"]["joints"])
    d["sensors"] = frag["sensors"]
    d["controllers"]["LADRC"].update(frag["controllers"]["LADRC"])
    import tomli_w

    merged = tmp_path / "merged.toml"
    merged.write_text(tomli_w.dumps(d))
    assert build(load_scenario(merged)).sensor.delay_samples == 2


def test_identify_command_excite_writes_a_runnable_scenario(excited, tmp_path, capsys, monkeypatch):
    *_, scen = excited["rotor"]
    out = tmp_path / "exc"
    tty = _Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    assert main(["identify", "--excite", str(scen), "--out", str(out), "--excite-duration", "2"]) == 0
    assert "peak torque" in capsys.readouterr().out
    assert f"identify --excite: run 1 of at most {MAX_ROUNDS}" in tty.getvalue()
    s = build(load_scenario(out / "excite.toml"))
    assert list(s.scenario.controllers) == ["EXCITE"] and s.scenario.duration == 2.0


@pytest.mark.parametrize("argv,message", [
    (["identify"], "give LOG.csv and --scenario"),
    (["identify", "nope.csv", "--scenario", "paper-tracking"], "LOG: cannot read"),
    (["identify", "/dev/zero", "--scenario", "paper-tracking"], "LOG: '/dev/zero' is a device"),  # not read to the end
    (["identify", ".", "--scenario", "paper-tracking"], "LOG: '.' is a folder"),
    (["identify", "--excite", "paper-tracking", "--joints", "9"], "--joints: expected joint numbers 1..6"),
    (["identify", "--excite", "paper-tracking", "--f1", "400"], "--f1: must be below a quarter"),
])
def test_identify_bad_input_is_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_identify_rejects_a_log_without_the_columns_or_of_another_arm(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x_1\n0,1\n0.001,2\n0.002,3\n")
    assert main(["identify", str(bad), "--scenario", "paper-tracking", "--out", str(tmp_path / "o")]) == 2
    assert "needs columns q_1, tau_1" in capsys.readouterr().err
    one = tmp_path / "one.csv"
    one.write_text("t,q_1,tau_1\n" + "".join(f"{k * 1e-3},0,0\n" for k in range(10)))
    assert main(["identify", str(one), "--scenario", "paper-tracking", "--out", str(tmp_path / "o")]) == 2
    assert "has 1 joints, the scenario's robot 6" in capsys.readouterr().err


@pytest.mark.slow
def test_a_torque_the_model_does_not_give_comes_out_as_the_gravity_offset(tmp_path):
    # The rotor with a constant 0.1 N·m external torque the identification's model knows nothing of:
    # J q̈ + F = tau + tau_d, so the offset is g = -tau_d.
    p = tmp_path / "rotor.toml"
    p.write_text(ROTOR)
    setup = build(load_scenario(p))
    path, _ = excitation_scenario(setup, tmp_path / "excite", joints=[1], duration=10.0)
    text = path.read_text().replace('[disturbance]\nkind = "none"', '[disturbance]\nkind = "constant"\nvalue = [0.1]')
    assert 'kind = "constant"' in text
    path.write_text(text)
    result = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
    e = identify_joint(measured_log(result, NOISY["rotor"]), 0, setup.robot,
                       friction_smoothing=setup.plant.drives.friction_smoothing)
    assert e.gravity_offset == pytest.approx(-0.1, rel=0.02)
    assert e.b == pytest.approx(20.0, rel=0.03)


@pytest.mark.slow
def test_every_joint_of_the_paper_arm_excited_in_turn_16_bit(tmp_path):
    # From the upright pose: from ARM's bent one, joint 2's stroke moves the gravity on the held joint 3
    # to 80 % of its limit within 0.3 rad, too short for the viscous friction at 16 bits.
    p = tmp_path / "arm.toml"
    p.write_text(ARM.replace("q = [0.0, 0.5, 0.8, 0.7, 0.0, 0.0]", "q = 0.0"))
    setup = build(load_scenario(p))
    path, ex = excitation_scenario(setup, tmp_path / "excite")
    assert ex.law == "decentralized"
    assert np.all(ex.peak_torque <= 0.8 * ex.torque_limit) and np.all(ex.peak_velocity <= 0.8 * ex.velocity_limit)
    result = run_setup(build(load_scenario(path)), engine="compiled")["EXCITE"]
    log = measured_log(result, NOISY["arm"])
    D = mass_matrix(setup.robot, setup.q0)
    viscous, coulomb = [0.3, 0.4, 0.5, 0.5, 0.4, 0.3], [4.5, 4.5, 3.0, 1.5, 0.75, 0.3]
    for j in range(6):
        e = identify_joint(log, j, setup.robot, friction_smoothing=setup.plant.drives.friction_smoothing)
        assert e.delay_samples == 1, j
        assert e.b == pytest.approx(1.0 / D[j, j], rel=0.03), j
        assert e.viscous_friction == pytest.approx(viscous[j], rel=0.10), j
        assert e.coulomb_friction == pytest.approx(coulomb[j], rel=0.10), j
        assert e.outside_method == {}, j
