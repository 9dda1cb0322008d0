"""The sampled-data simulator, its result and CSV form, and its inputs (references, disturbances).

Accuracy is checked against an independent high-accuracy integration
(SciPy DOP853, rtol = atol = 1e-12, whose own error is ~1e-10 here: it changes by
that much when tightened to 1e-13) and against closed-form rotor motions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ladrc.controllers import LADRC, PID, model_b0
from ladrc.errors import DivergenceError, InputError
from ladrc.robot import Robot, forward_dynamics, load_urdf
from ladrc.signals import (ConstantDisturbance, CsvDisturbance, CsvReference, SineDisturbance, SineReference,
                           StepDisturbance, StepReference)
from ladrc.simulation import SimulationResult, rk4_interval
from ladrc.simulation import simulate_reference as simulate  # these tests are of the reference engine

DATA = Path(__file__).parent / "data"
H = 1e-3
J = 0.05  # rotor.urdf inertia, kg·m²

# The paper's tracking experiment (PAPER.md).
Q0 = np.array([0.6, 0.5, 0.8, 0.7, 0.0, 0.0])
V0 = np.array([0.3, 0.5, 0.4, 0.5, 0.0, 0.0])
WC = np.array([70.0, 15.0, 10.0, 10.0, 10.0, 10.0])
STEP = np.array([1.2, 1.8, 0.9, 1.0, 1.5, 1.2])




@pytest.fixture(scope="module")
def rotor() -> Robot:
    return load_urdf(DATA / "rotor.urdf")


class ZeroTorque:
    """The smallest controller: the contract's reset/update, always zero torque."""

    def __init__(self, n: int) -> None:
        self.n = n

    def reset(self, q0, v0) -> None:
        pass

    def update(self, t, q, q_ref, v_ref, a_ref):
        return np.zeros(self.n)


def zeros(n: int) -> ConstantDisturbance:
    return ConstantDisturbance(np.zeros(n))


def reference_free_motion(robot: Robot, q0, v0, t_eval) -> np.ndarray:
    """DOP853 solution of D q̈ + B v + G + F_v v = 0, rows = t_eval, columns = q."""
    n = robot.n

    def rhs(t, x):
        return np.concatenate([x[n:], forward_dynamics(robot, x[:n], x[n:], np.zeros(n))])

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), np.concatenate([q0, v0]), method="DOP853", rtol=1e-12,
                    atol=1e-12, t_eval=t_eval)
    assert sol.success
    return sol.y[:n].T


def free_motion(robot, controller, q0, v0, substeps=1) -> SimulationResult:
    n = robot.n
    return simulate(robot, controller, StepReference(np.zeros(n)), zeros(n), q0, v0, 1.0, H, substeps=substeps)


# --------------------------------------------------------------------------- accuracy


def test_free_motion_of_the_paper_arm_matches_dop853(paper_arm):
    zero_pid = free_motion(paper_arm, PID(H, np.zeros(6)), Q0, V0)
    trivial = free_motion(paper_arm, ZeroTorque(6), Q0, V0)
    np.testing.assert_array_equal(zero_pid.tau, 0.0)
    np.testing.assert_array_equal(zero_pid.q, trivial.q)  # the controller only supplies torque
    assert zero_pid.t[-1] == pytest.approx(1.0, rel=1e-15) and zero_pid.t.size == 1001
    assert np.ptp(zero_pid.q[:, 1]) > 1.0  # a real swing under gravity, not a rest state
    ref = reference_free_motion(paper_arm, Q0, V0, zero_pid.t)
    # RK4 at h = 1e-3: global error ~ C h^4, measured ~1e-8 rad; the bound is 1e-6 rad.
    assert np.abs(zero_pid.q - ref).max() < 1e-6


