"""The linear analysis of the sampled LADRC loop (``ladrc analyze``): closed forms, a brute-force
eigenvalue scan, python-control, the controller itself and a simulation all agree with it."""

from __future__ import annotations

import json
import math
import textwrap
import warnings

import numpy as np
import pytest

from ladrc import LADRC
from ladrc.analysis.linear import (analyze_joint, analyze_setup, closed_loop_matrix, controller_response,
                                   frequency_grid, joint_loop_model, loop_frequency_response, loop_transfer,
                                   phase_margin, spectral_radius, stable_b_ratio_range)
from ladrc.cli.embedded import main
from ladrc.errors import InputError
from ladrc.scenario import build, load_scenario

# (wc, wo, xi, b0, h): the paper's joint 1 and joints 3-6 at 1 kHz, and an off-design case.
CASES = [(10.0, 50.0, 1.0, 0.12, 1e-3), (70.0, 350.0, 1.0, 0.038, 1e-3), (15.0, 120.0, 0.7, 2.0, 2e-3)]


def _charpoly_roots_equal(p_a: np.ndarray, p_b: np.ndarray, atol: float) -> None:
    np.testing.assert_allclose(np.real_if_close(p_a), np.real_if_close(p_b), rtol=0, atol=atol)


@pytest.mark.parametrize("wc,wo,xi,b0,h", CASES)
def test_poles_with_exact_b0_are_the_observer_triple_and_the_sampled_control_pair(wc, wo, xi, b0, h):
    m = joint_loop_model(wc, wo, xi, b0, h)
    beta = math.exp(-wo * h)
    # Observer: (z - beta)^3 exactly (coefficients); eigenvalues to the accuracy of a triple root.
    _charpoly_roots_equal(np.poly(m.observer_matrix), np.poly([beta] * 3), 1e-12)
    a = analyze_joint(wc, wo, xi, b0, h)
    np.testing.assert_allclose(a.observer_poles, beta, rtol=1e-4)
    # Closed loop at b = b0: exactly the union of the observer triple and the control pair.
    expected = np.polymul(np.poly([beta] * 3), np.poly(m.control_matrix))
    _charpoly_roots_equal(np.poly(closed_loop_matrix(m, 1.0)), expected, 1e-11)
    assert a.closed_loop_poles.size == 5
    union = np.concatenate([np.full(3, beta), a.control_poles])
    for z in a.closed_loop_poles:
        assert np.min(np.abs(union - z)) < 1e-4
    # The control pair in closed form: the ZOH plant under the continuous PD gains.
    x = wc * h
    pair = a.control_poles
    assert np.sum(pair).real == pytest.approx(2 - 2 * xi * x - x * x / 2, abs=1e-14)
    assert np.prod(pair).real == pytest.approx(1 - 2 * xi * x + x * x / 2, abs=1e-14)
    # ... which is (s + wc)^2 (for xi = 1) mapped by z = exp(s h) to first order in wc h: the
    # mean of the mapped poles is within wc h of -wc, the double root splits by ~sqrt(wc h).
    if xi == 1.0:
        s = np.log(pair.astype(complex)) / h
        assert abs(s.mean().real / -wc - 1) < x
        np.testing.assert_allclose(s.real, -wc, rtol=1.0 * math.sqrt(x))
        fine = joint_loop_model(wc, wo, xi, b0, h / 1000)  # and it converges as h -> 0
        s_fine = np.log(np.linalg.eigvals(fine.control_matrix).astype(complex)) / (h / 1000)
        np.testing.assert_allclose(s_fine.real, -wc, rtol=0.05)


@pytest.mark.parametrize("wc,wo,xi,b0,h", CASES)
def test_b_ratio_range_agrees_with_a_brute_force_eigenvalue_scan(wc, wo, xi, b0, h):
    m = joint_loop_model(wc, wo, xi, b0, h)
    low, high = stable_b_ratio_range(m)
    ratios = np.logspace(-3, 3, 3001)
    stable = np.array([np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(m, r)))) < 1 for r in ratios])
    i1 = int(np.searchsorted(ratios, 1.0))
    assert stable[i1]
    lo_i = i1
    while lo_i > 0 and stable[lo_i - 1]:
        lo_i -= 1
    hi_i = i1
    while hi_i < ratios.size - 1 and stable[hi_i + 1]:
        hi_i += 1
    assert low == pytest.approx(ratios[lo_i], rel=0.01)
    assert high == pytest.approx(ratios[hi_i], rel=0.01)
    assert spectral_radius(m, low * 0.999) > 1 > spectral_radius(m, low * 1.001)
    assert spectral_radius(m, high * 0.999) < 1 < spectral_radius(m, high * 1.001)


