"""The batch kernel: :data:`~.layout.LANES` samples of a study advanced together in one compiled loop.

:func:`closed_loop_lanes` is :func:`.kernel.closed_loop` with every per-joint array holding the
``LANES`` samples' values as its innermost, contiguous axis: a row of ``n`` joints becomes
``n · LANES`` entries, joint ``j`` of lane ``l`` at ``j · LANES + l`` (:mod:`.lanes_pack` builds these
arrays from the single-run arguments and takes the logs apart again). The per-sample functions of the
sensor, the controllers (the registered type's declared sample, through the dispatch generated from
the registry, :mod:`.dispatch`), the plant's friction and drives, RK4 and the divergence test loop over the
entries of such rows as they loop over the joints of one sample, so they are called as they are (one
definition), and so is the plant's right-hand side (:func:`~ladrc.simulation.plant.plant_derivative`,
inlined as :func:`.kernel._rhs`) with the lane version of the rigid-body dynamics as its ``forward``; the
rigid-body dynamics and the RK4 stage angles are lane versions generated from the single-run source
(:mod:`.lanes`).
Each lane's arithmetic is then the single run's, operation for operation: lane ``l``'s rows equal the
single run of sample ``l`` (``tests/test_lanes.py``).

Each lane keeps its own divergence: the first interval at whose end its state leaves its bounds is
recorded in ``status[l]`` (the fields of :class:`.layout.Outcome`); from then on the lane is reset to
its initial state and controller state and carried along without being looked at (its rows after the
divergence are not part of its result). The loop ends when every lane has diverged or at the last
sample. What a lane cannot have on its own: the controller type and law (``model = "none"``, no
scheduled ``b0``), the sample time, duration and substeps, the sensor's constants, the friction
options and the flags (checked by :func:`.lanes_pack.pack`).

A study needs each run's metrics, not its rows: with a ``sums`` array of :data:`SUMS_ROWS` rows the
kernel accumulates, at every logged row, what :func:`~ladrc.analysis.compute_metrics` sums over the
rows (the squared error and torque, the trapezoids of ``|e|``, the tail's ``|e|``, the largest
``|e|`` and ``|tau|``), each in NumPy's order for a reduction over the rows of a table of two or more
columns (row after row, from the first), so that :func:`.lanes_pack.sums_metrics` gives the metrics
bit for bit; the ``q_ref``, ``q`` and ``tau`` logs may then have no rows.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..simulation.integrate import (Q, RK4_STAGES, STAGE_START, STATE_ROWS, THETA, V, W, first_diverged,
                                    rigid_motor_rows)
from ..simulation.plant import FLEXIBLE, joint_sensor_torque
from ..simulation.sensors import CHANNELS, FAST, LINK, MOTOR_LINK, MOTOR_TORQUE, SECOND, blend, read_sensor, true_channels
from ._jit import JIT, register_marked
from .kernel import _rhs, rk4_steps_inlined, stage_row
from .dispatch import dispatch_module
from ._lanes_generated import ABA_AT_ANGLES_REGS, _stage_angles_lanes, aba_at_angles_lanes, set_angles_lanes
from .layout import DIVERGED, LANES, OK
from .model import WS_COLS, WS_COS, WS_SIN

register_marked()  # (the per-sample functions above, compiled where this kernel calls them)
#: The controller step, generated from the registry (:mod:`.dispatch`), as the single-run kernel's.
_DISPATCH = dispatch_module()
controller_sample, total_disturbance, z_rows = _DISPATCH.controller_sample, _DISPATCH.total_disturbance, \
    _DISPATCH.z_rows

#: Columns of the kernel's ``status`` array (one row per lane): :class:`.layout.Outcome`'s fields.
STATUS, SAMPLES, JOINT, SPEED, FINITE, STATUS_COLS = range(6)
#: Rows of the kernel's ``sums`` array (one column per lane entry, ``n · LANES``): Σ e², Σ tau²,
#: max |e|, max |tau|, Σ of the trapezoids ``Δt (|e_i| + |e_(i-1)|) / 2``, Σ |e| over the rows from
#: ``tail_from`` on, and the previous row's |e|.
SUM_E2, SUM_TAU2, MAX_E, MAX_TAU, SUM_IAE, SUM_TAIL, PREV_AE, SUMS_ROWS = range(8)


@njit(**JIT)
def _accumulate(sums, i, t, t_prev, tail_from, ref, q, tau):
    """Add logged row ``i`` (time ``t``, s; the previous row's ``t_prev``) to ``sums`` (see
    :data:`SUMS_ROWS`): ``e = ref − q`` and ``tau`` (shape (n · LANES,))."""
    for e in range(q.shape[0]):
        err = ref[e] - q[e]
        ae = abs(err)
        tq = tau[e]
        at = abs(tq)
        if i == 0:
            sums[SUM_E2, e] = err * err
            sums[SUM_TAU2, e] = tq * tq
            sums[MAX_E, e] = ae
            sums[MAX_TAU, e] = at
            sums[SUM_IAE, e] = 0.0
            sums[SUM_TAIL, e] = 0.0
        else:
            sums[SUM_E2, e] += err * err
            sums[SUM_TAU2, e] += tq * tq
            if ae > sums[MAX_E, e] or ae != ae:  # (NaN wins, as in np.max)
                sums[MAX_E, e] = ae
            if at > sums[MAX_TAU, e] or at != at:
                sums[MAX_TAU, e] = at
            trap = (t - t_prev) * (ae + sums[PREV_AE, e]) / 2.0
            sums[SUM_IAE, e] = trap if i == 1 else sums[SUM_IAE, e] + trap
        if i >= tail_from:
            sums[SUM_TAIL, e] = ae if i == tail_from else sums[SUM_TAIL, e] + ae
        sums[PREV_AE, e] = ae


@njit(**JIT)
def _lane_row(table, row, out):
    """Row ``row`` of a table shared by the lanes (last axis ``n``) or held per lane (``n · LANES``), into
    ``out`` (``n · LANES``)."""
    src = table[row]
    if src.shape[-1] == out.shape[0]:
        for e in range(out.shape[0]):
            out[e] = src[e]
    else:
        for j in range(src.shape[-1]):
            for lane in range(LANES):
                out[j * LANES + lane] = src[j]


@njit(inline="always", **JIT)
def _aba_lanes_forward(fctx, q, v, lin, out):
    """The ``forward`` of :func:`~ladrc.simulation.plant.plant_derivative` in the batch kernel: the lane
    version of the serial-chain ABA at the angles already in the workspace; ``fctx``: ``(chain, ws, regs)``."""
    chain, ws, regs = fctx
    aba_at_angles_lanes(chain, v, lin, ws, out, regs)


@njit(**JIT)
def _stage_derivative(ctx, xs, c, kprev, s, stage, out):
    """The batch kernel's ``deriv`` of :func:`~ladrc.simulation.integrate.rk4_steps`: the derivative at
    stage ``stage`` of RK4 step ``s`` of interval ``k`` into ``out``: the stage's angles (those of
    ``xs[Q]`` at the step's start, kept in ``cb``, ``sb``; after them by the addition theorem from the
    previous stage's ``kprev[Q]`` and ``c``, :func:`.kernel._stage_angles`), its row of the disturbance
    table, and the plant's right-hand side (:func:`.kernel._rhs`, its generated lane version). ``ctx``:
    ``(plant, tau, dist, dist_const, samples, substeps, ws, regs, lin, dist_row, cb, sb, k)``."""
    plant, tau, dist, dist_const, samples, substeps, ws, regs, lin, dist_row, cb, sb, k = ctx
    if stage == STAGE_START:
        set_angles_lanes(xs[Q], ws, regs)
        nj = xs.shape[1] // LANES
        for j in range(nj):
            for lane in range(LANES):
                cb[j * LANES + lane] = ws[(j * WS_COLS + WS_COS) * LANES + lane]
                sb[j * LANES + lane] = ws[(j * WS_COLS + WS_SIN) * LANES + lane]
    else:
        _stage_angles_lanes(cb, sb, c, kprev[Q], xs[Q], ws, regs)
    _lane_row(dist, 0 if dist_const else stage_row(samples, substeps, k, s, stage), dist_row)
    _rhs(_aba_lanes_forward, (plant.chain, ws, regs), (plant.eps, plant.viscous_only, plant.motor_side,
         plant.any_flex), plant.drives, tau, dist_row, xs[Q], xs[V], xs[THETA], xs[W], lin, out[Q], out[V],
         out[THETA], out[W])


@njit(**JIT)
def _reset_lane(lane, x, x0, state, state0, tau):
    """Put lane ``lane`` back to its initial plant and controller state (after its divergence)."""
    for j in range(x.shape[1] // LANES):
        e = j * LANES + lane
        for r in range(x.shape[0]):
            x[r, e] = x0[r, e]
        for r in range(state.shape[0]):
            state[r, e] = state0[r, e]
        tau[e] = 0.0


@njit(**JIT)
def closed_loop_lanes(plant, ctrl, sensor, inputs, run, logs, status, sums, tail_from):
    """Run :data:`~.layout.LANES` sampled-data simulations at once (the arguments are the structures of
    :mod:`.layout` in lane layout, :func:`.lanes_pack.pack`; ``status``: shape (LANES, STATUS_COLS), out;
    ``sums``: shape (SUMS_ROWS, n · LANES) to accumulate the metrics' sums in, or (0, n · LANES) for
    none; ``tail_from``: the first logged row of the steady-state tail).

    Returns
    -------
    int
        The samples simulated by the longest-lived lane.
    """
    nl = run.x0.shape[1]
    samples = run.steps + 1
    h = run.h
    dec = run.decimate
    x = np.zeros((STATE_ROWS, nl))
    xs = np.zeros((STATE_ROWS, nl))
    ks = np.zeros((RK4_STAGES, STATE_ROWS, nl))
    k1 = ks[0]
    vec = np.zeros((8, nl))
    lin = vec[0]
    cb = vec[1]
    sb = vec[2]
    y = vec[3]
    dist_row = vec[4]
    ws = np.zeros(nl * WS_COLS)
    regs = np.zeros(ABA_AT_ANGLES_REGS * LANES)
    refb = np.zeros((3, nl))
    noiseb = np.zeros((CHANNELS, nl))
    for r in range(STATE_ROWS):
        for e in range(nl):
            x[r, e] = run.x0[r, e]
    tau = ctrl.tau
    tau_cmd = ctrl.tau_cmd
    par = ctrl.params
    state = ctrl.state
    for e in range(nl):
        tau[e] = 0.0
        for r in range(state.shape[0]):
            state[r, e] = ctrl.state0[r, e]
    meas = Q if sensor.measure == LINK else THETA
    code = ctrl.code
    z1, z2, z3 = z_rows(code)
    chans = 2 if sensor.measure == MOTOR_LINK or sensor.measure == MOTOR_TORQUE else 1
    sens = np.zeros((3 * CHANNELS + 1, nl))
    chan = sens[0:CHANNELS]
    m = sens[CHANNELS:2 * CHANNELS]
    p = sens[2 * CHANNELS]
    for e in range(nl):
        p[e] = sensor.p0[e]
    true_channels(sensor.measure, plant.drives, x, chan)
    buf = np.empty((CHANNELS, sensor.delay + 1, nl))
    for c in range(CHANNELS):
        for i in range(sensor.delay + 1):
            for e in range(nl):
                buf[c, i, e] = chan[c, e]
    kbuf = 0
    noisy = sensor.noise.shape[0] > 0
    hs = h / run.substeps
    rows = 4 if plant.any_flex else 2
    live = np.ones(LANES, dtype=np.bool_)
    alive = LANES
    for lane in range(LANES):
        status[lane, STATUS] = OK
        status[lane, SAMPLES] = samples
        status[lane, JOINT] = 0.0
        status[lane, SPEED] = 0.0
        status[lane, FINITE] = 1.0
    started = False
    last = samples
    t_prev = 0.0
    for k in range(samples):
        true_channels(sensor.measure, plant.drives, x, chan)
        if noisy:
            _lane_row(sensor.noise[:, FAST], k, noiseb[FAST])
            if chans == 2:
                _lane_row(sensor.noise[:, SECOND], k, noiseb[SECOND])
        kb = read_sensor(buf[FAST], kbuf, chan[FAST], sensor.q_step, sensor.noise_std, noiseb[FAST], m[FAST])
        if chans == 2:
            read_sensor(buf[SECOND], kbuf, chan[SECOND], sensor.second_step, sensor.second_noise_std, noiseb[SECOND],
                        m[SECOND])
        kbuf = kb
        blend(sensor.measure, m, plant.drives, sensor.a, p, y)
        for r in range(3):
            _lane_row(inputs.ref[:, r], k, refb[r])
        # the registered type's declared sample (no nominal model: checked by pack)
        controller_sample(code, par, ctrl.limits, ctrl.limited, h, state, started, y, refb[0], refb[1], refb[2], tau,
                          tau_cmd)
        started = True
        deriv_ctx = (plant, tau, inputs.dist, inputs.dist_const, samples, run.substeps, ws, regs, lin, dist_row, cb, sb,
                     k)
        _stage_derivative(deriv_ctx, x, 0.0, k1, 0, STAGE_START, k1)
        if k % dec == 0:  # every field with rows (one with none is not logged)
            i = k // dec
            if sums.shape[0] > 0:
                t_row = float(k) * h  # the result's t: np.arange(0, rows, decimate) * h
                _accumulate(sums, i, t_row, t_prev, tail_from, refb[0], x[Q], tau)
                t_prev = t_row
            if logs.q.shape[0] > 0:
                for e in range(nl):
                    logs.q_ref[i, e] = refb[0, e]
                    logs.q[i, e] = x[Q, e]
                    logs.tau[i, e] = tau[e]
            if logs.v.shape[0] > 0:
                for e in range(nl):
                    logs.v[i, e] = x[V, e]
            if logs.tau_cmd.shape[0] > 0:
                for e in range(nl):
                    logs.tau_cmd[i, e] = tau_cmd[e]
            if logs.theta.shape[0] > 0:
                for e in range(nl):
                    logs.theta[i, e] = x[THETA, e]
            if logs.tau_sensor.shape[0] > 0:
                joint_sensor_torque(plant.drives, plant.eps, plant.viscous_only, plant.motor_side, x[Q], x[V],
                                    x[THETA], x[W], tau, k1[V], logs.tau_sensor[i])
            if logs.z.shape[0] > 0:
                for e in range(nl):
                    logs.z[i, 0, e] = state[z1, e]
                    logs.z[i, 1, e] = state[z2, e]
                    logs.z[i, 2, e] = state[z3, e]
            if logs.f.shape[0] > 0:
                total_disturbance(code, par, k1[W] if meas == THETA else k1[V], tau, state, logs.f[i])
        if k == run.steps:
            break
        rk4_steps_inlined(_stage_derivative, deriv_ctx, x, ks, xs, run.substeps, hs, rows)
        if plant.any_flex:
            rigid_motor_rows(plant.drives[FLEXIBLE], x)
        for lane in range(LANES):
            if live[lane]:
                jd, sp, fin = first_diverged(x[:, lane::LANES], plant.any_flex, run.max_speed)
                if jd >= 0:
                    status[lane, STATUS] = DIVERGED
                    status[lane, SAMPLES] = k + 1
                    status[lane, JOINT] = jd + 1
                    status[lane, SPEED] = sp
                    status[lane, FINITE] = 1.0 if fin else 0.0
                    live[lane] = False
                    alive -= 1
                    _reset_lane(lane, x, run.x0, state, ctrl.state0, tau)
        if alive == 0:
            last = k + 1
            break
    return last