def test_free_motion_of_a_seven_joint_arm_matches_dop853(arm7):
    q0 = np.array([0.3, 0.6, -0.4, 0.8, 0.2, -0.5, 0.1])
    # A geared arm (reflected rotor inertia 0.1 kg·m² per joint, as in common 7-DOF arm models), 1 s.
    geared = arm7.replace(armature=np.full(7, 0.1))
    res = free_motion(geared, ZeroTorque(7), q0, np.zeros(7))
    assert np.ptp(res.q, axis=0).max() > 1.0
    assert np.abs(res.q - reference_free_motion(geared, q0, np.zeros(7), res.t)).max() < 1e-6  # measured 3e-9
    # The bare arm with its 0.5 kg wrist falls chaotically (|v| reaches ~50 rad/s): any integration
    # error is amplified ~1000x between t = 0.5 s and 1 s, for RK4 and DOP853 alike. Over 0.5 s the
    # bound holds with three orders to spare (measured 1e-9).
    res = simulate(arm7, ZeroTorque(7), StepReference(np.zeros(7)), zeros(7), q0, np.zeros(7), 0.5, H)
    assert np.ptp(res.q, axis=0).max() > 1.0
    assert np.abs(res.q - reference_free_motion(arm7, q0, np.zeros(7), res.t)).max() < 1e-6


def test_rk4_is_fourth_order(paper_arm):
    # Halving the RK4 step divides the error by 2^4 = 16 (the reference's own error is ~100x smaller).
    errors = []
    for substeps in (1, 2):
        res = free_motion(paper_arm, ZeroTorque(6), Q0, V0, substeps=substeps)
        errors.append(np.abs(res.q - reference_free_motion(paper_arm, Q0, V0, res.t)).max())
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_rk4_interval_is_exact_for_constant_acceleration(rotor):
    # Constant torque on a pure inertia: q is quadratic in time, which RK4 integrates exactly.
    q, v, tau, h = np.array([0.3]), np.array([-1.0]), np.array([0.7]), 0.05
    q1, v1 = rk4_interval(rotor, q, v, tau, zeros(1), 0.0, h, substeps=3)
    a = tau / J
    np.testing.assert_allclose(q1, q + v * h + 0.5 * a * h * h, rtol=1e-14)
    np.testing.assert_allclose(v1, v + a * h, rtol=1e-14)