def test_b_ratio_range_of_the_documented_case():
    """docs/PAPER.md: 'about 0.17-5 for wc = 10, wo = 50 at 1 kHz'."""
    low, high = stable_b_ratio_range(joint_loop_model(10, 50, 1, 1.0, 1e-3))
    assert low == pytest.approx(0.1708, abs=5e-4) and high == pytest.approx(5.098, abs=5e-3)


@pytest.mark.parametrize("wc,wo,xi,b0,h", CASES)
def test_margins_agree_with_python_control(wc, wo, xi, b0, h):
    """python-control as the independent reference: its frequency response of the same loop, and
    its stability_margins on that response (the FRD method: its polynomial method is
    ill-conditioned for poles clustered at z = 1 and falls back to it anyway)."""
    control = pytest.importorskip("control")
    m = joint_loop_model(wc, wo, xi, b0, h)
    a = analyze_joint(wc, wo, xi, b0, h)
    sys = loop_transfer(m)
    omega = frequency_grid(m, 800)
    ref = np.asarray(control.frequency_response(sys, omega[::40]).complex).ravel()
    np.testing.assert_allclose(loop_frequency_response(m, omega[::40]), ref, rtol=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gms, pms, _, _, wgcs, _ = control.stability_margins(control.frd(sys, omega), returnall=True)
    # b/b0 scales the loop broken at the plant input: its bounds are that loop's gain margins.
    low, high = a.b_ratio_range
    assert np.min(np.abs(gms / high - 1)) < 1e-3 and np.min(np.abs(gms / low - 1)) < 1e-3
    assert a.gain_margin_db == pytest.approx(20 * math.log10(high if high * low <= 1 else low))
    i = int(np.argmin(np.abs(pms)))
    assert a.phase_margin_deg == pytest.approx(pms[i], abs=1e-3)
    assert a.crossover_rad_s == pytest.approx(wgcs[i], rel=1e-5)
    assert (a.phase_margin_deg, a.crossover_rad_s) == phase_margin(m)


@pytest.mark.parametrize("wc,wo,xi,b0,h", CASES)
def test_noise_gain_is_the_controller_gain_at_z_minus_one(wc, wo, xi, b0, h):
    control = pytest.importorskip("control")

    m = joint_loop_model(wc, wo, xi, b0, h)
    K = control.ss(m.A_c, m.B_c, m.C_c, m.D_c, dt=h)
    a = analyze_joint(wc, wo, xi, b0, h)
    assert a.noise_gain_nyquist == pytest.approx(abs(complex(K(-1))), rel=1e-12)
    # the LADRC itself, fed y = (-1)^k, settles to |tau| = |C(-1)| (its other modes decay)
    c = LADRC(h, [wc], [b0], wo=[wo], xi=[xi])
    c.reset([0.0], [0.0])
    tau = [c.update(0, np.array([(-1.0) ** k]), np.zeros(1))[0] for k in range(4000)]
    swing = 0.5 * abs(tau[-1] - tau[-2])
    assert swing == pytest.approx(a.noise_gain_nyquist, rel=1e-6)
    assert analyze_joint(wc, wo, xi, 2 * b0, h).noise_gain_nyquist == pytest.approx(a.noise_gain_nyquist / 2)


def test_the_linear_model_is_the_controller():
    """The model's controller (A_c, B_c, C_c, D_c) reproduces LADRC.update sample for sample."""
    rng = np.random.default_rng(4)
    for wc, wo, xi, b0, h in CASES:
        m = joint_loop_model(wc, wo, xi, b0, h)
        for feedforward in (False, True):
            c = LADRC(h, [wc], [b0], wo=[wo], xi=[xi], feedforward=feedforward)
            c.reset([0.0], [0.0])
            w = np.zeros(3)
            for y in rng.normal(size=200):
                tau = c.update(0.0, np.array([y]), np.zeros(1), np.zeros(1), np.zeros(1))[0]
                u = (m.C_c @ w + m.D_c[0] * y)[0]
                w = m.A_c @ w + m.B_c[:, 0] * y
                assert u == pytest.approx(tau, rel=1e-12, abs=1e-12 * abs(m.D_c[0, 0]))


def test_a_simulation_confirms_the_stability_bounds():
    """The real controller on the exact ZOH double integrator: stable just inside each bound,
    unstable just outside."""
    wc, wo, xi, b0, h = CASES[1]
    m = joint_loop_model(wc, wo, xi, b0, h)
    low, high = stable_b_ratio_range(m)
    for ratio, grows in ((0.95 * high, False), (1.05 * high, True), (1.05 * low, False), (0.95 * low, True)):
        c = LADRC(h, [wc], [b0], wo=[wo], xi=[xi])
        c.reset([0.0], [0.0])
        q, v, b = 0.01, 0.0, ratio * b0
        peak = []
        for _ in range(6000):
            u = c.update(0.0, np.array([q]), np.zeros(1))[0]
            q, v = q + h * v + 0.5 * h * h * b * u, v + h * b * u
            peak.append(abs(q))
        early, late = max(peak[1000:3000]), max(peak[-2000:])
        assert (late > early) == grows, (ratio, early, late)


def test_analyze_setup_on_paper_tracking():
    setup = build(load_scenario("paper-tracking"))
    a = analyze_setup(setup)
    assert a.controller == "LADRC" and len(a.joints) == 6
    wc = [70, 15, 10, 10, 10, 10]
    for j, joint in enumerate(a.joints):
        assert joint.wc == wc[j] and joint.wo == 5 * wc[j]
        assert joint.b0 == setup.b0["LADRC"][j]
        np.testing.assert_allclose(joint.observer_poles, math.exp(-5 * wc[j] * 1e-3), rtol=1e-4)
    low, high = a.joints[2].b_ratio_range
    assert low == pytest.approx(0.1708, abs=5e-4) and high == pytest.approx(5.098, abs=5e-3)
    assert a.arm_b_ratio.shape == (6, 2) and np.all(a.arm_b_ratio[:, 0] <= 1 + 1e-12)
    assert np.all(a.arm_b_ratio[:, 1] >= 1 - 1e-12)
    table = a.table()
    assert table.count("\n") >= 7 and "observer poles" in table and "|C(-1)|" in table


@pytest.mark.slow
def test_cli_analyze_prints_the_table_writes_plots_and_ends_with_json(tmp_path, capsys):
    out = tmp_path / "analysis"
    assert main(["analyze", "paper-tracking", "--json", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "observer poles" in "\n".join(lines[:3])
    data = json.loads(lines[-1])
    assert list(data) == ["joints", "coupled", "stable_along_reference", "margins_with_delay"]
    assert len(data["joints"]) == 6 and data["stable_along_reference"] is True
    keys = ["observer_poles", "closed_loop_poles", "b_ratio_range", "gain_margin_db", "phase_margin_deg",
            "crossover_rad_s", "noise_gain_nyquist"]
    for joint in data["joints"]:
        assert list(joint) == keys
        assert len(joint["observer_poles"]) == 3 and len(joint["closed_loop_poles"]) == 5
        assert all(len(p) == 2 and all(isinstance(x, float) for x in p) for p in joint["closed_loop_poles"])
        low, high = joint["b_ratio_range"]
        assert 0 < low < 1 < high
        assert all(isinstance(joint[k], float) for k in keys[3:])
    assert {p.name for p in out.iterdir()} == {"bode.png", "stability_range.png", "analysis.json"}
    assert json.loads((out / "analysis.json").read_text()) == data


def test_cli_analyze_takes_pid_and_rejects_unknown_names(tmp_path, capsys):
    pid_only = tmp_path / "pid.toml"
    pid_only.write_text(textwrap.dedent("""
        name = "pid-only"
        duration = 1.0
        sample_time = 0.001
        [reference]
        kind = "step"
        value = 0.1
        [controllers.PID]
        type = "pid"
        kp = 100
    """))
    assert main(["analyze", str(pid_only), "--no-plots"]) == 0  # PID: the coupled loop and the margins
    assert "PID: the whole sampled loop" in capsys.readouterr().out
    assert main(["analyze", "paper-tracking", "--controller", "PID", "--no-plots"]) == 0
    assert "start pose q0: coupled loop UNSTABLE" in capsys.readouterr().out
    assert main(["analyze", "paper-tracking", "--controller", "nope", "--no-plots"]) == 2
    assert "no controller named 'nope'" in capsys.readouterr().err
    with pytest.raises(InputError, match="wc: must be > 0"):
        joint_loop_model(0.0, 50, 1, 1, 1e-3)


def test_unstable_nominal_loop_has_no_range():
    m = joint_loop_model(10, 50, 1, 1.0, 0.5)  # sampling far too slow for the bandwidths
    assert spectral_radius(m) > 1 and stable_b_ratio_range(m) is None
    a = analyze_joint(10, 50, 1, 1.0, 0.5)
    assert a.to_dict()["b_ratio_range"] == [None, None]
    assert controller_response(m, -1.0) == pytest.approx(complex(controller_response(m, np.array([-1.0]))[0]))


def test_exact_pd_gains_put_the_sampled_pair_at_exp_s_h():
    """With pd_gains="exact", the closed loop is exactly the observer triple exp(-wo h) and the
    pair exp(s h) of (s² + 2ξ wc s + wc²), also for the fast joint where the paper's gains split it."""
    import numpy as np

    from ladrc.analysis.linear import analyze_joint

    h = 1e-3
    for wc, xi in ((70.0, 1.0), (10.0, 1.0), (30.0, 0.7)):
        a = analyze_joint(wc, 5 * wc, xi, 2.0, h, pd_gains="exact")
        poles = np.asarray(a.closed_loop_poles)
        s = np.roots([1.0, 2 * xi * wc, wc * wc])
        expected = np.concatenate([np.full(3, np.exp(-5 * wc * h)), np.exp(s * h)])
        # Repeated roots are ill-conditioned: a triple root moves by ~eps^(1/3).
        for z in expected:
            assert np.min(np.abs(poles - z)) < 1e-4, (wc, xi, poles, expected)
        paper = analyze_joint(wc, 5 * wc, xi, 2.0, h, pd_gains="paper")
        ctrl = np.asarray(paper.control_poles)
        if wc == 70.0:
            assert np.min(np.abs(ctrl - np.exp(-wc * h))) > 5e-3  # the paper's gains do not map exactly


def test_arm_b_ratio_covers_the_whole_reference_against_a_dense_evaluation():
    from ladrc.robot.dynamics import inverse_inertia_diagonal
    from ladrc.scenario import build, load_scenario

    setup = build(load_scenario("paper-tracking"))
    a = analyze_setup(setup, "LADRC")
    sc = setup.scenario
    times = np.arange(0.0, sc.duration + 0.5 * 0.01, 0.01)  # every 10 ms of the whole run, and q0
    qs = [setup.q0] + [setup.reference.evaluate(t)[0] for t in times]
    dense = np.array([inverse_inertia_diagonal(setup.robot, q) for q in qs]) / setup.b0["LADRC"]
    lo, hi = dense.min(axis=0), dense.max(axis=0)
    span = hi - lo
    assert span[:4].min() > 0.05  # the reference moves the gains of joints 1-4: a range worth checking
    # the analysis's range is inside the dense one and reaches within 2 % of its extent at both ends
    assert np.all(a.arm_b_ratio[:, 0] >= lo - 1e-12) and np.all(a.arm_b_ratio[:, 1] <= hi + 1e-12)
    assert np.all(a.arm_b_ratio[:, 0] <= lo + 0.02 * span)
    assert np.all(a.arm_b_ratio[:, 1] >= hi - 0.02 * span)


@pytest.mark.parametrize("pd_gains", ["paper", "exact"])
def test_the_single_joint_model_is_the_controllers_own_step(pd_gains):
    """``joint_loop_model``'s minimal 3-state controller (state ``ẑ(k−1)``) has the transfer function of the
    LADRC's step as the coupled analysis probes it (state: the step's rows, one more): the same feedthrough
    and Markov parameters ``C A^i B`` (coordinate-free), per joint."""
    from ladrc.analysis.coupled import joint_ss

    h = 1e-3
    ctrl = LADRC(h, [20.0, 50.0], [0.5, 2.0], wo_ratio=[4.0, 6.0], xi=[1.0, 0.8], pd_gains=pd_gains)
    for j, (A, B, C, D) in enumerate(joint_ss(ctrl)):
        m = joint_loop_model(float(ctrl.wc[j]), float(ctrl.wo[j]), float(ctrl.xi[j]), float(ctrl.b0[j]), h, pd_gains)
        assert D == pytest.approx(float(m.D_c[0, 0]), rel=1e-12)
        for i in range(6):
            want = float(m.C_c[0] @ np.linalg.matrix_power(m.A_c, i) @ m.B_c[:, 0])
            got = float(C @ np.linalg.matrix_power(A, i) @ B)
            assert got == pytest.approx(want, rel=1e-9, abs=1e-9 * abs(float(m.D_c[0, 0])))
