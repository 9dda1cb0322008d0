"""The closed loop as one compiled kernel: sensing, control, plant, RK4, logging.

:func:`closed_loop` reproduces :func:`ladrc.simulation.simulate` operation by
operation (same sample loop, same RK4 stage structure with the sample's
acceleration reused as the first stage, same controller and limit equations,
same sensor model, same divergence test); see that function for the model. The
inputs that depend on Python objects (reference, disturbance, sensor noise) come
in as tables evaluated beforehand at every time the loop needs them.

The layout of the parameter arrays is in :mod:`.layout`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._unmanaged import unmanaged
from .dynamics import JIT, WS_COLS, aba_at_angles, set_angles
from .layout import DIVERGED, LADRC_KIND, OK



@njit(**JIT)
def _friction(j, w, drives, eps, viscous_only):
    """``F(w)`` of joint ``j`` (N·m), as :meth:`Drives.friction`."""
    if viscous_only:
        return drives[4, j] * w
    x = w / drives[7, j]
    return drives[4, j] * w + (drives[5, j] + drives[6, j] * np.exp(-(x * x))) * np.tanh(w / eps)


@njit(**JIT)
def _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q, v, th, w, tau, dist, row, ws, lin,
                   a, alpha):
    """:meth:`Plant.accelerations` with ``tau_d = dist[row]``: link accelerations into ``a``, motor
    accelerations into ``alpha``. The cosines and sines of ``q`` must be in ``ws`` already."""
    n = q.shape[0]
    if not any_flex:
        for j in range(n):
            lin[j] = (tau[j] + dist[row, j]) - _friction(j, v[j], drives, eps, viscous_only)
        aba_at_angles(chain, v, lin, ws, a)
        for j in range(n):
            alpha[j] = a[j]
        return
    for j in range(n):
        if drives[0, j] != 0.0:
            tj = drives[1, j] * (th[j] - q[j]) + drives[2, j] * (w[j] - v[j])
            f_link = 0.0 if motor_side else _friction(j, v[j], drives, eps, viscous_only)
            lin[j] = (tj + dist[row, j]) - f_link
        else:
            lin[j] = (tau[j] + dist[row, j]) - _friction(j, v[j], drives, eps, viscous_only)
    aba_at_angles(chain, v, lin, ws, a)
    for j in range(n):
        if drives[0, j] != 0.0:
            tj = drives[1, j] * (th[j] - q[j]) + drives[2, j] * (w[j] - v[j])
            f_motor = _friction(j, w[j], drives, eps, viscous_only) if motor_side else 0.0
            alpha[j] = ((tau[j] - tj) - f_motor) / drives[3, j]
        else:
            alpha[j] = a[j]


@njit(**JIT)
def _stage_angles(cb, sb, c, vel, qs, ws):
    """cos and sin of ``qs = q + c vel`` into ``ws``, from those of ``q`` (``cb``, ``sb``) by the
    addition theorem with short series for the small increment (direct evaluation when it is large).

    The series are exact to below 1e-17 for ``|c vel| <= 0.25``; the result differs from
    ``cos(qs)``, ``sin(qs)`` by a few units in the last place (``qs`` itself is rounded).
    """
    for j in range(qs.shape[0]):
        d = c * vel[j]
        if abs(d) <= 0.25:
            d2 = d * d
            sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0 - d2 * (1.0 / 362880.0
                                                                                       - d2 / 39916800.0)))))
            cm = d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0 - d2 * (1.0 / 3628800.0
                                                                                        - d2 / 479001600.0)))))
            ws[j, 36] = cb[j] - (sb[j] * sd + cb[j] * cm)
            ws[j, 37] = sb[j] + (cb[j] * sd - sb[j] * cm)
        else:
            ws[j, 36] = np.cos(qs[j])
            ws[j, 37] = np.sin(qs[j])


@njit(**JIT)
def _limit(j, cmd, prev, limits, h):
    """:meth:`TorqueLimits.apply` for joint ``j``: rate limit, then saturation (NaN passes through)."""
    step = limits[1, j] * h
    d = cmd - prev
    if d < -step:
        d = -step
    elif d > step:
        d = step
    t = prev + d
    lim = limits[0, j]
    if t < -lim:
        t = -lim
    elif t > lim:
        t = lim
    return t


@njit(**JIT)
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return np.nan


@njit(**JIT)
def _save_state(z, u_prev, integral, prev, tau_cmd, kind, out):
    """The controller's state after its last update, into ``out`` (6, n) (see :func:`closed_loop`)."""
    for j in range(z.shape[1]):
        out[0, j] = z[0, j]
        out[1, j] = z[1, j]
        out[2, j] = z[2, j]
        out[3, j] = u_prev[j] if kind == LADRC_KIND else integral[j]
        out[4, j] = prev[j]
        out[5, j] = tau_cmd[j]


