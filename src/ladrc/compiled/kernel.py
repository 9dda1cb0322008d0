"""The compiled engine's driver: the whole closed loop as one Numba kernel.

:func:`closed_loop` is the sample loop of :func:`ladrc.simulation.simulate_reference`
around the same per-sample functions (registered from :mod:`ladrc._subset`): the
sensor (:func:`~ladrc.simulation.sensors.read_sensor` per channel and
:func:`~ladrc.simulation.sensors.blend`), the controller (the registered type's
declared step, through the dispatch generated from the registry, :mod:`.dispatch`:
its ``sample``, or :func:`.model_step.model_step` over its declared stages for a
controller that carries its nominal model), the plant's right-hand side (:mod:`ladrc.simulation.plant`), the
RK4 loop of an interval and the divergence test (:mod:`ladrc.simulation.integrate`: the
reference engine's :func:`~ladrc.simulation.integrate.rk4_steps`, given this kernel's
derivative at a stage, :func:`_stage_derivative`). What is its own: the loop, the
logging into preallocated arrays, the tables that replace Python objects (reference,
disturbance, noise) and the rigid-body dynamics, its serial-chain ABA (:mod:`.dynamics`)
with the stage angles of RK4 taken from the interval's start by the addition theorem.
Its interface is the named structures of :mod:`.layout`.

Speed: every array the loop touches is a borrowed view (:mod:`._unmanaged`), of an
argument or of the one scratch allocation; every row it passes on is such a view made
once before the loop, and the rows it needs from the tables (reference, disturbance,
noise) are copied into some, element by element (a row sliced inside the loop costs
two reference-count calls each time). The stage derivative, with the right-hand side,
is inlined at its three sites (the sample's, and the step's start and the stage loop
of :func:`~ladrc.simulation.integrate.rk4_steps`, itself inlined): Numba passes an
array as its separate fields, so a call with many arrays costs more than the work it
does. The stage angles are a call (inlined at three sites they took 2 s more to compile
and ran no faster).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..simulation.integrate import (Q, RK4_STAGES, STAGE_START, STATE_ROWS, THETA, V, W, first_diverged,
                                    rigid_motor_rows, rk4_steps)
from ..simulation.plant import FLEXIBLE, joint_sensor_torque, plant_derivative
from ..simulation.sensors import (CHANNELS, FAST, LINK, MOTOR_LINK, MOTOR_TORQUE, SECOND, blend, read_sensor,
                                  true_channels)
from ._jit import INLINE, JIT, register_marked
from ._unmanaged import unmanaged
from .dispatch import dispatch_module
from .dynamics import WS_COLS, aba_at_angles, set_angles
from .layout import DIVERGED, OK
from .model import WS_COS, WS_Q, WS_SIN

register_marked()
#: The RK4 loop of a control interval (:func:`~ladrc.simulation.integrate.rk4_steps`, the reference
#: engine's), compiled inlined where a kernel calls it (Numba's untyped-IR inlining): the ``deriv`` a kernel
#: passes it is then a call of that global function, inlined in turn if it is marked so. (Passed as a value
#: into a compiled function, an ``njit`` function would make the kernel uncacheable: a dynamic global.)
rk4_steps_inlined = njit(**INLINE)(rk4_steps)
#: The controller step, generated from the registry (:mod:`.dispatch`): the type's declared ``sample``, its
#: model-aware step, ``total_disturbance`` and the rows it logs as ``z``, each chosen by the type's code.
_DISPATCH = dispatch_module()
controller_sample, model_step = _DISPATCH.controller_sample, _DISPATCH.model_step
total_disturbance, z_rows = _DISPATCH.total_disturbance, _DISPATCH.z_rows


@njit(**JIT)
def _stage_angles(cb, sb, c, vel, qs, ws):
    """cos and sin of ``qs = q + c vel`` into ``ws``, from those of ``q`` (``cb``, ``sb``) by the
    addition theorem with short series for the small increment (direct evaluation when it is large),
    and ``qs`` itself (a prismatic joint's displacement).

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
        ws[j, WS_Q] = qs[j]
    for j in range(qs.shape[0]):  # then direct evaluation where the increment is large
        if abs(c * vel[j]) > 0.25:
            ws[j, WS_COS] = np.cos(qs[j])
            ws[j, WS_SIN] = np.sin(qs[j])


#: The plant's right-hand side (:func:`~ladrc.simulation.plant.plant_derivative`, the reference engine's:
#: link torque, forward dynamics, motor acceleration), inlined at its sites, its ``forward`` the serial-chain
#: ABA (:func:`_aba_forward`; the batch kernel passes the ABA's lane version).
_rhs = njit(inline="always", **JIT)(plant_derivative)


@njit(inline="always", **JIT)
def _aba_forward(fctx, q, v, lin, out):
    """The ``forward`` of :func:`~ladrc.simulation.plant.plant_derivative` in the single-run kernel: the
    serial-chain ABA at the angles already in the workspace (:func:`.dynamics.aba_at_angles`); ``fctx``:
    ``(chain, ws)``."""
    chain, ws = fctx
    aba_at_angles(chain, v, lin, ws, out)


@njit(inline="always", **JIT)
def stage_row(samples, substeps, k, s, stage):
    """The row of a kernel's disturbance table (:func:`.simulate.prepare`) at stage ``stage`` of RK4 step
    ``s`` of interval ``k``: the sample's row ``k`` at the interval's start, else ``samples + 3 (k substeps
    + s) + stage`` (``samples`` rows of samples first, then three per step: its start, middle and end)."""
    if s == 0 and stage == STAGE_START:
        return k
    return samples + 3 * (k * substeps + s) + stage


@njit(inline="always", **JIT)
def _stage_derivative(ctx, xs, c, kprev, s, stage, out):
    """The single-run kernel's ``deriv`` of :func:`~ladrc.simulation.integrate.rk4_steps`: the derivative
    at stage ``stage`` of RK4 step ``s`` of interval ``k`` into ``out``: the stage's angles (those of
    ``xs[Q]`` at the step's start, kept in ``cb``, ``sb``; after them by the addition theorem from the
    previous stage's ``kprev[Q]`` and ``c``, :func:`_stage_angles`), its row of the disturbance table into
    ``tau_d``, and the plant's right-hand side (:func:`_rhs`). ``ctx``: ``(opts, chain, drives, tau, tau_d,
    dist, dist_const, samples, substeps, ws, lin, cb, sb, k)``."""
    opts, chain, drives, tau, tau_d, dist, dist_const, samples, substeps, ws, lin, cb, sb, k = ctx
    xq = xs[Q]
    if stage == STAGE_START:
        set_angles(xq, ws)
        for j in range(xq.shape[0]):
            cb[j] = ws[j, WS_COS]
            sb[j] = ws[j, WS_SIN]
    else:
        _stage_angles(cb, sb, c, kprev[Q], xq, ws)
    if not dist_const:
        row = stage_row(samples, substeps, k, s, stage)
        for j in range(xq.shape[0]):
            tau_d[j] = dist[row, j]
    _rhs(_aba_forward, (chain, ws), opts, drives, tau, tau_d, xq, xs[V], xs[THETA], xs[W], lin, out[Q], out[V],
         out[THETA], out[W])


@njit(**JIT)
def _keep_alive(a):
    """A use of ``a``, so that it is freed only after the borrowed views of it are no longer used."""
    return a.shape[0]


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
    hs = h / run.substeps
    rows = 4 if plant.any_flex else 2
    opts = (plant.eps, plant.viscous_only, plant.motor_side, plant.any_flex)
    # Borrowed views of the arguments (they outlive the call) ...
    chain, drives, nominal = unmanaged(plant.chain), unmanaged(plant.drives), unmanaged(ctrl.nominal)
    par, limits, state = unmanaged(ctrl.params), unmanaged(ctrl.limits), unmanaged(ctrl.state)
    tau, tau_cmd, viscous = unmanaged(ctrl.tau), unmanaged(ctrl.tau_cmd), unmanaged(ctrl.nominal_viscous)
    ref_tab, dist, noise_tab = unmanaged(inputs.ref), unmanaged(inputs.dist), unmanaged(sensor.noise)
    log_qref, log_q, log_v, log_tau = unmanaged(logs.q_ref), unmanaged(logs.q), unmanaged(logs.v), unmanaged(logs.tau)
    log_z, log_f, log_cmd = unmanaged(logs.z), unmanaged(logs.f), unmanaged(logs.tau_cmd)
    log_th, log_ts, log_model = unmanaged(logs.theta), unmanaged(logs.tau_sensor), unmanaged(logs.tau_model)
    # ... and of one scratch allocation (kept alive to the end): the state x, a stage's state xs, the
    # stages' derivatives ks, the workspaces of the ABA and of the nominal model, the vectors (among them
    # the sample's rows of the tables and of two logs), the sensor's true channels, readings, noise and
    # delay lines.
    slots = sensor.delay + 1
    mem = np.zeros(((RK4_STAGES + 2) * STATE_ROWS + 2 * WS_COLS + 2 * n + 14 + CHANNELS * (slots + 3), n))
    w = unmanaged(mem)
    x, xs = w[0:STATE_ROWS], w[STATE_ROWS:2 * STATE_ROWS]
    o = 2 * STATE_ROWS
    ks = w[o:o + RK4_STAGES * STATE_ROWS].reshape((RK4_STAGES, STATE_ROWS, n))
    o += RK4_STAGES * STATE_ROWS
    ws, ws_nom = w[o:o + WS_COLS].reshape((n, WS_COLS)), w[o + WS_COLS:o + 2 * WS_COLS].reshape((n, WS_COLS))
    o += 2 * WS_COLS
    sched, Dm = w[o:o + n + 1], w[o + n + 1:o + 2 * n + 1]
    o += 2 * n + 1
    lin, cb, sb, y, kmod, zero, p = w[o], w[o + 1], w[o + 2], w[o + 3], w[o + 4], w[o + 5], w[o + 6]
    q_ref, v_ref, a_ref, tau_d, f, tau_j = w[o + 7], w[o + 8], w[o + 9], w[o + 10], w[o + 11], w[o + 12]
    o += 13
    chan, m, noise = w[o:o + CHANNELS], w[o + CHANNELS:o + 2 * CHANNELS], w[o + 2 * CHANNELS:o + 3 * CHANNELS]
    buf = w[o + 3 * CHANNELS:o + CHANNELS * (slots + 3)].reshape((CHANNELS, slots, n))
    xq, xv, xth, xw = x[Q], x[V], x[THETA], x[W]
    k1 = ks[0]
    k1v, k1w = k1[V], k1[W]
    acc_meas = k1v if sensor.measure == LINK else k1w  # the measured coordinate's acceleration
    buf_fast, buf_second, chan_fast, chan_second, m_fast, m_second = buf[FAST], buf[SECOND], chan[FAST], \
        chan[SECOND], m[FAST], m[SECOND]
    noise_fast, noise_second = noise[FAST], noise[SECOND]
    for j in range(n):
        for r in range(STATE_ROWS):
            x[r, j] = run.x0[r, j]
        for r in range(state.shape[0]):
            state[r, j] = ctrl.state0[r, j]
        tau[j] = 0.0  # the drive starts unpowered (as after reset)
        p[j] = sensor.p0[j]  # the low-pass state
        tau_d[j] = dist[0, j]  # (the disturbance, if constant)
    code = ctrl.code
    with_model = nominal.shape[0] > 1  # the controller carries its nominal model: the model-aware step
    z1, z2, z3 = z_rows(code)
    log_obs, log_dist, log_mod = log_z.shape[0] > 0, log_f.shape[0] > 0, log_model.shape[0] > 0
    chans = 2 if sensor.measure == MOTOR_LINK or sensor.measure == MOTOR_TORQUE else 1
    true_channels(sensor.measure, drives, x, chan)
    for c in range(CHANNELS):  # the delay lines hold the initial state
        for i in range(slots):
            for j in range(n):
                buf[c, i, j] = chan[c, j]
    kbuf = 0
    noisy = noise_tab.shape[0] > 0
    started = False
    outcome = (OK, samples, 0, 0.0, True)  # unless a sample diverges: (status, samples, joint, speed, finite)
    for k in range(samples):
        # --- the sample's rows of the tables; the sensor
        for j in range(n):
            q_ref[j], v_ref[j], a_ref[j] = ref_tab[k, 0, j], ref_tab[k, 1, j], ref_tab[k, 2, j]
            for c in range(chans if noisy else 0):
                noise[c, j] = noise_tab[k, c, j]
        true_channels(sensor.measure, drives, x, chan)
        kb = read_sensor(buf_fast, kbuf, chan_fast, sensor.q_step, sensor.noise_std, noise_fast, m_fast)
        if chans == 2:
            read_sensor(buf_second, kbuf, chan_second, sensor.second_step, sensor.second_noise_std, noise_second,
                        m_second)
        kbuf = kb
        blend(sensor.measure, m, drives, sensor.a, p, y)
        # --- controller (the registered type's step, :mod:`.dispatch`)
        if with_model:
            model_step(code, par, limits, ctrl.limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd,
                       nominal, viscous, kmod, ws_nom, Dm, sched, zero)
        else:
            controller_sample(code, par, limits, ctrl.limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd)
        started = True
        # --- the plant: the derivative at the sample, the log, then RK4 over the interval with the torque held
        deriv_ctx = (opts, chain, drives, tau, tau_d, dist, inputs.dist_const, samples, run.substeps, ws, lin, cb, sb,
                     k)
        _stage_derivative(deriv_ctx, x, 0.0, k1, 0, STAGE_START, k1)
        if k % run.decimate == 0:
            i = k // run.decimate
            if plant.any_flex:
                joint_sensor_torque(drives, plant.eps, plant.viscous_only, plant.motor_side, xq, xv, xth, xw, tau,
                                    k1v, tau_j)
            if log_dist:
                total_disturbance(code, par, acc_meas, tau, state, f)
            for j in range(n):
                log_qref[i, j] = q_ref[j]
                log_q[i, j] = xq[j]
                log_v[i, j] = xv[j]
                log_tau[i, j] = tau[j]
                if ctrl.limited:
                    log_cmd[i, j] = tau_cmd[j]
                if plant.any_flex:
                    log_th[i, j] = xth[j]
                    log_ts[i, j] = tau_j[j]
                if log_obs:
                    log_z[i, 0, j] = state[z1, j]
                    log_z[i, 1, j] = state[z2, j]
                    log_z[i, 2, j] = state[z3, j]
                if log_dist:
                    log_f[i, j] = f[j]
                if log_mod:
                    log_model[i, j] = kmod[j]
        if k == run.steps:
            break
        rk4_steps_inlined(_stage_derivative, deriv_ctx, x, ks, xs, run.substeps, hs, rows)
        if plant.any_flex:
            rigid_motor_rows(drives[FLEXIBLE], x)
        jd, sp, fin = first_diverged(x, plant.any_flex, run.max_speed)
        if jd >= 0:
            outcome = (DIVERGED, k + 1, jd + 1, sp, fin)
            break
    for j in range(n):
        ctrl.tau_model[j] = kmod[j]
    _keep_alive(mem)
    return outcome
