"""The published test arms (tests/data/ur10.urdf, xarm7.urdf) and issue 10's scenarios on them.

The URDFs are checked against numbers of their sources (docs/test-arms.md): masses, joint damping,
effort limits; the scenarios load, build, run on the compiled engine (no fallback) and state the
case: ``0.3 sin(2t)`` on every joint from rest, 10 s at 1 kHz, the viscous friction of the case.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ladrc.compiled.batch import fallback_reasons
from ladrc.robot import load_urdf
from ladrc.scenario import build, load_scenario

DATA = Path(__file__).parent / "data"


def test_ur10_is_the_published_model():
    r = load_urdf(DATA / "ur10.urdf")
    assert r.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
                             "wrist_2_joint", "wrist_3_joint")
    masses = [r.model.inertias[i].mass for i in range(1, 7)]
    np.testing.assert_array_equal(masses, [7.778, 12.93, 3.87, 1.96, 1.96, 0.202])  # ur_description
    np.testing.assert_array_equal(r.effort_limit, [330, 330, 150, 54, 54, 54])
    np.testing.assert_array_equal(r.viscous_friction, np.zeros(6))


def test_xarm7_is_the_published_model():
    r = load_urdf(DATA / "xarm7.urdf")
    assert r.n == 7
    masses = [r.model.inertias[i].mass for i in range(1, 8)]
    np.testing.assert_array_equal(masses, [2.382, 1.869, 1.6383, 1.7269, 1.3203, 1.325, 0.17])  # type7_HT_BR2
    np.testing.assert_array_equal(r.viscous_friction, [10, 10, 5, 5, 5, 2, 2])  # <dynamics damping>
    np.testing.assert_array_equal(r.effort_limit, [50, 50, 30, 30, 30, 20, 20])


@pytest.mark.parametrize("name,viscous", [("ur10", [0.5] * 6), ("xarm7", [10, 10, 5, 5, 5, 2, 2])])
def test_issue10_scenarios_state_the_case(name, viscous):
    setup = build(load_scenario(DATA / "scenarios" / f"{name}_sine.toml"))
    sc = setup.scenario
    assert (sc.duration, sc.sample_time) == (10.0, 0.001)
    np.testing.assert_array_equal(setup.plant.drives.viscous, viscous)
    np.testing.assert_array_equal(setup.q0, 0.0)
    np.testing.assert_array_equal(setup.v0, 0.0)
    t = np.linspace(0.0, 10.0, 11)
    q_ref = np.array([setup.reference.evaluate(tk)[0] for tk in t])
    np.testing.assert_allclose(q_ref, np.repeat(0.3 * np.sin(2 * t)[:, None], setup.n, axis=1), rtol=0, atol=1e-15)
    assert list(sc.controllers) == ["LADRC-FF", "LADRC-ID-FF", "PID", "PID-w10"]
    ladrc = sc.controllers["LADRC-FF"]
    assert (ladrc.wc, ladrc.wo, ladrc.feedforward, ladrc.b0) == (10.0, 50.0, True, "model")
    model = sc.controllers["LADRC-ID-FF"]
    assert (model.wc, model.wo, model.feedforward, model.model, model.model_mass_scale) == (
        10.0, 50.0, True, "inverse-dynamics", 1.0)
    assert fallback_reasons(setup) == {}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur10", "xarm7"])
def test_the_model_aware_law_tracks_the_published_arms(name):
    """Issue 10's target: model = "inverse-dynamics", wc 10, wo 50, feedforward: rms_error <= 5 mrad on every
    joint (measured 2.97-3.06 mrad on the UR10, 2.97-3.08 on the xArm7), within the drives' effort limits.

    With the model exact, the loop is the design's ë + 2 wc ė + wc² e = 0, and the rms over T = 10 s is
    that of the start (from rest while v_ref(0) = 0.6 rad/s): e = -0.6 t exp(-wc t), rms
    0.6 / sqrt(4 wc³ T) = 3.0 mrad on every joint; the decentralized law gives 0.36-0.91 rad on its worst
    joint here."""
    from ladrc.analysis.metrics import compute_metrics
    from ladrc.scenario.run import run_setup

    setup = build(load_scenario(DATA / "scenarios" / f"{name}_sine.toml"))
    notes: list[str] = []
    res = run_setup(setup, controllers=["LADRC-ID-FF"], notify=notes.append)["LADRC-ID-FF"]
    assert not notes and res.diverged is None  # the compiled engine ran it
    rms = compute_metrics(res).rms_error
    assert np.all(rms <= 0.005), f"rms_error {rms}"
    np.testing.assert_allclose(rms, 0.6 / np.sqrt(4 * 10.0**3 * 10.0), rtol=0.05)  # the design's transient
    assert np.all(np.abs(res.tau).max(axis=0) <= setup.robot.effort_limit)  # measured: <= 0.41 of the limit
