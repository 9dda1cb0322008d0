"""The compiled engine's driver: the whole closed loop as one Numba kernel.

:func:`closed_loop` is the sample loop of :func:`ladrc.simulation.simulate_reference`
around the same per-sample functions (registered from :mod:`ladrc._subset`): the
sensor (:func:`~ladrc.simulation.sensors.read_sensor` per channel and
:func:`~ladrc.simulation.sensors.blend`), the controller (its
registered ``sample`` function), the plant's right-hand side
(:mod:`ladrc.simulation.plant`), the RK4 interval and the divergence test
(:mod:`ladrc.simulation.integrate`). What is its own: the loop, the logging
into preallocated arrays, the tables that replace Python objects (reference,
disturbance, noise) and the rigid-body dynamics, its serial-chain ABA
(:mod:`.dynamics`) with the stage angles of RK4 taken from the interval's start
by the addition theorem. Its interface is the named structures of :mod:`.layout`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..controllers.ladrc import (MODEL, MODEL_GRAVITY, MODEL_NONE, SCHEDULED, Z1, Z2, Z3, ladrc_law, ladrc_observe,
                                 ladrc_sample, ladrc_schedule_b0, ladrc_total_disturbance)
from ..controllers.pid import pid_sample
from ..controllers.registry import LADRC_CODE
from ..simulation.integrate import (Q, RK4_STAGE_TIME, RK4_STAGES, STAGE_START, STATE_ROWS, THETA, V, W,
                                    first_diverged, rigid_motor_rows, rk4_combine, rk4_stage)
from ..simulation.plant import FLEXIBLE, joint_sensor_torque, link_torque, motor_acceleration
from ..simulation.sensors import (CHANNELS, FAST, LINK, MOTOR_LINK, MOTOR_TORQUE, SECOND, blend, read_sensor,
                                  true_channels)
from ._jit import JIT, register_marked
from ._unmanaged import unmanaged
from .dynamics import WS_COLS, aba_at_angles, crba, rnea, set_angles
from .layout import DIVERGED, OK
from .model import WS_COS, WS_SIN

register_marked()


@njit(**JIT)
def _stage_angles(cb, sb, c, vel, qs, ws):
    """cos and sin of ``qs = q + c vel`` into ``ws``, from those of ``q`` (``cb``, ``sb``) by the
    addition theorem with short series for the small increment (direct evaluation when it is large).

    The series are exact to below 1e-17 for ``|c vel| <= 0.25``; the result differs from
    ``cos(qs)``, ``sin(qs)`` by a few units in the last place (``qs`` itself is rounded).
    """
    for j in range(qs.shape[0]):  # the series for every joint (a loop with no call: it vectorizes on lanes)
        d = c * vel[j]
        d2 = d * d
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 * (1.0 / 362880.0
                                                                                   - d2 / 39916800.0)))))
        cm = d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0 - d2 * (1.0 / 3628800.0
                                                                                    - d2 / 479001600.0)))))
        ws[j, WS_COS] = cb[j] - (sb[j] * sd + cb[j] * cm)
        ws[j, WS_SIN] = sb[j] + (cb[j] * sd - sb[j] * cm)
    for j in range(qs.shape[0]):  # then direct evaluation where the increment is large
        if abs(c * vel[j]) > 0.25:
            ws[j, WS_COS] = np.cos(qs[j])
            ws[j, WS_SIN] = np.sin(qs[j])


@njit(inline="always", **JIT)
def _rhs(ctx, xs, c, kprev, k, s, stage, out):
    """The plant's right-hand side: the derivative at ``xs = x + c kprev`` into ``out`` (the stage angles
    from the step's start by :func:`_stage_angles`), at stage ``stage`` of RK4 step ``s`` of interval
    ``k``; ``tau_d`` from the disturbance table's row for that time."""
    chain, drives, eps, viscous_only, motor_side, any_flex, tau, dist, dist_const, samples, substeps, ws, lin, \
        cb, sb = ctx
    if stage == STAGE_START:
        set_angles(xs[Q], ws)
        for j in range(xs.shape[1]):
            cb[j] = ws[j, WS_COS]
            sb[j] = ws[j, WS_SIN]
    else:
        _stage_angles(cb, sb, c, kprev[Q], xs[Q], ws)
    if dist_const:
        row = 0
    elif s == 0 and stage == STAGE_START:
        row = k
    else:
        row = samples + 3 * (k * substeps + s) + stage
    link_torque(drives, eps, viscous_only, motor_side, xs[Q], xs[V], xs[THETA], xs[W], tau, dist[row], lin)
    aba_at_angles(chain, xs[V], lin, ws, out[V])
    for j in range(xs.shape[1]):
        out[Q, j] = xs[V, j]
    if any_flex:  # (without flexible joints the motor rows are not integrated: rows = 2)
        motor_acceleration(drives, eps, viscous_only, motor_side, xs[Q], xs[V], xs[THETA], xs[W], tau, out[V],
                           out[W])
        for j in range(xs.shape[1]):
            out[THETA, j] = xs[W, j]


