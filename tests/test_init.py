"""``ladrc init``: a scenario written for a URDF arm loads, keeps its reference inside the limits and runs
clean; bad input is one line with exit status 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ladrc.cli.main import main
from ladrc.robot.model import load_urdf
from ladrc.scenario import build, load_scenario
from ladrc.studies.init import SPEED_SHARE, TORQUE_SHARE, path_torque, sine_reference, start_pose

DATA = Path(__file__).parent / "data"
ARMS = ["ur5_like", "panda", "iiwa"]


@pytest.mark.parametrize("arm", ARMS)
def test_reference_within_limits(arm):
    """The start pose and the sine stay inside the position limits, under half the velocity limits and
    (RNEA along the path, checked again here at other points) under half the effort limits."""
    robot = load_urdf(DATA / f"{arm}.urdf")
    q0, _ = start_pose(robot)
    ref = sine_reference(robot, q0)
    lo, hi = robot.lower_limit, robot.upper_limit
    assert np.all(q0 - ref.amplitude >= lo) and np.all(q0 + ref.amplitude <= hi)
    assert np.all(ref.amplitude > 0)
    v = robot.velocity_limit
    assert np.all(ref.amplitude * ref.omega <= SPEED_SHARE * v + 1e-12)
    tau = path_torque(robot, q0, ref.amplitude, ref.omega, samples=333)
    assert np.all(tau <= 1.02 * TORQUE_SHARE * robot.effort_limit)


def _init(tmp_path, arm, *extra) -> Path:
    out = tmp_path / f"{arm}.toml"
    assert main(["init", str(DATA / f"{arm}.urdf"), "--out", str(out), *extra]) == 0
    return out


@pytest.mark.slow
@pytest.mark.parametrize("arm", ["iiwa"])  # a published 7-joint arm, about 15 s with the tuning (the Panda's,
def test_init_writes_a_scenario_that_runs_clean(tmp_path, arm):  # 30 s, is measured in docs/test-arms.md)
    out = _init(tmp_path, arm, "--tune-duration", "2")  # (init's default search: docs/test-arms.md)
    text = out.read_text()
    for command in (f"ladrc run {out.name}", f"ladrc certify {out.name}",
                    f"ladrc export-c {out.name} --controller LADRC"):
        assert command in text
    loaded = load_scenario(out)
    sc = loaded.scenario
    assert sc.duration == 10 and sc.sample_time == 0.001
    assert sc.sensors.encoder_counts == 2 ** 16 and sc.sensors.delay_samples == 1
    assert sc.uncertainty.encoder_bits == 16
    setup = build(loaded)
    ref = sc.reference
    amp, off = np.broadcast_to(ref.amplitude, (setup.n,)), np.broadcast_to(ref.offset, (setup.n,))
    arm_robot = load_urdf(DATA / f"{arm}.urdf")
    assert np.all(off - amp >= arm_robot.lower_limit) and np.all(off + amp <= arm_robot.upper_limit)
    assert np.all(amp * ref.omega <= 0.5 * arm_robot.velocity_limit + 1e-9)
    assert set(setup.controller_specs) == {"LADRC", "PID"}
    proc = subprocess.run([sys.executable, "-m", "ladrc", "run", str(out), "--out", str(tmp_path / "run"),
                           "--no-plots"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "warning" in line and
                ("at its limit" in line or "velocity limit" in line)]
    assert warnings == []


def test_init_never_writes_over_the_urdf(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text((DATA / "ur5_like.urdf").read_text())
    assert main(["init", str(urdf), "--out", str(urdf)]) == 2
    assert urdf.read_text() == (DATA / "ur5_like.urdf").read_text()


def test_bad_urdf_path_is_one_line(tmp_path, capsys):
    assert main(["init", str(tmp_path / "missing.urdf"), "--out", str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.urdf" in err[0]
    assert not (tmp_path / "x.toml").exists()


def test_unknown_controlled_joint_is_one_line(tmp_path, capsys):
    rc = main(["init", str(DATA / "ur5_like.urdf"), "--out", str(tmp_path / "x.toml"),
               "--controlled", "shoulder_pan_joint,no_such_joint"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no_such_joint" in err[0] and "robot.controlled" in err[0]
    assert not (tmp_path / "x.toml").exists()


def test_init_controlled_joints(tmp_path):
    """--controlled is written as [robot] controlled and the scenario loads with only those joints (the
    untuned scenario init_scenario starts from: the tuning is the end-to-end test's)."""
    from ladrc.escaping import toml_document
    from ladrc.studies.init import scenario_dict

    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint"]
    urdf = DATA / "ur5_like.urdf"
    robot = load_urdf(urdf, controlled=names)
    q0, _ = start_pose(robot)
    out = tmp_path / "ur5.toml"
    out.write_text(toml_document(scenario_dict(robot, str(urdf), q0, sine_reference(robot, q0), "ur5", names)))
    loaded = load_scenario(out)
    assert list(loaded.scenario.robot.controlled) == names
    assert build(loaded).n == 3


@pytest.mark.parametrize("value", ["0", "-1", "61", "nan", "abc"])
def test_bad_tune_duration_is_one_line(tmp_path, capsys, value):
    assert main(["init", str(DATA / "ur5_like.urdf"), "--out", str(tmp_path / "x.toml"), "--tune-duration", value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tune-duration" in err[0] and repr(value) in err[0]
    assert not (tmp_path / "x.toml").exists()


def test_tune_duration_reaches_the_search(tmp_path, monkeypatch):
    """--tune-duration S is the length of the search runs init_scenario asks ladrc tune for."""
    import ladrc.studies.init as init

    seen = {}

    def fake(urdf, out, controlled=None, *, tune_duration=init.TUNE_DURATION, progress=None):
        seen["tune_duration"] = tune_duration
        return init.InitResult({"name": "x"}, ["header"])

    monkeypatch.setattr(init, "init_scenario", fake)
    assert main(["init", str(DATA / "ur5_like.urdf"), "--out", str(tmp_path / "x.toml"), "--tune-duration", "2"]) == 0
    assert seen == {"tune_duration": 2.0}
    assert main(["init", str(DATA / "ur5_like.urdf"), "--out", str(tmp_path / "y.toml")]) == 0
    assert seen == {"tune_duration": init.TUNE_DURATION}


def test_start_pose_moves_off_a_gravity_load_above_its_share():
    """tests/data/held_out.urdf holds its link out at mid range (gravity 0.41 of the effort limit, as the
    Talos arm's shoulder held 0.75 of its 22.3 N·m): the start pose moves until gravity takes at most
    GRAVITY_SHARE of the limit, inside the middle 60 % of the range, and the reference is made there."""
    from ladrc.studies.init import GRAVITY_SHARE, gravity_share

    robot = load_urdf(DATA / "held_out.urdf")
    mid = np.array([1.5])
    assert gravity_share(robot, mid)[0] == pytest.approx(9.81 * 0.5 * np.sin(1.5) / 12, rel=1e-9)
    q0, notes = start_pose(robot)
    assert gravity_share(robot, q0)[0] <= GRAVITY_SHARE < gravity_share(robot, mid)[0]
    assert 0.6 - 1e-12 <= q0[0] < 1.5
    assert any("gravity ≤" in n for n in notes)
    ref = sine_reference(robot, q0)
    assert np.all(ref.peak_torque_ratio <= TORQUE_SHARE)


def test_init_says_the_loaders_notes_on_stderr_and_in_the_head(tmp_path, monkeypatch, capsys):
    """What the loader decided (joints locked by default) is said in one line on stderr and kept as a
    comment of the written file; the notes come from the robot init_scenario loads."""
    import ladrc.studies.init as init

    robot = load_urdf(DATA / "hand_linkage.urdf")
    assert robot.notes and robot.notes[0].startswith("robot: locked gripper_joint")

    def fake(urdf, out, controlled=None, *, tune_duration=init.TUNE_DURATION, progress=None):
        return init.InitResult({"name": "x"}, ["Scenario for x", *load_urdf(urdf, controlled=controlled).notes])

    monkeypatch.setattr(init, "init_scenario", fake)
    out = tmp_path / "x.toml"
    assert main(["init", str(DATA / "hand_linkage.urdf"), "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ladrc: {robot.notes[0]}"]
    assert f"# {robot.notes[0]}" in out.read_text()


def test_init_scenario_heads_the_file_with_the_loaders_notes(tmp_path, monkeypatch):
    """init_scenario itself (the search and the final run stubbed: the start gains kept) puts the
    robot's notes in the header, before the start pose's."""
    from types import SimpleNamespace

    import importlib

    from ladrc.studies.init import init_scenario

    run = importlib.import_module("ladrc.scenario.run")
    tune_mod = importlib.import_module("ladrc.studies.tune")  # (ladrc.studies.tune is also the function)

    def fake_tune(setup, name, **kw):
        table = setup.scenario.controllers[name].model_dump(exclude_none=True)
        along = ["along the whole reference (ladrc certify's check) the tuned gains are unstable: ...",
                 "pass 1, joint 1 kp: optimum on the edge of its first range"] if name == "PID" else []
        return SimpleNamespace(tuned={"controllers": {name: table}}, duration=kw["duration"], evaluations=0,
                               best_full=SimpleNamespace(feasible=True), notes=along)

    monkeypatch.setattr(tune_mod, "tune", fake_tune)
    monkeypatch.setattr(run, "run_setup", lambda setup, engine=None: {})
    res = init_scenario(DATA / "hand_linkage.urdf", tmp_path / "x.toml", tune_duration=1.0)
    robot = load_urdf(DATA / "hand_linkage.urdf")
    assert res.header[4] == robot.notes[0] and res.header[5].startswith(("joint ", "start pose"))
    assert any(line.startswith("LADRC: tuned by ladrc tune's search on 1 s") for line in res.header)
    # tune's notes on the check along the whole reference reach the head (its other notes do not)
    assert "PID: along the whole reference (ladrc certify's check) the tuned gains are unstable: ..." in res.header
    assert not any("optimum on the edge" in line for line in res.header)


def test_the_tuned_observer_bandwidth_reaches_the_written_table():
    """tune writes the resolved ``wo`` (not ``wo_ratio``): init keeps the tuned observer, as the ratio its
    start table holds, instead of the start's ratio beside the tuned ``wc``."""
    from ladrc.studies.init import _gains

    start = {"type": "ladrc", "wc": [10.0, 10.0], "wo_ratio": 5.0, "model": "inverse-dynamics"}
    tuned = {"type": "ladrc", "wc": [20.0, 40.0], "wo": [60.0, 80.0], "model": "inverse-dynamics", "b0": [1.0, 1.0]}
    out = _gains(tuned, start)
    assert out["wc"] == [20.0, 40.0] and out["wo_ratio"] == [3.0, 2.0] and "wo" not in out and "b0" not in out
    assert _gains({**tuned, "wo_ratio": [4.0, 4.0]}, start)["wo_ratio"] == [4.0, 4.0]
