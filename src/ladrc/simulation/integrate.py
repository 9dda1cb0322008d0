"""The plant's packed state, the RK4 control interval and the divergence test.

The state of the plant is one array ``x`` of shape (STATE_ROWS, n) with the
rows :data:`Q` (link angles, rad), :data:`V` (link velocities, rad/s),
:data:`THETA` (motor angles, link side, rad) and :data:`W` (motor velocities,
rad/s). Its time derivative ``k`` has the same layout: ``k[Q] = x[V]``,
``k[V] = q̈``, ``k[THETA] = x[W]``, ``k[W] = θ̈``. On a plant without flexible
joints only the rows ``Q, V`` are integrated (``rows = 2``); the motor rows
then follow the link rows.

One control interval is integrated with classical RK4 in ``substeps`` equal
steps, the torque held. Each step is :data:`RK4_STAGES` evaluations of the
plant's right-hand side at the stage states :func:`rk4_stage` gives, then
:func:`rk4_combine`. The loop is :func:`rk4_steps` (the first stage of the
first step reuses the sample's derivative)::

    for s in range(substeps):
        for i in range(RK4_STAGES):
            if i == 0:
                if s > 0: deriv(ctx, x, 0, ks[0], s, STAGE_START, ks[0])
            else:
                c = rk4_stage(x, ks, i, hs, rows, xs)       # xs = x + c ks[i-1]
                deriv(ctx, xs, c, ks[i-1], s, RK4_STAGE_TIME[i], ks[i])
        rk4_combine(x, ks, hs, rows)

written once, in the Numba subset, and run by every engine with its own
``deriv`` (the derivative at a stage state, written into ``ks[i]``) and its
``ctx`` (what that derivative reads): the reference engine's evaluates the
disturbance at the stage time and calls Pinocchio
(``simulation/simulate.py: _reference_derivative``); the kernels' read the
stage's row of their disturbance table, take the stage's angles by the
addition theorem from ``c`` and ``ks[i-1]`` and run their serial-chain ABA
(``compiled/kernel.py: _stage_derivative``, ``compiled/lanes_kernel.py:
_stage_derivative``). The kernels compile it inlined where they call it
(``compiled/kernel.py: rk4_steps_inlined``), so that their ``deriv`` is a call
of a global compiled function, itself inlined in the single-run kernel (an
``njit`` function passed as a value into a compiled call would make the kernel
uncacheable, and a generator cannot be built ahead of time).
"""

from __future__ import annotations

import numpy as np

from .._subset import numba_subset

#: Rows of the packed plant state and of its derivative.
Q, V, THETA, W, STATE_ROWS = range(5)
#: Stages of one RK4 substep at which the right-hand side is evaluated.
STAGE_START, STAGE_MID, STAGE_END = 0, 1, 2


#: RK4 nodes: stage ``i`` of a step of length ``hs`` is evaluated at ``x + RK4_NODES[i] hs k_{i-1}``.
RK4_NODES = (0.0, 0.5, 0.5, 1.0)
#: The time within the step of each RK4 stage.
RK4_STAGE_TIME = (STAGE_START, STAGE_MID, STAGE_MID, STAGE_END)
#: Stages of one RK4 step.
RK4_STAGES = 4


@numba_subset
def rk4_stage(x, ks, i, hs, rows, out):
    """Stage ``i`` (1..3) of an RK4 step: ``out = x + RK4_NODES[i] hs ks[i-1]`` on the first ``rows`` rows.

    ``x``, ``out``: shape (STATE_ROWS, n); ``ks``: shape (RK4_STAGES, STATE_ROWS, n), the stages'
    derivatives so far. Returns the coefficient ``RK4_NODES[i] hs`` (s).
    """
    c = RK4_NODES[i] * hs
    for r in range(rows):
        for j in range(x.shape[1]):
            out[r, j] = x[r, j] + c * ks[i - 1, r, j]
    return c


def rk4_steps(deriv, ctx, x, ks, xs, substeps, hs, rows):
    """The loop of one control interval (module doc): ``substeps`` RK4 steps of ``hs`` s on the first
    ``rows`` rows of ``x`` (STATE_ROWS, n), in place, ``ks[0]`` holding the derivative at ``x`` on entry.

    ``deriv(ctx, xs, c, kprev, s, stage, out)`` writes the derivative at the stage state ``xs`` into
    ``out`` (``ks[i]``, shape (STATE_ROWS, n)); ``xs`` is ``x`` at a step's start (``c = 0``,
    ``kprev = ks[0]``), else ``x + c kprev`` (:func:`rk4_stage`, ``kprev = ks[i-1]``); ``s`` is the
    step, ``stage`` the stage's time within it (:data:`STAGE_START`, :data:`STAGE_MID`,
    :data:`STAGE_END`). ``ks``: shape (RK4_STAGES, STATE_ROWS, n); ``xs``: shape (STATE_ROWS, n).
    """
    for s in range(substeps):
        for i in range(RK4_STAGES):
            if i == 0:
                if s > 0:
                    deriv(ctx, x, 0.0, ks[0], s, STAGE_START, ks[0])
            else:
                c = rk4_stage(x, ks, i, hs, rows, xs)
                deriv(ctx, xs, c, ks[i - 1], s, RK4_STAGE_TIME[i], ks[i])
        rk4_combine(x, ks, hs, rows)


@numba_subset
def rk4_combine(x, ks, hs, rows):
    """The end of an RK4 step, in place: ``x += hs/6 (k1 + 2 k2 + 2 k3 + k4)`` on the first ``rows`` rows;
    with ``rows = 2`` (no flexible joints) the motor rows are then set to the link rows."""
    c_six = hs / 6.0
    n = x.shape[1]
    for r in range(rows):
        for j in range(n):
            x[r, j] = x[r, j] + c_six * (((ks[0, r, j] + 2.0 * ks[1, r, j]) + 2.0 * ks[2, r, j]) + ks[3, r, j])
    if rows == 2:
        for j in range(n):
            x[THETA, j] = x[Q, j]
            x[W, j] = x[V, j]


@numba_subset
def rigid_motor_rows(flexible, x):
    """On joints that are not flexible (``flexible[j] == 0``), set the motor rows to the link rows."""
    for j in range(x.shape[1]):
        if flexible[j] == 0.0:
            x[THETA, j] = x[Q, j]
            x[W, j] = x[V, j]


@numba_subset
def first_diverged(x, any_flex, max_speed):
    """The first joint (0-based) whose state is non-finite or whose ``|v|`` (and ``|w|`` with flexible
    joints) exceeds ``max_speed`` (rad/s), with that speed and whether its state is finite; joint ``-1``
    when none."""
    for j in range(x.shape[1]):
        if any_flex:
            sp = max(abs(x[V, j]), abs(x[W, j]))
            fin = (np.isfinite(x[Q, j]) and np.isfinite(x[V, j]) and np.isfinite(x[THETA, j])
                   and np.isfinite(x[W, j]))
            if np.isnan(x[V, j]) or np.isnan(x[W, j]):
                sp = np.nan
        else:
            sp = abs(x[V, j])
            fin = np.isfinite(x[Q, j]) and np.isfinite(x[V, j])
        if (not fin) or sp > max_speed:
            return j, sp, fin
    return -1, 0.0, True