def test_disturbance_is_sampled_inside_the_interval(rotor):
    # tau_d = A sin(w t) on the rotor: v = A/(J w) (1 - cos w t), q = A/(J w) (t - sin(w t)/w) from rest.
    # Evaluating tau_d only at the samples (zero-order hold) would leave an O(h) error (~1e-3 rad);
    # RK4 with stage-time evaluation leaves O(h^4).
    A, w = 0.3, 3.0
    dist = SineDisturbance(np.zeros(1), np.array([A]), np.array([w]), np.zeros(1))
    res = simulate(rotor, ZeroTorque(1), StepReference(np.zeros(1)), dist, np.zeros(1), np.zeros(1), 2.0, H)
    t = res.t
    np.testing.assert_allclose(res.q[:, 0], A / (J * w) * (t - np.sin(w * t) / w), rtol=0, atol=1e-10)
    np.testing.assert_allclose(res.v[:, 0], A / (J * w) * (1 - np.cos(w * t)), rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- the result


def ladrc_run(robot, **kw) -> SimulationResult:
    b0 = 2.0 * model_b0(robot, Q0)  # PAPER.md: 2/D_ii(q0) tracks, 1/D_ii(q0) diverges
    dist = SineDisturbance(np.zeros(6), np.full(6, 0.2), np.full(6, 0.5), np.zeros(6))
    return simulate(robot, LADRC(H, WC, b0), StepReference(STEP), dist, Q0, V0, 0.5, H, name="LADRC", **kw)


@pytest.mark.slow
def test_simulation_is_deterministic(paper_arm):
    a = ladrc_run(paper_arm)
    b = ladrc_run(paper_arm)
    for name in ("t", "q_ref", "q", "v", "tau", "z", "f", "b0"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name  # bitwise
    # Reusing one controller object: reset() restores everything.
    pid = PID(H, [20, 15, 20, 18, 14, 13], ki=[1, 0.7, 1, 0.9, 0.6, 0.4], kd=[8, 6, 10, 6, 5, 6])
    ref = SineReference(np.zeros(6), np.full(6, 0.5), np.full(6, 0.5 * np.pi), np.zeros(6))
    runs = [simulate(paper_arm, pid, ref, zeros(6), Q0, V0, 0.3, H, reference_kind="sine") for _ in range(2)]
    for name in ("q", "v", "tau"):
        assert np.array_equal(getattr(runs[0], name), getattr(runs[1], name)), name


def test_logged_rows_are_the_states_and_the_controller_outputs(paper_arm):
    res = ladrc_run(paper_arm)
    N = res.t.size
    assert N == 501 and res.kind == "ladrc" and res.controller == "LADRC" and res.diverged is None
    np.testing.assert_array_equal(res.t, np.arange(N) * H)
    np.testing.assert_array_equal(res.q[0], Q0)
    np.testing.assert_array_equal(res.v[0], V0)
    np.testing.assert_array_equal(res.q_ref, np.tile(STEP, (N, 1)))
    assert len({row.tobytes() for row in res.q}) == N  # rows are copies, not views of one state
    # Replaying a fresh controller on the logged measurements gives the logged torques and observer states.
    c = LADRC(H, WC, res.b0)
    c.reset(Q0, V0)
    for k in range(N):
        np.testing.assert_array_equal(c.update(res.t[k], res.q[k], res.q_ref[k]), res.tau[k])
        np.testing.assert_array_equal(c.z, res.z[k])


def test_total_disturbance_column_is_qdd_minus_b0_tau(paper_arm):
    res = ladrc_run(paper_arm)
    dist = SineDisturbance(np.zeros(6), np.full(6, 0.2), np.full(6, 0.5), np.zeros(6))
    for k in range(0, res.t.size, 25):
        qdd = forward_dynamics(paper_arm, res.q[k], res.v[k], res.tau[k] + dist.evaluate(res.t[k]))
        np.testing.assert_allclose(res.f[k], qdd - res.b0 * res.tau[k], rtol=1e-12,
                                   atol=1e-12 * np.abs(qdd).max())


def _read_csv(path):
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_csv_round_trip_and_columns(paper_arm, tmp_path):
    n = 6
    lad = ladrc_run(paper_arm)
    path = tmp_path / "ladrc.csv"
    lad.to_csv(path)
    header, table = _read_csv(path)
    expected = ["t"]
    for label in ("q_ref", "q", "v", "tau", "z1", "z2", "z3", "f"):
        expected += [f"{label}_{j}" for j in range(1, n + 1)]
    assert header == expected
    assert np.array_equal(table, lad.columns()[1])  # shortest round-trip text: the very same doubles
    col = {name: i for i, name in enumerate(header)}
    for j in range(1, n + 1):
        assert np.array_equal(table[:, col[f"q_{j}"]], lad.q[:, j - 1])
        assert np.array_equal(table[:, col[f"z3_{j}"]], lad.z[:, 2, j - 1])
        assert np.array_equal(table[:, col[f"f_{j}"]], lad.f[:, j - 1])
    assert np.array_equal(table[:, 0], lad.t)

    pid = simulate(paper_arm, PID(H, np.full(n, 5.0)), StepReference(STEP), zeros(n), Q0, V0, 0.1, H, name="PID")
    assert pid.kind == "pid" and pid.z is None and pid.f is None
    pid.to_csv(tmp_path / "pid.csv")
    header, table = _read_csv(tmp_path / "pid.csv")
    assert header == ["t"] + [f"{label}_{j}" for label in ("q_ref", "q", "v", "tau") for j in range(1, n + 1)]
    assert np.array_equal(table, pid.columns()[1])


# --------------------------------------------------------------------------- divergence


def unstable_run(robot, on_divergence="raise"):
    # b0 ten times too small: ten times the loop gain, far outside the b/b0 stability band (0.17..5).
    b0 = 0.1 * model_b0(robot, Q0)
    return simulate(robot, LADRC(H, WC, b0), StepReference(STEP), zeros(6), Q0, np.zeros(6), 2.0, H,
                    name="LADRC", on_divergence=on_divergence)


def test_divergence_raises_with_time_joint_and_partial_result(paper_arm):
    with pytest.raises(DivergenceError) as info:
        unstable_run(paper_arm)
    err = info.value
    assert isinstance(err, RuntimeError)
    part = err.result
    assert isinstance(part, SimulationResult)
    rows = part.t.size
    assert 0 < rows < 2001
    for name in ("q_ref", "q", "v", "tau", "f"):
        arr = getattr(part, name)
        assert arr.shape == (rows, 6), name
        assert np.all(np.isfinite(arr)), name
    assert part.z.shape == (rows, 3, 6)
    assert np.all(np.abs(part.v) <= 100.0)  # the logged rows are the ones that passed the check
    # The error names the sample right after the last logged row, and the joint that left the bounds.
    assert err.time == pytest.approx(rows * H, rel=1e-12)
    assert 1 <= err.joint <= 6
    assert f"joint {err.joint}" in str(err) and "diverged" in str(err)
    assert part.diverged == str(err)
    # Those rows are what a longer-lived run would have logged: the first rows of the same simulation.
    head = simulate(paper_arm, LADRC(H, WC, 0.1 * model_b0(paper_arm, Q0)), StepReference(STEP), zeros(6), Q0,
                    np.zeros(6), (rows - 1) * H, H)
    assert np.array_equal(head.q, part.q) and np.array_equal(head.tau, part.tau)


def test_divergence_can_return_the_partial_result(paper_arm):
    with pytest.raises(DivergenceError) as info:
        unstable_run(paper_arm)
    part = unstable_run(paper_arm, on_divergence="return")
    assert part.diverged is not None and part.diverged == str(info.value)
    for name in ("t", "q", "v", "tau", "z", "f"):
        assert np.array_equal(getattr(part, name), getattr(info.value.result, name)), name


def test_non_finite_state_is_a_divergence(rotor):
    class Explode(ZeroTorque):
        def update(self, t, q, q_ref, v_ref, a_ref):
            return np.array([np.nan]) if t >= 5 * H else np.zeros(1)

    with pytest.raises(DivergenceError, match="non-finite") as info:
        simulate(rotor, Explode(1), StepReference(np.zeros(1)), zeros(1), np.zeros(1), np.zeros(1), 1.0, H)
    assert info.value.joint == 1
    assert info.value.result.t.size == 6
    assert info.value.time == pytest.approx(6 * H)


# --------------------------------------------------------------------------- references and disturbances


def test_sine_reference_derivatives_match_finite_differences():
    ref = SineReference(np.array([1.0, -0.5]), np.array([0.2, 0.3]), np.array([0.5 * np.pi, 4.0]),
                        np.array([0.0, 0.7]))
    h = 1e-5  # central differences: truncation h² A w^4 / 6 ~ 1e-9, rounding eps/h ~ 1e-11
    for t in (0.0, 0.3, 1.7, 5.2):
        q, v, a = ref.evaluate(t)
        qp, vp, _ = ref.evaluate(t + h)
        qm, vm, _ = ref.evaluate(t - h)
        np.testing.assert_allclose(v, (qp - qm) / (2 * h), rtol=0, atol=1e-7)
        np.testing.assert_allclose(a, (vp - vm) / (2 * h), rtol=0, atol=1e-7)
        np.testing.assert_allclose(a, (qp - 2 * q + qm) / h**2, rtol=0, atol=1e-4)  # rounding eps/h² ~ 1e-6


def test_step_reference_is_constant():
    ref = StepReference(np.array([1.0, 2.0]))
    q, v, a = ref.evaluate(3.0)
    np.testing.assert_array_equal(q, [1.0, 2.0])
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)
    q[0] = 99.0
    np.testing.assert_array_equal(ref.evaluate(0.0)[0], [1.0, 2.0])  # returns copies


def _write_table(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(f"{x:.17g}" for x in r) for r in rows) + "\n")


