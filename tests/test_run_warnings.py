"""``ladrc run`` says when a controller lives at its limits (issue 20, item 6): one line per controller
when more than 5 % of the samples saturate, or a joint exceeds its URDF velocity limit."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np

from ladrc.analysis.limits import saturated_share, speed_ratio
from ladrc.cli.main import main

DATA = Path(__file__).parent / "data"

BASE = textwrap.dedent("""
    name = "limits"
    duration = 0.3
    sample_time = 0.001
    [robot]
    model = "paper-arm"
    [robot.joints]
    gear_ratio = 160
    motor_inertia = 2e-4
    {joints}
    [initial]
    q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]
    [reference]
    kind = "step"
    value = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]
    [controllers.PD]
    type = "pid"
    kp = 1000
    kd = 100
    derivative = "measurement"
""")


def _run(tmp_path: Path, text: str, capsys) -> list[str]:
    p = tmp_path / "s.toml"
    p.write_text(text)
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("ladrc: warning:")]


def test_shares_and_ratios_are_counted_per_joint():
    tau = np.array([[1.0, -2.0], [0.5, 2.0], [-1.0, 0.0], [0.2, 1.0]])
    np.testing.assert_array_equal(saturated_share(tau, np.array([1.0, np.inf])), [0.5, 0.0])
    np.testing.assert_array_equal(saturated_share(tau, None), [0.0, 0.0])
    v = np.array([[0.1, -3.0], [0.4, 1.0]])
    np.testing.assert_allclose(speed_ratio(v, np.array([0.2, np.inf])), [2.0, 0.0])


def test_a_saturating_controller_is_one_line_naming_the_share_and_the_joint(tmp_path, capsys):
    lines = _run(tmp_path, BASE.format(joints="torque_limit = [300, 15, 200, 100, 50, 20]"), capsys)
    assert len(lines) == 1, lines
    # holding the pose, joint 2 carries the 25 kg of links 2-6 tilted by 0.2-0.6 rad against 15 N·m
    m = re.fullmatch(r"ladrc: warning: limits: PD: the torque is at its limit in (\d+) % of the samples on joint 2 "
                     r"\(15 N·m; joints above 5 %: 2\)", lines[0])
    assert m, lines[0]
    import csv

    with open(tmp_path / "out" / "PD.csv") as fh:
        tau2 = np.array([float(row["tau_2"]) for row in csv.DictReader(fh)])
    assert int(m.group(1)) == round(100 * np.mean(np.abs(tau2) >= 15.0 * (1 - 1e-9))) >= 50


def test_within_its_limits_a_run_says_nothing(tmp_path, capsys):
    assert _run(tmp_path, BASE.format(joints="torque_limit = \"urdf\""), capsys) == []


SLIDER = textwrap.dedent("""
    name = "slider"
    duration = 0.5
    sample_time = 0.001
    [robot]
    urdf = "{urdf}"
    [initial]
    q = [0.0, 0.1, 0.0, 0.0, 0.0]
    v = [0.0, 0.6, 0.0, 0.0, 0.0]
    [reference]
    kind = "sine"
    offset = [0.0, 0.1, 0.0, 0.0, 0.0]
    amplitude = [0.0, 0.2, 0.0, 0.0, 0.0]
    omega = 3.0
    [controllers.LADRC-ID]
    type = "ladrc"
    wc = 20
    model = "inverse-dynamics"
    feedforward = true
""")


def test_a_prismatic_joint_over_its_velocity_limit_is_said_in_m_per_s(tmp_path, capsys):
    """The slider's joint 2 is prismatic with a 0.5 m/s limit; the reference asks 0.6 m/s."""
    lines = _run(tmp_path, SLIDER.format(urdf=(DATA / "slider.urdf").as_posix()), capsys)
    assert len(lines) == 1, lines
    assert lines[0].startswith("ladrc: warning: slider: LADRC-ID: joint 2 reaches 0.6")
    assert "× its velocity limit 0.5 m/s (joints over their limit: 2)" in lines[0]


def test_the_summary_says_which_joints_are_in_metres(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text(SLIDER.format(urdf=(DATA / "slider.urdf").as_posix()).replace("duration = 0.5", "duration = 0.05"))
    assert main(["run", str(p), "--out", str(tmp_path / "out"), "--no-plots"]) == 0
    assert "(joints 2, 4 are prismatic: their errors are in m, their forces in N)" in capsys.readouterr().out
