"""The RK4 loop of a control interval, :func:`ladrc.simulation.integrate.rk4_steps`, the one every engine runs.

* On a linear system ``ẋ = A x`` each RK4 step is the matrix polynomial ``I + hA + (hA)²/2 + (hA)³/6 +
  (hA)⁴/24``: the interval is that polynomial to the power ``substeps`` (closed form), so every stage
  is taken at the right state with the right weights.
* The evaluations come in the documented order: the sample's derivative reused for the first step,
  then ``(s, START)`` for ``s > 0`` and ``MID, MID, END`` in each step; the stage state is ``x`` at a
  step's start and ``x + c kprev`` otherwise (what the kernels' stage angles rely on).
* The compiled loop (inlined into the kernels, :data:`ladrc.compiled.kernel.rk4_steps_inlined`) gives the
  Python loop's numbers bit for bit on the same derivative.
"""

from __future__ import annotations

import numpy as np
import pytest

from ladrc.simulation.integrate import (Q, RK4_STAGES, STAGE_END, STAGE_MID, STAGE_START, STATE_ROWS, V,
                                        rk4_steps)


A = np.array([[-40.0, -9.0], [-3.0, -0.5]])  # per joint j: q̈ = A[0, j] q + A[1, j] v (damped oscillators)
HS = 0.01  # s


def _linear(a, xs, c, kprev, s, stage, out):
    """A ``deriv`` of :func:`rk4_steps`: ``out = A xs`` on the rows (Q, V) of a 2-joint state."""
    for j in range(xs.shape[1]):
        out[Q, j] = xs[V, j]
        out[V, j] = a[0, j] * xs[Q, j] + a[1, j] * xs[V, j]


def _x0():
    x0 = np.zeros((STATE_ROWS, 2))
    x0[Q], x0[V] = [0.3, -1.2], [2.0, 0.7]
    return x0


def _interval(deriv, ctx, x0, substeps):
    x = x0.copy()
    ks = np.zeros((RK4_STAGES,) + x.shape)
    xs = np.zeros_like(x)
    deriv(ctx, x, 0.0, ks[0], 0, STAGE_START, ks[0])  # the sample's derivative
    rk4_steps(deriv, ctx, x, ks, xs, substeps, HS, 2)
    return x


@pytest.mark.parametrize("substeps", [1, 3])
def test_an_interval_on_a_linear_system_is_the_rk4_polynomial_to_the_power_substeps(substeps):
    x0 = _x0()
    x = _interval(_linear, A, x0, substeps)
    for j in range(2):
        m = HS * np.array([[0.0, 1.0], [A[0, j], A[1, j]]])
        step = np.eye(2) + m + m @ m / 2 + m @ m @ m / 6 + m @ m @ m @ m / 24
        want = np.linalg.matrix_power(step, substeps) @ x0[[Q, V], j]
        np.testing.assert_allclose(x[[Q, V], j], want, rtol=1e-14, atol=1e-15)
    assert np.array_equal(x[2:], x[:2])  # rows = 2: the motor rows follow the link rows


def test_the_evaluations_come_in_order_at_the_documented_states():
    log: list = []

    def logged(ctx, xs, c, kprev, s, stage, out):
        log.append((s, stage, c, xs.copy(), kprev.copy()))
        _linear(ctx, xs, c, kprev, s, stage, out)

    _interval(logged, A, _x0(), 2)
    assert [(s, stage) for s, stage, *_ in log] == [
        (0, STAGE_START), (0, STAGE_MID), (0, STAGE_MID), (0, STAGE_END),
        (1, STAGE_START), (1, STAGE_MID), (1, STAGE_MID), (1, STAGE_END)]
    starts = {s: xs for s, stage, _, xs, _ in log if stage == STAGE_START}
    for s, stage, c, xs, kprev in log:
        if stage == STAGE_START:
            assert c == 0.0
        else:  # x + c kprev, x the step's start: what the kernels take the stage angles from
            assert c == (0.5 if stage == STAGE_MID else 1.0) * HS
            assert np.array_equal(xs[:2], starts[s][:2] + c * kprev[:2])


@pytest.mark.slow  # over a second (its compile, or a bounded fresh process)
def test_the_compiled_loop_gives_the_python_loop_bit_for_bit():
    from numba import njit

    from ladrc.compiled.kernel import rk4_steps_inlined

    linear = njit(inline="always")(_linear)

    @njit
    def compiled(a, x, substeps, hs):
        ks = np.zeros((RK4_STAGES,) + x.shape)
        xs = np.zeros_like(x)
        linear(a, x, 0.0, ks[0], 0, STAGE_START, ks[0])
        rk4_steps_inlined(linear, a, x, ks, xs, substeps, hs, 2)

    x = _x0()
    compiled(A, x, 3, HS)
    assert np.array_equal(x, _interval(_linear, A, _x0(), 3))