@njit(**JIT)
def _interval(ctx, x, k, substeps, hs, rows, ks, xs):
    """One control interval (the loop of :mod:`ladrc.simulation.integrate`), ``ks[0]`` holding the
    sample's derivative."""
    for s in range(substeps):
        for i in range(RK4_STAGES):
            if i == 0:
                if s > 0:
                    _rhs(ctx, x, 0.0, ks[0], k, s, STAGE_START, ks[0])
            else:
                c = rk4_stage(x, ks, i, hs, rows, xs)
                _rhs(ctx, xs, c, ks[i - 1], k, s, RK4_STAGE_TIME[i], ks[i])
        rk4_combine(x, ks, hs, rows)


@njit(**JIT)
def _controller_sample(code, par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd):
    """The registered controller type ``code``'s sample function (:mod:`ladrc.controllers.registry`)."""
    if code == LADRC_CODE:
        ladrc_sample(par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd)
    else:
        pid_sample(par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd)


@njit(**JIT)
def _model_terms(mode, chain, q, v, viscous, zero, ws, k, D):
    """The nominal model's terms of a LADRC with a model (:meth:`ladrc.controllers.LADRC.model_terms`) at
    ``q`` (rad) and ``v`` (rad/s): ``k`` (N·m) and, with inverse dynamics, ``D`` (kg·m²)."""
    if mode == MODEL_GRAVITY:
        rnea(chain, q, zero, zero, ws, k)
    else:
        rnea(chain, q, v, zero, ws, k)
        crba(chain, q, ws, D)
    for j in range(q.shape[0]):
        k[j] = k[j] + viscous[j] * v[j]


@njit(**JIT)
def _keep_alive(a, b, c, d, e):
    """A use of the arrays whose borrowed views the loop works on (so they are freed only after it)."""
    return a.shape[0] + b.shape[0] + c.shape[0] + d.shape[0] + e.shape[0]


