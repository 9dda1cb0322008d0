"""Scenario loading: validation, per-joint checks, resolution, built-ins."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from ladrc.errors import InputError, ScenarioError
from ladrc.scenario import build, builtin_names, builtin_text, load_scenario, load_scenario_text, run_setup
from ladrc.scenario.build import Setup

from conftest import SHORT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _load(text, tmp_path):
    return load_scenario_text(textwrap.dedent(text), "test.toml", tmp_path)


def _error(text, tmp_path) -> str:
    with pytest.raises(InputError) as exc:
        build(_load(text, tmp_path))
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_builtins_are_listed_and_build():
    names = builtin_names()
    assert {"paper-tracking", "paper-disturbance", "paper-experiment"} <= set(names)
    for name in names:
        setup = build(load_scenario(name))
        assert isinstance(setup, Setup) and setup.n == 6


def test_paper_numbers_are_exact():
    tr = load_scenario("paper-tracking").scenario
    assert tr.initial.q == [0.6, 0.5, 0.8, 0.7, 0.0, 0.0]
    assert tr.initial.v == [0.3, 0.5, 0.4, 0.5, 0.0, 0.0]
    assert tr.controllers["LADRC"].wc == [70, 15, 10, 10, 10, 10]
    assert tr.controllers["LADRC"].wo_ratio == 5 and tr.controllers["LADRC"].xi == 1.0
    assert tr.controllers["PID"].kp == [20, 15, 20, 18, 14, 13]
    assert tr.controllers["PID"].ki == [1, 0.7, 1, 0.9, 0.6, 0.4]
    assert tr.controllers["PID"].kd == [8, 6, 10, 6, 5, 6]
    setup = build(load_scenario("paper-tracking"))
    t = 0.7
    w = 0.5 * np.pi
    expected = [np.sin(w * t), np.cos(w * t), 1 + 0.2 * np.sin(w * t), 1 - 0.2 * np.cos(w * t),
                1 - 0.3 * np.cos(w * t), 0.2 * np.sin(w * t)]
    np.testing.assert_allclose(setup.reference.evaluate(t)[0], expected, atol=1e-15)
    dist = build(load_scenario("paper-disturbance"))
    np.testing.assert_allclose(dist.reference.evaluate(3.0)[0], [1.2, 1.8, 0.9, 1, 1.5, 1.2])
    np.testing.assert_allclose(dist.disturbance.evaluate(2.0), 0.2 * np.sin(0.5 * 2.0) * np.ones(6))
    exp = build(load_scenario("paper-experiment"))
    np.testing.assert_allclose(exp.reference.evaluate(10.0)[0], [1.6, 0.9, -1.5, 1, 0.6, -1.2])
    # The smoothed move (our assumption, docs/paper-arm.md) starts at rest at q0 and ends at the targets.
    q, v, a = exp.reference.evaluate(0.0)
    np.testing.assert_array_equal(q, np.zeros(6))
    np.testing.assert_array_equal(v, np.zeros(6))
    q, v, a = exp.reference.evaluate(exp.scenario.reference.ramp_time)
    np.testing.assert_allclose(q, [1.6, 0.9, -1.5, 1, 0.6, -1.2])
    np.testing.assert_array_equal(exp.q0, np.zeros(6))


def test_scalar_applies_to_every_joint(tmp_path):
    setup = build(_load(SHORT, tmp_path))
    ctrl = setup.make_controller("LADRC")
    np.testing.assert_array_equal(ctrl.wc, np.full(6, 10.0))
    np.testing.assert_array_equal(ctrl.wo, np.full(6, 50.0))


def test_model_b0_is_inverse_inertia_diagonal_at_q0(tmp_path):
    from ladrc.robot import mass_matrix

    setup = build(_load(SHORT, tmp_path))
    expected = np.diag(np.linalg.inv(mass_matrix(setup.robot, setup.q0)))
    np.testing.assert_allclose(setup.b0["LADRC"], expected, rtol=1e-12)


@pytest.mark.parametrize("edit, fragment", [
    (("wc = 10", "wc = [1, 2, 3, 4, 5]"), "controllers.LADRC.wc: expected 6 values, got 5"),
    (("wc = 10", "wc = \"fast\""), "controllers.LADRC.wc"),
    (("wc = 10", "wc = 10\nbogus = 1"), "controllers.LADRC.bogus: unknown key"),
    (("kind = \"step\"", "kind = \"ramp\""), "reference.kind: expected one of"),
    (("type = \"pid\"", "type = \"pd\""), "controllers.PID.type: expected one of"),
    (("duration = 0.2", "duration = -1.0"), "duration"),
    (("duration = 0.2", "duration = \"1\""), "duration"),
    (("model = \"paper-arm\"", "model = \"nope\""), "robot.model: unknown built-in model 'nope'"),
    (("model = \"paper-arm\"", "urdf = \"missing.urdf\""), "robot.urdf: cannot read"),
    (("q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]", "q = [0.1]"), "initial.q: expected 6 values, got 1"),
    (("name = \"short\"", "name = \"short\"\nextra = 3"), "extra: unknown key"),
    (("[controllers.PID]", "[controllers.\"P D\"]"), "controllers: name 'P D'"),
    (("wc = 10", "wc = 10\nwo = 50\nwo_ratio = 5"), "give either wo or wo_ratio"),
    (("wc = 10", "wc = 10\nb0 = \"guess\""), "controllers.LADRC.b0"),
])
def test_bad_input_names_field_and_value(tmp_path, edit, fragment):
    old, new = edit
    assert old in SHORT
    msg = _error(SHORT.replace(old, new, 1), tmp_path)
    assert fragment in msg, msg


def test_missing_required_field(tmp_path):
    msg = _error(SHORT.replace('value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]\n', ""), tmp_path)
    assert "reference.value: field required" in msg


def test_invalid_toml(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        _load("name = ", tmp_path)


def test_resolved_scenario_reproduces_the_run(tmp_path):
    import tomli_w

    setup = build(_load(SHORT, tmp_path))
    resolved = setup.resolved()
    assert resolved["controllers"]["LADRC"]["b0"] == setup.b0["LADRC"].tolist()
    assert resolved["initial"]["q"] == setup.q0.tolist()
    text = tomli_w.dumps(resolved)
    again = build(load_scenario_text(text, "resolved.toml", tmp_path))
    a, b = run_setup(setup), run_setup(again)
    for name in a:
        np.testing.assert_array_equal(a[name].q, b[name].q)
        np.testing.assert_array_equal(a[name].tau, b[name].tau)


def test_show_text_is_the_builtin_file():
    for name in builtin_names():
        data = tomllib.loads(builtin_text(name))
        assert data["name"] == name


def test_urdf_relative_to_scenario_file(tmp_path):
    from ladrc.robot import builtin_urdf_text

    (tmp_path / "arms").mkdir()
    (tmp_path / "arms" / "arm.urdf").write_text(builtin_urdf_text("paper-arm"))
    p = tmp_path / "s.toml"
    p.write_text(SHORT.replace('model = "paper-arm"', 'urdf = "arms/arm.urdf"'))
    setup = build(load_scenario(p))
    assert setup.n == 6
    # Default friction comes from the URDF damping (Table 1 for the paper arm).
    np.testing.assert_allclose(setup.robot.viscous_friction, [0.3, 0.4, 0.5, 0.5, 0.4, 0.3])


def test_csv_reference_and_disturbance_files(tmp_path):
    t = np.linspace(0, 1, 21)
    q = np.column_stack([0.1 * np.sin(t + j) for j in range(6)])
    np.savetxt(tmp_path / "ref.csv", np.column_stack([t, q]), delimiter=",",
               header="t," + ",".join(f"q_{j}" for j in range(1, 7)), comments="")
    np.savetxt(tmp_path / "dist.csv", np.column_stack([t, np.ones((21, 6))]), delimiter=",",
               header="t," + ",".join(f"tau_{j}" for j in range(1, 7)), comments="")
    text = SHORT.replace('kind = "step"\nvalue = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]', 'kind = "csv"\nfile = "ref.csv"')
    text += '\n[disturbance]\nkind = "csv"\nfile = "dist.csv"\n'
    setup = build(_load(text, tmp_path))
    np.testing.assert_allclose(setup.reference.evaluate(0.5)[0], 0.1 * np.sin(0.5 + np.arange(6)), atol=1e-5)
    np.testing.assert_allclose(setup.disturbance.evaluate(0.5), np.ones(6))
    bad = text.replace("ref.csv", "dist.csv")
    msg = _error(bad, tmp_path)
    assert "reference.file" in msg and "header" in msg
