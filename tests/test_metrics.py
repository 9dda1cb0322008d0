"""Tracking metrics on hand-built signals whose metrics are known in closed form."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ladrc.analysis import METRIC_NAMES, Metrics, compute_metrics, overshoot_pct, rms_error, settling_time
from ladrc.simulation import SimulationResult


def make_result(t, q, q_ref, tau=None, kind="step") -> SimulationResult:
    q = np.asarray(q, dtype=float).reshape(len(t), -1)
    q_ref = np.asarray(q_ref, dtype=float).reshape(len(t), -1)
    tau = np.zeros_like(q) if tau is None else np.asarray(tau, dtype=float).reshape(len(t), -1)
    return SimulationResult(controller="test", kind="pid", t=np.asarray(t, dtype=float), q_ref=q_ref, q=q,
                            v=np.zeros_like(q), tau=tau, reference_kind=kind)


def second_order_step(t, zeta, wn):
    wd = wn * np.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))


@pytest.mark.parametrize("tau_c", [0.1, 0.5, 2.0])
def test_settling_time_of_a_first_order_response(tau_c):
    # q = 1 - e^{-t/tau}: |q - 1| = e^{-t/tau} <= 0.02 from t = tau ln 50 on. The metric returns the
    # first sample inside the band for good, so it lies in [tau ln 50, tau ln 50 + dt].
    dt = 1e-3
    t = np.arange(0.0, 10 * tau_c, dt)
    q = 1 - np.exp(-t / tau_c)
    ts = settling_time(t, q, np.ones_like(t))
    exact = tau_c * np.log(50.0)
    assert exact <= ts <= exact + dt * (1 + 1e-9)
    assert overshoot_pct(q, np.ones_like(t)) == 0.0


def test_settling_time_is_scale_offset_and_direction_invariant():
    dt, tau_c = 1e-3, 0.3
    t = np.arange(0.0, 3.0, dt)
    base = 1 - np.exp(-t / tau_c)
    expected = settling_time(t, base, np.ones_like(t))
    # From 0.4 down to 0.4 - 2.5: same shape, scaled, shifted and reversed.
    q = 0.4 - 2.5 * base
    assert settling_time(t, q, np.full_like(t, 0.4 - 2.5)) == pytest.approx(expected, abs=dt)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_of_an_underdamped_second_order_response(zeta):
    # Peak overshoot 100 exp(-zeta pi / sqrt(1 - zeta²)) %, at t_p = pi / w_d. Sampling at dt misses
    # the peak by at most dt/2, an error of order (w dt)² relative: 1e-5 here.
    wn, dt = 10.0, 1e-3
    t = np.arange(0.0, 5.0, dt)
    q = second_order_step(t, zeta, wn)
    exact = 100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2))
    assert overshoot_pct(q, np.ones_like(t)) == pytest.approx(exact, rel=1e-4)
    # Mirrored step (from 0.5 down to -1.5): the same overshoot.
    assert overshoot_pct(0.5 - 2 * q, np.full_like(t, -1.5)) == pytest.approx(exact, rel=1e-4)
    # Settling: the envelope bound e^{-zeta wn t}/sqrt(1-zeta²) <= 0.02 is an upper bound of the true one.
    ts = settling_time(t, q, np.ones_like(t))
    assert ts <= -np.log(0.02 * np.sqrt(1 - zeta**2)) / (zeta * wn) + dt


def test_zero_step_and_never_settling_are_undefined():
    t = np.linspace(0.0, 1.0, 11)
    flat = np.full_like(t, 0.3)
    assert np.isnan(settling_time(t, flat, flat))
    assert np.isnan(overshoot_pct(flat, flat))
    ramp = t.copy()  # reaches 1 only at the last sample: outside the band until then
    late = np.where(t < 1.0, 0.0, 1.0)  # in the band at the last sample only: not settled
    assert np.isnan(settling_time(t, late, np.ones_like(t)))
    assert np.isnan(settling_time(t, 0.5 * ramp, np.ones_like(t)))  # still 50 % away at the end


def test_already_settled_response_settles_at_the_first_sample():
    t = np.linspace(0.0, 1.0, 11)
    q = np.concatenate([[0.0], np.ones(10)])  # jumps into the band after one sample
    assert settling_time(t, q, np.ones_like(t)) == pytest.approx(0.1)


def test_steady_state_error_is_the_mean_over_the_last_ten_percent():
    N = 100
    t = np.arange(N) * 0.01
    e = np.where(np.arange(N) < 90, 1.0, 0.5)  # last 10 rows at 0.5
    e[95:] = -0.25  # |e| = 0.25 on the last 5 rows
    res = make_result(t, -e, np.zeros(N))
    m = compute_metrics(res)
    assert m.steady_state_error[0] == pytest.approx((5 * 0.5 + 5 * 0.25) / 10, rel=1e-15)
    # 10 % of 101 rows rounds up to 11 rows.
    t = np.arange(101) * 0.01
    e = np.where(np.arange(101) < 90, 0.0, 1.0)
    assert compute_metrics(make_result(t, e, np.zeros(101))).steady_state_error[0] == pytest.approx(1.0)


def test_iae_rms_and_max_on_known_errors():
    t = np.linspace(0.0, 2.0, 201)
    c = 0.3
    q_ref = np.column_stack([np.full_like(t, 1.0), np.sin(t)])
    q = q_ref - np.column_stack([np.full_like(t, c), -np.full_like(t, c)])  # constant error ±c
    tau = np.column_stack([np.full_like(t, -2.0), 3 * np.ones_like(t)])
    m = compute_metrics(make_result(t, q, q_ref, tau, kind="sine"))
    np.testing.assert_allclose(m.iae, [c * 2.0, c * 2.0], rtol=1e-14)  # ∫|e| dt = c T, exact for trapezoids
    np.testing.assert_allclose(m.rms_error, [c, c], rtol=1e-14)
    np.testing.assert_allclose(m.max_error, [c, c], rtol=1e-14)
    np.testing.assert_allclose(m.steady_state_error, [c, c], rtol=1e-14)
    np.testing.assert_allclose(m.max_torque, [2.0, 3.0], rtol=0)
    np.testing.assert_allclose(m.rms_torque, [2.0, 3.0], rtol=1e-15)
    # A linear error e = t: IAE = T²/2 exactly (trapezoids are exact for linear functions),
    # RMS = T/sqrt(3) up to the sampling of mean(t²) (1/N relative).
    m = compute_metrics(make_result(t, -t, np.zeros_like(t)))
    assert m.iae[0] == pytest.approx(2.0, rel=1e-14)
    assert m.rms_error[0] == pytest.approx(2.0 / np.sqrt(3), rel=1e-2)


def test_rms_error_alone_on_known_errors():
    # what tune, robustness and model-need studies judge by: sqrt(mean(e²)) per joint, e = q_ref - q
    t = np.linspace(0.0, 2.0, 2001)
    q_ref = np.column_stack([np.sin(3 * t), np.cos(t), np.zeros_like(t)])
    e = np.column_stack([np.full_like(t, 0.3), np.where(np.arange(t.size) % 2 == 0, 0.2, -0.2), 2 * t])
    r = make_result(t, q_ref - e, q_ref, kind="sine")
    got = rms_error(r)
    # (to the rounding of q = q_ref - e and of 2001 sums of squares: well inside 1e-12)
    np.testing.assert_allclose(got[:2], [0.3, 0.2], rtol=1e-12)  # |e| constant: the rms is |e|
    assert got[2] == pytest.approx(np.sqrt(4 * np.mean(t**2)), rel=1e-12)
    assert got[2] == pytest.approx(4 / np.sqrt(3), rel=1e-3)  # ∫ (2t)² dt / T over [0, 2]


def test_settling_and_overshoot_are_undefined_for_non_step_references():
    t = np.linspace(0.0, 1.0, 101)
    for kind in ("sine", "csv"):
        res = make_result(t, 1 - np.exp(-5 * t), np.ones_like(t), kind=kind)
        m = compute_metrics(res)
        assert np.isnan(m.settling_time[0]) and np.isnan(m.overshoot_pct[0])
        d = m.to_dict()
        assert d["settling_time"] == [None] and d["overshoot_pct"] == [None]
        assert d["rms_error"][0] == pytest.approx(m.rms_error[0])
    step = compute_metrics(make_result(t, 1 - np.exp(-5 * t), np.ones_like(t), kind="step"))
    assert step.settling_time[0] == pytest.approx(np.log(50) / 5, abs=0.01)


def test_compute_metrics_matches_the_per_joint_functions():
    dt = 1e-3
    t = np.arange(0.0, 3.0, dt)
    q = np.column_stack([second_order_step(t, 0.5, 8.0), 0.2 + 0.8 * (1 - np.exp(-t / 0.2))])
    q_ref = np.column_stack([np.ones_like(t), np.ones_like(t)])
    m = compute_metrics(make_result(t, q, q_ref))
    for j in range(2):
        assert m.settling_time[j] == settling_time(t, q[:, j], q_ref[:, j])
        assert m.overshoot_pct[j] == overshoot_pct(q[:, j], q_ref[:, j])
    # Joint 2 starts at 0.2: a 0.8 rad step, e^{-t/0.2} in the band 0.02·0.8 -> tau ln 50 again.
    assert 0.2 * np.log(50) <= m.settling_time[1] <= 0.2 * np.log(50) + dt * (1 + 1e-9)


def test_to_dict_is_json_with_none_for_undefined():
    t = np.linspace(0.0, 1.0, 11)
    flat = np.zeros((11, 2))
    m = compute_metrics(make_result(t, flat, flat))  # zero step: settling and overshoot undefined
    d = m.to_dict()
    assert list(d) == list(METRIC_NAMES)
    assert d["settling_time"] == [None, None] and d["overshoot_pct"] == [None, None]
    assert d["rms_error"] == [0.0, 0.0]
    assert all(isinstance(x, float) for x in d["iae"])
    assert json.loads(json.dumps(d)) == d  # null for None: valid JSON
    inf = Metrics(*(np.array([np.inf, 1.0]) for _ in METRIC_NAMES))
    assert inf.to_dict()["max_torque"] == [None, 1.0]


def test_entering_the_band_in_the_last_tenth_of_the_run_is_not_settling():
    # The rule: settled only if the response stays in the ±2 % band through the last 10 % of the run
    # (steady_state_rows, the window steady_state_error averages over). 1001 samples on [0, 10] s: the last
    # 101 (t >= 9.0 s) form that window.
    t = np.linspace(0.0, 10.0, 1001)
    ref = np.ones_like(t)
    for enter, settled in ((8.99, True), (9.0, True), (9.01, False), (9.5, False)):
        q = np.where(t < enter - 1e-9, 0.5, 1.0)
        ts = settling_time(t, q, ref)
        assert (ts == pytest.approx(enter, abs=0.006)) if settled else np.isnan(ts), (enter, ts)
    # a first-order response entering at t = 9.5 s (tau ln 50 = 9.5) of a 10 s run is not settled, one
    # entering at 8 s is
    slow = 1 - np.exp(-t / (9.5 / np.log(50.0)))
    fast = 1 - np.exp(-t / (8.0 / np.log(50.0)))
    assert np.isnan(settling_time(t, slow, ref))
    assert settling_time(t, fast, ref) == pytest.approx(8.0, abs=0.011)