@njit(**JIT)
def _keep_alive(a, b, c, d, e):
    """A use of the arrays whose borrowed views the loop works on (so they are freed only after it)."""
    return a.shape[0] + b.shape[0] + c.shape[0] + d.shape[0] + e.shape[0]


@njit(**JIT)
def closed_loop(chain, drives, eps, viscous_only, motor_side, any_flex,
                kind, ctrl, feedforward, anti_windup, deriv_error, limited, limits,
                q_step, noise_std, delay, noise, motor_measured,
                ref, dist_const, dist,
                q0, v0, h, steps, substeps, max_speed,
                out_qref, out_q, out_v, out_tau, out_z, out_f, out_tau_cmd, out_theta, out_tau_sensor, out_state):
    """Run the whole sampled-data simulation; see the module doc for the parameter layout.

    Tables: ``ref`` (rows, 3, n): ``q_ref, v_ref, a_ref`` at ``t_k = k h``. ``dist``
    (rows + 3 steps substeps, n): ``tau_d`` at ``t_k`` (row ``k``), then at the RK4 stage
    times ``t_k + s h_s``, ``+ h_s/2``, ``+ h_s`` (row ``rows + 3 (k substeps + s) + c``);
    when ``dist_const``, only row 0 (the constant). ``noise`` (rows, n): standard normal
    draws, or shape (0, n).

    Returns
    -------
    (status, rows_written, joint, speed, finite) : status ``OK`` or ``DIVERGED``; on divergence
    the 1-based joint, its speed and whether its state was finite.
    """
    n = q0.shape[0]
    rows = steps + 1
    # Borrowed views (see ._unmanaged): the originals stay referenced until the end (keep_alive).
    chain_ = chain
    drives_ = drives
    dist_ = dist
    chain = unmanaged(chain_)
    drives = unmanaged(drives_)
    dist = unmanaged(dist_)
    scratch = np.zeros((31, n))
    ws_ = np.zeros((n, WS_COLS))
    ws = unmanaged(ws_)
    sc = unmanaged(scratch)
    q = sc[0]
    v = sc[1]
    th = sc[2]
    w = sc[3]
    a = sc[4]
    alpha = sc[5]
    lin = sc[6]
    tau = sc[7]
    tau_cmd = sc[8]
    for j in range(n):
        q[j] = q0[j]
        v[j] = v0[j]
        th[j] = q0[j]
        w[j] = v0[j]
        tau[j] = 0.0
        tau_cmd[j] = 0.0
    # controller state
    z = np.zeros((3, n))
    u_prev = np.zeros(n)
    integral = np.zeros(n)
    prev = np.zeros(n)
    started = False
    # sensor state
    buf = np.empty((delay + 1, n))
    for i in range(delay + 1):
        for j in range(n):
            buf[i, j] = th[j] if motor_measured else q[j]
    kbuf = 0
    y = np.empty(n)
    # controller reset: the measured initial state
    for j in range(n):
        z[0, j] = th[j] if motor_measured else q[j]
        z[1, j] = v[j]
    # RK4 scratch; cos and sin of the interval's start angles
    cb = sc[29]
    sb = sc[30]
    k1a = sc[9]
    k1b = sc[10]
    k2a = sc[11]
    k2b = sc[12]
    k3a = sc[13]
    k3b = sc[14]
    k4a = sc[15]
    k4b = sc[16]
    q2 = sc[17]
    v2 = sc[18]
    th2 = sc[19]
    w2 = sc[20]
    q3 = sc[21]
    v3 = sc[22]
    th3 = sc[23]
    w3 = sc[24]
    q4 = sc[25]
    v4 = sc[26]
    th4 = sc[27]
    w4 = sc[28]
    hs = h / substeps
    c_half = 0.5 * hs
    c_six = hs / 6.0
    hh = 0.5 * h * h
    for k in range(rows):
        # --- sensor: y(k) = quantize(x(k - delay)) + noise(k)
        if delay > 0:
            slot = kbuf % (delay + 1)
            for j in range(n):
                buf[slot, j] = th[j] if motor_measured else q[j]
            kbuf += 1
            slot = kbuf % (delay + 1)
            for j in range(n):
                y[j] = buf[slot, j]
        else:
            for j in range(n):
                y[j] = th[j] if motor_measured else q[j]
        if q_step > 0.0:
            for j in range(n):
                y[j] = q_step * np.rint(y[j] / q_step)
        if noise_std > 0.0:
            for j in range(n):
                y[j] = y[j] + noise_std * noise[k, j]
        # --- controller
        if kind == LADRC_KIND:
            for j in range(n):
                if started:
                    z0 = z[0, j]
                    z1 = z[1, j]
                    z2 = z[2, j]
                    z[0, j] = ((z0 + h * z1) + hh * z2) + ctrl[6, j] * u_prev[j]
                    z[1, j] = (z1 + h * z2) + ctrl[7, j] * u_prev[j]
                innov = y[j] - z[0, j]
                z[0, j] = z[0, j] + ctrl[0, j] * innov
                z[1, j] = z[1, j] + ctrl[1, j] * innov
                z[2, j] = z[2, j] + ctrl[2, j] * innov
                u0 = ctrl[3, j] * (ref[k, 0, j] - z[0, j]) - ctrl[4, j] * z[1, j]
                if feedforward:
                    u0 = u0 + ctrl[4, j] * ref[k, 1, j]
                    u0 = u0 + ref[k, 2, j]
                cmd = (u0 - z[2, j]) / ctrl[5, j]
                t_ = _limit(j, cmd, tau[j], limits, h) if limited else cmd
                tau_cmd[j] = cmd
                tau[j] = t_
                u_prev[j] = t_ if anti_windup else cmd
        else:
            for j in range(n):
                e = ref[k, 0, j] - y[j]
                sig = e if deriv_error else -y[j]
                if started:
                    d = (sig - prev[j]) / h
                elif deriv_error:
                    d = ref[k, 1, j] - v0[j]
                else:
                    d = -v0[j]
                prev[j] = sig
                previous = integral[j]
                ii = integral[j] + h * e
                imax = ctrl[3, j]
                if ii < -imax:
                    ii = -imax
                elif ii > imax:
                    ii = imax
                integral[j] = ii
                cmd = (ctrl[0, j] * e + ctrl[1, j] * ii) + ctrl[2, j] * d
                if limited:
                    t_ = _limit(j, cmd, tau[j], limits, h)
                    if t_ != cmd and _sign(e) == _sign(cmd - t_):
                        integral[j] = previous
                        cmd = (ctrl[0, j] * e + ctrl[1, j] * previous) + ctrl[2, j] * d
                        t_ = _limit(j, cmd, tau[j], limits, h)
                else:
                    t_ = cmd
                tau_cmd[j] = cmd
                tau[j] = t_
        started = True
        # --- plant at the sample
        set_angles(q, ws)
        for j in range(n):
            cb[j] = ws[j, 36]
            sb[j] = ws[j, 37]
        _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q, v, th, w, tau,
                       dist, 0 if dist_const else k, ws, lin, a, alpha)
        # --- log
        for j in range(n):
            out_qref[k, j] = ref[k, 0, j]
            out_q[k, j] = q[j]
            out_v[k, j] = v[j]
            out_tau[k, j] = tau[j]
        if limited:
            for j in range(n):
                out_tau_cmd[k, j] = tau_cmd[j]
        if any_flex:
            for j in range(n):
                out_theta[k, j] = th[j]
                if drives[0, j] != 0.0:
                    out_tau_sensor[k, j] = drives[1, j] * (th[j] - q[j]) + drives[2, j] * (w[j] - v[j])
                else:
                    ro = tau[j] - drives[3, j] * a[j]
                    if motor_side:
                        ro = ro - _friction(j, v[j], drives, eps, viscous_only)
                    out_tau_sensor[k, j] = ro
        if kind == LADRC_KIND:
            for j in range(n):
                out_z[k, 0, j] = z[0, j]
                out_z[k, 1, j] = z[1, j]
                out_z[k, 2, j] = z[2, j]
                out_f[k, j] = (alpha[j] if motor_measured else a[j]) - ctrl[5, j] * tau[j]
        if k == steps:
            break
        # --- RK4 over the interval, torque held
        for s in range(substeps):
            r0 = 0 if dist_const else rows + 3 * (k * substeps + s)
            r1 = 0 if dist_const else r0 + 1
            r2 = 0 if dist_const else r0 + 2
            if s == 0:
                for j in range(n):
                    k1a[j] = a[j]
                    k1b[j] = alpha[j]
            else:
                set_angles(q, ws)
                for j in range(n):
                    cb[j] = ws[j, 36]
                    sb[j] = ws[j, 37]
                _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q, v, th, w, tau, dist, r0,
                               ws, lin, k1a, k1b)
            for j in range(n):
                q2[j] = q[j] + c_half * v[j]
                v2[j] = v[j] + c_half * k1a[j]
            if any_flex:
                for j in range(n):
                    th2[j] = th[j] + c_half * w[j]
                    w2[j] = w[j] + c_half * k1b[j]
            _stage_angles(cb, sb, c_half, v, q2, ws)
            _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q2, v2, th2, w2, tau, dist, r1,
                           ws, lin, k2a, k2b)
            for j in range(n):
                q3[j] = q[j] + c_half * v2[j]
                v3[j] = v[j] + c_half * k2a[j]
            if any_flex:
                for j in range(n):
                    th3[j] = th[j] + c_half * w2[j]
                    w3[j] = w[j] + c_half * k2b[j]
            _stage_angles(cb, sb, c_half, v2, q3, ws)
            _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q3, v3, th3, w3, tau, dist, r1,
                           ws, lin, k3a, k3b)
            for j in range(n):
                q4[j] = q[j] + hs * v3[j]
                v4[j] = v[j] + hs * k3a[j]
            if any_flex:
                for j in range(n):
                    th4[j] = th[j] + hs * w3[j]
                    w4[j] = w[j] + hs * k3b[j]
            _stage_angles(cb, sb, hs, v3, q4, ws)
            _accelerations(chain, drives, eps, viscous_only, motor_side, any_flex, q4, v4, th4, w4, tau, dist, r2,
                           ws, lin, k4a, k4b)
            for j in range(n):
                q[j] = q[j] + c_six * (((v[j] + 2.0 * v2[j]) + 2.0 * v3[j]) + v4[j])
                v[j] = v[j] + c_six * (((k1a[j] + 2.0 * k2a[j]) + 2.0 * k3a[j]) + k4a[j])
            if any_flex:
                for j in range(n):
                    th[j] = th[j] + c_six * (((w[j] + 2.0 * w2[j]) + 2.0 * w3[j]) + w4[j])
                    w[j] = w[j] + c_six * (((k1b[j] + 2.0 * k2b[j]) + 2.0 * k3b[j]) + k4b[j])
        if any_flex:
            for j in range(n):
                if drives[0, j] == 0.0:
                    th[j] = q[j]
                    w[j] = v[j]
        # --- divergence: non-finite state or |v| (|w|) above max_speed, first joint wins
        for j in range(n):
            if any_flex:
                sp = max(abs(v[j]), abs(w[j]))
                fin = np.isfinite(q[j]) and np.isfinite(v[j]) and np.isfinite(th[j]) and np.isfinite(w[j])
                if np.isnan(v[j]) or np.isnan(w[j]):
                    sp = np.nan
            else:
                sp = abs(v[j])
                fin = np.isfinite(q[j]) and np.isfinite(v[j])
            if (not fin) or sp > max_speed:
                _save_state(z, u_prev, integral, prev, tau_cmd, kind, out_state)
                _keep_alive(chain_, drives_, dist_, ws_, scratch)
                return DIVERGED, k + 1, j + 1, sp, fin
    _save_state(z, u_prev, integral, prev, tau_cmd, kind, out_state)
    _keep_alive(chain_, drives_, dist_, ws_, scratch)
    return OK, rows, 0, 0.0, True