@njit(**JIT)
def closed_loop(plant, ctrl, sensor, inputs, run, logs):
    """Run the whole sampled-data simulation (the arguments are the structures of :mod:`.layout`).

    Returns
    -------
    (status, samples, joint, speed, finite) : :class:`.layout.Outcome`'s fields.
    """
    n = run.x0.shape[1]
    samples = run.steps + 1
    h = run.h
    dec = run.decimate
    # Borrowed views (see ._unmanaged): the originals stay referenced until the end (keep_alive).
    chain = unmanaged(plant.chain)
    drives = unmanaged(plant.drives)
    dist = unmanaged(inputs.dist)
    scratch_ = np.zeros((2, STATE_ROWS, n))
    sc = unmanaged(scratch_)
    x = sc[0]
    xs = sc[1]
    ks_ = np.zeros((RK4_STAGES, STATE_ROWS, n))
    ks = unmanaged(ks_)
    k1 = ks[0]
    vec_ = np.zeros((4, n))
    vec = unmanaged(vec_)
    lin = vec[0]
    cb = vec[1]
    sb = vec[2]
    y = vec[3]
    ws_ = np.zeros((n, WS_COLS))
    ws = unmanaged(ws_)
    for r in range(STATE_ROWS):
        for j in range(n):
            x[r, j] = run.x0[r, j]
    tau = unmanaged(ctrl.tau)
    tau_cmd = unmanaged(ctrl.tau_cmd)
    par = unmanaged(ctrl.params)
    limits = unmanaged(ctrl.limits)
    state = unmanaged(ctrl.state)
    for j in range(n):
        tau[j] = 0.0  # the drive starts unpowered (as after reset)
        for r in range(state.shape[0]):
            state[r, j] = ctrl.state0[r, j]
    has_model = ctrl.code == LADRC_CODE and par[MODEL, 0] != MODEL_NONE
    scheduled = ctrl.code == LADRC_CODE and par[SCHEDULED, 0] != 0.0
    modeled = has_model or scheduled
    sched_ = np.zeros((n + 1, n))
    kmod_ = np.zeros((2, n))
    kmod = unmanaged(kmod_)
    zero = kmod[1]
    Dm_ = np.zeros((n, n))
    ws_nom_ = np.zeros((n, WS_COLS))
    ref_tab = unmanaged(inputs.ref)
    noise_tab = unmanaged(sensor.noise)
    log_qref = unmanaged(logs.q_ref)
    log_q = unmanaged(logs.q)
    log_v = unmanaged(logs.v)
    log_tau = unmanaged(logs.tau)
    log_z = unmanaged(logs.z)
    log_f = unmanaged(logs.f)
    log_cmd = unmanaged(logs.tau_cmd)
    log_th = unmanaged(logs.theta)
    log_ts = unmanaged(logs.tau_sensor)
    meas = Q if sensor.measure == LINK else THETA
    chans = 2 if sensor.measure == MOTOR_LINK or sensor.measure == MOTOR_TORQUE else 1
    sens_ = np.zeros((3 * CHANNELS + 1, n))  # true channels, readings, low-pass state
    sens = unmanaged(sens_)
    chan = sens[0:CHANNELS]
    m = sens[CHANNELS:2 * CHANNELS]
    p = sens[2 * CHANNELS]
    for j in range(n):
        p[j] = sensor.p0[j]
    true_channels(sensor.measure, drives, x, chan)
    buf_ = np.empty((CHANNELS, sensor.delay + 1, n))
    buf = unmanaged(buf_)
    for c in range(CHANNELS):
        for i in range(sensor.delay + 1):
            for j in range(n):
                buf[c, i, j] = chan[c, j]
    kbuf = 0
    noisy = noise_tab.shape[0] > 0
    ctx = (chain, drives, plant.eps, plant.viscous_only, plant.motor_side, plant.any_flex, tau, dist,
           inputs.dist_const, samples, run.substeps, ws, lin, cb, sb)
    hs = h / run.substeps
    rows = 4 if plant.any_flex else 2
    observer = ctrl.code == LADRC_CODE
    started = False
    outcome = (OK, samples, 0, 0.0, True)  # unless a sample diverges: (status, samples, joint, speed, finite)
    for k in range(samples):
        true_channels(sensor.measure, drives, x, chan)
        noise = noise_tab[k, FAST] if noisy else y
        kb = read_sensor(buf[FAST], kbuf, chan[FAST], sensor.q_step, sensor.noise_std, noise, m[FAST])
        if chans == 2:
            noise = noise_tab[k, SECOND] if noisy else y
            read_sensor(buf[SECOND], kbuf, chan[SECOND], sensor.second_step, sensor.second_noise_std, noise,
                        m[SECOND])
        kbuf = kb
        blend(sensor.measure, m, drives, sensor.a, p, y)
        ref = ref_tab[k]
        if modeled:
            ladrc_observe(par, h, state, started, y)
            if scheduled:
                crba(ctrl.nominal, y, ws_nom_, Dm_)
                ladrc_schedule_b0(par, h, Dm_, sched_)
            if has_model:
                _model_terms(par[MODEL, 0], ctrl.nominal, y, state[Z2], ctrl.nominal_viscous, zero, ws_nom_,
                             kmod[0], Dm_)
            ladrc_law(par, limits, ctrl.limited, h, state, ref[0], ref[1], ref[2], kmod[0], Dm_, tau, tau_cmd)
        else:
            _controller_sample(ctrl.code, par, limits, ctrl.limited, h, state, started, y, ref[0], ref[1], ref[2],
                               tau, tau_cmd)
        started = True
        _rhs(ctx, x, 0.0, k1, k, 0, STAGE_START, k1)
        if k % dec == 0:
            i = k // dec
            for j in range(n):
                log_qref[i, j] = ref[0, j]
                log_q[i, j] = x[Q, j]
                log_v[i, j] = x[V, j]
                log_tau[i, j] = tau[j]
            if ctrl.limited:
                for j in range(n):
                    log_cmd[i, j] = tau_cmd[j]
            if plant.any_flex:
                for j in range(n):
                    log_th[i, j] = x[THETA, j]
                joint_sensor_torque(drives, plant.eps, plant.viscous_only, plant.motor_side, x[Q], x[V], x[THETA],
                                    x[W], tau, k1[V], log_ts[i])
            if observer:
                for j in range(n):
                    log_z[i, 0, j] = state[Z1, j]
                    log_z[i, 1, j] = state[Z2, j]
                    log_z[i, 2, j] = state[Z3, j]
                ladrc_total_disturbance(par, k1[W] if meas == THETA else k1[V], tau, state, log_f[i])
            if has_model:
                for j in range(n):
                    logs.tau_model[i, j] = kmod[0, j]
        if k == run.steps:
            break
        _interval(ctx, x, k, run.substeps, hs, rows, ks, xs)
        if plant.any_flex:
            rigid_motor_rows(drives[FLEXIBLE], x)
        jd, sp, fin = first_diverged(x, plant.any_flex, run.max_speed)
        if jd >= 0:
            outcome = (DIVERGED, k + 1, jd + 1, sp, fin)
            break
    _keep_alive(plant.chain, plant.drives, inputs.dist, ws_, scratch_)
    _keep_alive(vec_, buf_, ks_, ctrl.state, ctrl.params)
    _keep_alive(sens_, sensor.p0, buf_, sens_, buf_)
    _keep_alive(ctrl.tau, ctrl.tau_cmd, ctrl.limits, inputs.ref, sensor.noise)
    _keep_alive(logs.q_ref, logs.q, logs.v, logs.tau, logs.f)
    _keep_alive(logs.z, logs.tau_cmd, logs.theta, logs.tau_sensor, logs.q)
    for j in range(n):
        ctrl.tau_model[j] = kmod[0, j]
    _keep_alive(kmod_, kmod_, kmod_, kmod_, kmod_)
    return outcome