def _csv_reference_errors(tmp_path, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Max |error| of (q, v, a) of a CsvReference of (sin t, cos 2t) sampled every dt on [0, 2] s,
    over the whole range and over the interior [0.1, 1.9] s."""
    t = np.arange(0.0, 2.0 + dt / 2, dt)
    path = tmp_path / f"ref_{dt}.csv"
    _write_table(path, ["t", "q_1", "q_2"], np.column_stack([t, np.sin(t), np.cos(2 * t)]))
    ref = CsvReference(path, 2)
    whole, inner = np.zeros(3), np.zeros(3)
    for s in np.concatenate([[0.0], t[:-1] + 0.3 * dt, t[:-1] + 0.5 * dt, [2.0]]):  # at the ends, between knots
        exact = ([np.sin(s), np.cos(2 * s)], [np.cos(s), -2 * np.sin(2 * s)], [-np.sin(s), -4 * np.cos(2 * s)])
        err = np.array([np.abs(got - want).max() for got, want in zip(ref.evaluate(float(s)), exact)])
        whole = np.maximum(whole, err)
        if 0.1 <= s <= 1.9:
            inner = np.maximum(inner, err)
    return whole, inner


def test_csv_reference_reproduces_a_smooth_function(tmp_path):
    whole, inner = _csv_reference_errors(tmp_path, 0.01)
    # Cubic-spline error bounds (Hall & Meyer), with max|q''''| = 16 for cos 2t and dt = 0.01:
    # q: 5/384 dt^4 16 = 2.1e-9, v: 1/24 dt^3 16 = 6.7e-7, a: 3/8 dt^2 16 = 6.0e-4 (away from the ends).
    assert np.all(inner <= [2.1e-9, 6.7e-7, 6.0e-4])
    # The not-a-knot ends have the same orders with larger constants (measured 4.4e-9, 2.9e-6, 1.1e-3,
    # i.e. 2.1, 4.3 and 1.9 times the bounds).
    assert np.all(whole <= 5 * np.array([2.1e-9, 6.7e-7, 6.0e-4]))
    # Orders of convergence h^4, h^3, h^2 (this also catches derivatives that are zeroed or
    # differentiated numerically): halving dt divides the errors by about 16, 8, 4.
    whole2, _ = _csv_reference_errors(tmp_path, 0.005)
    np.testing.assert_allclose(whole / whole2, [16.0, 8.0, 4.0], rtol=0.3)


def test_csv_reference_holds_its_end_values(tmp_path):
    t = np.linspace(0.5, 1.5, 11)
    path = tmp_path / "ref.csv"
    _write_table(path, ["t", "q_1"], np.column_stack([t, t**2]))
    ref = CsvReference(path, 1)
    for s, qe in ((0.0, 0.25), (0.5, 0.25), (1.5, 2.25), (9.0, 2.25)):
        np.testing.assert_allclose(ref.evaluate(s)[0], [qe], rtol=1e-14)
    for s in (0.0, 9.0):  # outside the file: at rest
        np.testing.assert_array_equal(ref.evaluate(s)[1], 0.0)
        np.testing.assert_array_equal(ref.evaluate(s)[2], 0.0)
    # At the first and last rows: the spline's own derivatives (not-a-knot reproduces a quadratic exactly).
    np.testing.assert_allclose(ref.evaluate(0.5)[1], [1.0], rtol=1e-12)
    np.testing.assert_allclose(ref.evaluate(0.5)[2], [2.0], rtol=1e-10)
    np.testing.assert_allclose(ref.evaluate(1.5)[1], [3.0], rtol=1e-12)


@pytest.mark.parametrize("header, rows, match", [
    (["t", "q_1", "q_3"], [[0, 1, 2], [1, 1, 2]], "header t,q_1,q_2"),
    (["time", "q_1", "q_2"], [[0, 1, 2], [1, 1, 2]], "header t,q_1,q_2"),
    (["t", "q_1"], [[0, 1], [1, 1]], "header t,q_1,q_2"),
    (["t", "q_1", "q_2"], [[0, 1, 2]], "at least 2 rows"),
    (["t", "q_1", "q_2"], [[0, 1, 2], [0, 1, 2]], "strictly increasing"),
    (["t", "q_1", "q_2"], [[0, 1, 2], [1, np.nan, 2]], "non-finite"),
])
def test_csv_reference_errors_name_the_field(tmp_path, header, rows, match):
    path = tmp_path / "bad.csv"
    _write_table(path, header, rows)
    with pytest.raises(InputError, match="reference.file") as info:
        CsvReference(path, 2)
    assert match in str(info.value)
    with pytest.raises(InputError, match="disturbance.file"):
        CsvDisturbance(path, 2)  # its columns are t, tau_1..tau_n, so a q_ header is wrong too


def test_csv_reference_missing_or_non_numeric_file(tmp_path):
    with pytest.raises(InputError, match="reference.file: cannot read"):
        CsvReference(tmp_path / "missing.csv", 1)
    path = tmp_path / "words.csv"
    path.write_text("t,q_1\n0,zero\n1,one\n")
    with pytest.raises(InputError, match="reference.file: .*not a numeric CSV"):
        CsvReference(path, 1)


def test_step_disturbance_switches_at_its_time():
    d = StepDisturbance(np.array([0.5, -2.0]), np.array([0.25, 1.0]))
    np.testing.assert_array_equal(d.evaluate(0.0), [0.0, 0.0])
    np.testing.assert_array_equal(d.evaluate(np.nextafter(0.25, 0.0)), [0.0, 0.0])
    np.testing.assert_array_equal(d.evaluate(0.25), [0.5, 0.0])
    np.testing.assert_array_equal(d.evaluate(0.9999), [0.5, 0.0])
    np.testing.assert_array_equal(d.evaluate(1.0), [0.5, -2.0])


def test_step_disturbance_in_the_loop(rotor):
    # Rotor at rest until the step at 0.1005 s, then q̈ = d/J; the first sample after the step sees it.
    d, t_on = 0.4, 0.1005
    res = simulate(rotor, ZeroTorque(1), StepReference(np.zeros(1)), StepDisturbance(np.array([d]), np.array([t_on])),
                   np.zeros(1), np.zeros(1), 0.3, H)
    before = res.t <= 0.1
    np.testing.assert_array_equal(res.q[before], 0.0)
    assert res.v[res.t >= 0.102, 0].min() > 0.0
    # Then the speed follows the exact ramp d/J (t - t_on), to within d/J·h: RK4 sees a step inside an
    # interval only at its stage times (here the midpoint 0.1005 s).
    np.testing.assert_allclose(res.v[-1, 0], d / J * (res.t[-1] - t_on), atol=d / J * H)


def test_sine_constant_and_csv_disturbances(tmp_path):
    s = SineDisturbance(np.array([0.1]), np.array([0.2]), np.array([0.5]), np.array([0.3]))
    assert s.evaluate(2.0)[0] == pytest.approx(0.1 + 0.2 * np.sin(1.0 + 0.3), rel=1e-15)
    c = ConstantDisturbance(np.array([1.5, -1.0]))
    out = c.evaluate(0.0)
    out[0] = 0.0
    np.testing.assert_array_equal(c.evaluate(7.0), [1.5, -1.0])  # returns copies
    path = tmp_path / "dist.csv"
    _write_table(path, ["t", "tau_1", "tau_2"], [[0.0, 0.0, 1.0], [1.0, 2.0, 1.0], [1.0 + 1e-9, 5.0, -1.0],
                                                 [3.0, 5.0, -1.0]])
    d = CsvDisturbance(path, 2)
    np.testing.assert_allclose(d.evaluate(0.25), [0.5, 1.0], rtol=1e-15)  # linear between rows
    np.testing.assert_allclose(d.evaluate(2.0), [5.0, -1.0], rtol=1e-15)
    np.testing.assert_array_equal(d.evaluate(-1.0), [0.0, 1.0])         # ends held
    np.testing.assert_array_equal(d.evaluate(10.0), [5.0, -1.0])


# --------------------------------------------------------------------------- one sample time, engines, decimation

from ladrc.engines import simulate as simulate_any  # noqa: E402  (the public entry point, both engines)


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
def test_a_sample_time_other_than_the_controllers_is_an_error_on_both_engines(paper_arm, engine):
    for ctrl in (LADRC(H, WC, model_b0(paper_arm, Q0)), PID(H, np.full(6, 50.0))):
        for bad in (2e-3, 0.0, 0):
            with pytest.raises(ValueError, match=r"sample_time: .* passed but the controller was built for 0\.001"):
                simulate_any(paper_arm, ctrl, StepReference(STEP), zeros(6), Q0, V0, 0.01, bad, engine=engine)
        ok = simulate_any(paper_arm, ctrl, StepReference(STEP), zeros(6), Q0, V0, 0.01, engine=engine)
        assert ok.t.size == 11 and ok.t[1] == H  # the controller's own h, taken when none is passed


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
def test_an_initial_state_of_the_wrong_length_is_a_clear_error(paper_arm, engine):
    ctrl = PID(H, np.full(6, 50.0))
    for q0, v0, field in ((np.zeros(5), V0, "q0"), (Q0, np.zeros(7), "v0"), (0.1, V0, "q0")):
        with pytest.raises(ValueError, match=rf"{field}: expected 6 values"):
            simulate_any(paper_arm, ctrl, StepReference(STEP), zeros(6), q0, v0, 0.01, engine=engine)


def test_simulate_runs_the_compiled_engine_unless_told_otherwise(paper_arm):
    from ladrc.compiled import simulate_compiled

    make = lambda: LADRC(H, WC, model_b0(paper_arm, Q0))  # noqa: E731
    args = (paper_arm, StepReference(STEP), zeros(6), Q0, V0, 0.2)
    default = simulate_any(args[0], make(), *args[1:])
    compiled = simulate_compiled(args[0], make(), *args[1:])
    reference = simulate_any(args[0], make(), *args[1:], engine="pinocchio")
    np.testing.assert_array_equal(default.q, compiled.q)
    np.testing.assert_array_equal(default.z, compiled.z)
    assert np.abs(reference.q - default.q).max() <= 1e-9
    assert not np.array_equal(reference.q, default.q)  # two engines (ABA vs Pinocchio), not one run twice
    with pytest.raises(ValueError, match="engine: expected one of compiled, pinocchio"):
        simulate_any(args[0], make(), *args[1:], engine="numba")


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
@pytest.mark.parametrize("decimate", [1, 7, 10])
def test_decimation_logs_every_nth_sample_of_the_same_run(paper_arm, engine, decimate):
    b0 = model_b0(paper_arm, Q0)
    full = simulate_any(paper_arm, LADRC(H, WC, b0, torque_limit=30.0), StepReference(STEP), zeros(6), Q0, V0, 0.3,
                        engine=engine)
    dec = simulate_any(paper_arm, LADRC(H, WC, b0, torque_limit=30.0), StepReference(STEP), zeros(6), Q0, V0, 0.3,
                       engine=engine, decimate=decimate)
    assert dec.decimate == decimate and dec.t.size == 300 // decimate + 1
    for name in ("t", "q_ref", "q", "v", "tau", "tau_cmd", "z", "f"):
        np.testing.assert_array_equal(getattr(dec, name), getattr(full, name)[::decimate], err_msg=name)
    from ladrc.analysis import compute_metrics

    rms_full, rms_dec = compute_metrics(full).rms_error, compute_metrics(dec).rms_error
    assert np.allclose(rms_dec, rms_full, rtol=0.05)  # a coarser log of the same run: same rms to 5 %
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="decimate"):
            simulate_any(paper_arm, PID(H, [1.0] * 6), StepReference(STEP), zeros(6), Q0, V0, 0.01, engine=engine,
                         decimate=bad)


@pytest.mark.parametrize("engine", ["compiled", pytest.param("pinocchio", marks=pytest.mark.slow)])
def test_divergence_carries_its_time_and_joint_as_data_also_when_decimated(paper_arm, engine):
    b0 = 0.1 * model_b0(paper_arm, Q0)
    runs = [simulate_any(paper_arm, LADRC(H, WC, b0), StepReference(STEP), zeros(6), Q0, np.zeros(6), 2.0,
                         engine=engine, on_divergence="return", decimate=d) for d in (1, 4)]
    full, dec = runs
    assert full.diverged is not None and full.diverged_joint is not None
    assert dec.diverged == full.diverged and dec.diverged_time == full.diverged_time
    assert dec.diverged_joint == full.diverged_joint
    assert f"joint {full.diverged_joint}:" in full.diverged
    assert full.diverged_time == pytest.approx(full.t.size * H, rel=1e-12)
    np.testing.assert_array_equal(dec.q, full.q[::4])
