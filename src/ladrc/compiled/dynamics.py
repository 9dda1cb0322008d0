"""Rigid-body dynamics of a serial chain of revolute and prismatic joints, compiled with Numba.

Every quantity is expressed in the base frame and referred to the base origin
("world" spatial vectors in Featherstone's notation, linear part first like
Pinocchio): joint ``i`` moves along ``S_i = (o_i × a_i, a_i)`` (revolute: ``a_i`` its unit
axis, ``o_i`` its origin) or ``S_i = (a_i, 0)`` (prismatic: it slides its child's frame by
``q_i a_i``; ``q_i`` in m, ``tau_i`` in N), link ``i`` has the rigid-body inertia
``(m_i, h_i = m_i c_i, I_O,i)`` about the base origin. In this form no spatial
transform is needed from link to link: velocities, accelerations and
(articulated) inertias just add along the chain, and each pass is a few hundred
flops per joint on 3-vectors, in registers.

* :func:`link_frames` — forward kinematics: ``S_i`` and the link inertias at ``q`` (:func:`frames`: with
  the angles' cosines and sines). One formula serves both joint kinds: the chain's 0/1 column
  ``PRISMATIC`` (``p``) blends them, ``cos``/``sin`` of the turn become ``(1 - p) cos q + p``,
  ``(1 - p) sin q`` and the slide ``p q``, so a revolute joint's arithmetic is unchanged bit for bit and
  no joint takes a branch;
* :func:`aba` — forward dynamics by the articulated-body algorithm (what the simulator uses);
* :func:`rnea` — inverse dynamics ``tau = D(q) a + C(q, v) v + G(q)``;
* :func:`crba` — the mass matrix ``D(q)``.

All include the armature (added to the diagonal of ``D``) and take the chain as
the array :func:`chain_array` returns. Pinocchio is the reference they are
tested against (``tests/test_compiled.py``); ``fastmath`` is off, so every
operation is a plain IEEE double operation.

Workspace: the functions write only into the arrays they are given
(:func:`workspace`) and read nothing there that the same call did not write.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._jit import JIT
from .model import (ARMATURE, COM, GRAVITY, INERTIA, MASS, PRISMATIC, ROT, TRANS, WS_C, WS_COLS, WS_COS, WS_L, WS_P,
                    WS_Q, WS_S, WS_SIN, WS_U, WS_W, chain_array, workspace)

__all__ = ["JIT", "WS_COLS", "chain_array", "workspace", "set_angles", "link_frames", "frames", "aba",
           "aba_at_angles", "rnea", "crba"]



@njit(**JIT)
def set_angles(q, ws):
    """Store ``q_i``, ``cos q_i`` and ``sin q_i`` (``q``: shape (n,), rad or m) where :func:`link_frames`
    reads them."""
    for i in range(q.shape[0]):
        ws[i, WS_COS] = np.cos(q[i])
        ws[i, WS_SIN] = np.sin(q[i])
        ws[i, WS_Q] = q[i]


@njit(inline="always", **JIT)
def link_frames(chain, n, ws):
    """Forward kinematics at the joint values whose cosines and sines are in ``ws`` (see :func:`set_angles`).

    Writes ``S_i`` (columns ``WS_S``: ``(o_i × a_i, a_i)`` revolute, ``(a_i, 0)`` prismatic) and ``L_i = (m, h_x, h_y, h_z,
    I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)`` (columns ``WS_L``): link ``i``'s mass, first
    moment ``m c`` (kg·m) and rotational inertia about the base origin (kg·m²), base axes.
    """
    p00 = 1.0
    p01 = 0.0
    p02 = 0.0
    p10 = 0.0
    p11 = 1.0
    p12 = 0.0
    p20 = 0.0
    p21 = 0.0
    p22 = 1.0
    pox = 0.0
    poy = 0.0
    poz = 0.0
    for i in range(n):
        # T = R_parent @ rot[i]; the joint turns T about its z axis.
        r00 = chain[i, ROT]
        r01 = chain[i, ROT + 1]
        r02 = chain[i, ROT + 2]
        r10 = chain[i, ROT + 3]
        r11 = chain[i, ROT + 4]
        r12 = chain[i, ROT + 5]
        r20 = chain[i, ROT + 6]
        r21 = chain[i, ROT + 7]
        r22 = chain[i, ROT + 8]
        t00 = p00 * r00 + p01 * r10 + p02 * r20
        t01 = p00 * r01 + p01 * r11 + p02 * r21
        t10 = p10 * r00 + p11 * r10 + p12 * r20
        t11 = p10 * r01 + p11 * r11 + p12 * r21
        t20 = p20 * r00 + p21 * r10 + p22 * r20
        t21 = p20 * r01 + p21 * r11 + p22 * r21
        ax = p00 * r02 + p01 * r12 + p02 * r22
        ay = p10 * r02 + p11 * r12 + p12 * r22
        az = p20 * r02 + p21 * r12 + p22 * r22
        px = chain[i, TRANS]
        py = chain[i, TRANS + 1]
        pz = chain[i, TRANS + 2]
        ox = pox + (p00 * px + p01 * py + p02 * pz)
        oy = poy + (p10 * px + p11 * py + p12 * pz)
        oz = poz + (p20 * px + p21 * py + p22 * pz)
        pj = chain[i, PRISMATIC]
        rj = 1.0 - pj
        cq = rj * ws[i, WS_COS] + pj
        sq = rj * ws[i, WS_SIN]
        w00 = cq * t00 + sq * t01
        w01 = cq * t01 - sq * t00
        w10 = cq * t10 + sq * t11
        w11 = cq * t11 - sq * t10
        w20 = cq * t20 + sq * t21
        w21 = cq * t21 - sq * t20
        ws[i, WS_S] = rj * (oy * az - oz * ay) + pj * ax
        ws[i, WS_S + 1] = rj * (oz * ax - ox * az) + pj * ay
        ws[i, WS_S + 2] = rj * (ox * ay - oy * ax) + pj * az
        ws[i, WS_S + 3] = rj * ax
        ws[i, WS_S + 4] = rj * ay
        ws[i, WS_S + 5] = rj * az
        # the child's origin: a prismatic joint slides it by q a
        dq = pj * ws[i, WS_Q]
        ox = ox + dq * ax
        oy = oy + dq * ay
        oz = oz + dq * az
        mi = chain[i, MASS]
        lcx = chain[i, COM]
        lcy = chain[i, COM + 1]
        lcz = chain[i, COM + 2]
        cx = ox + (w00 * lcx + w01 * lcy + ax * lcz)
        cy = oy + (w10 * lcx + w11 * lcy + ay * lcz)
        cz = oz + (w20 * lcx + w21 * lcy + az * lcz)
        j00 = chain[i, INERTIA]
        j01 = chain[i, INERTIA + 1]
        j02 = chain[i, INERTIA + 2]
        j11 = chain[i, INERTIA + 3]
        j12 = chain[i, INERTIA + 4]
        j22 = chain[i, INERTIA + 5]
        # R J R^T + m (|c|² 1 - c c^T)
        u00 = w00 * j00 + w01 * j01 + ax * j02
        u01 = w00 * j01 + w01 * j11 + ax * j12
        u02 = w00 * j02 + w01 * j12 + ax * j22
        u10 = w10 * j00 + w11 * j01 + ay * j02
        u11 = w10 * j01 + w11 * j11 + ay * j12
        u12 = w10 * j02 + w11 * j12 + ay * j22
        u20 = w20 * j00 + w21 * j01 + az * j02
        u21 = w20 * j01 + w21 * j11 + az * j12
        u22 = w20 * j02 + w21 * j12 + az * j22
        mcx = mi * cx
        mcy = mi * cy
        mcz = mi * cz
        ws[i, WS_L] = mi
        ws[i, WS_L + 1] = mcx
        ws[i, WS_L + 2] = mcy
        ws[i, WS_L + 3] = mcz
        ws[i, WS_L + 4] = (u00 * w00 + u01 * w01 + u02 * ax) + (mcy * cy + mcz * cz)
        ws[i, WS_L + 5] = (u00 * w10 + u01 * w11 + u02 * ay) - mcx * cy
        ws[i, WS_L + 6] = (u00 * w20 + u01 * w21 + u02 * az) - mcx * cz
        ws[i, WS_L + 7] = (u10 * w10 + u11 * w11 + u12 * ay) + (mcx * cx + mcz * cz)
        ws[i, WS_L + 8] = (u10 * w20 + u11 * w21 + u12 * az) - mcy * cz
        ws[i, WS_L + 9] = (u20 * w20 + u21 * w21 + u22 * az) + (mcx * cx + mcy * cy)
        p00 = w00
        p01 = w01
        p02 = ax
        p10 = w10
        p11 = w11
        p12 = ay
        p20 = w20
        p21 = w21
        p22 = az
        pox = ox
        poy = oy
        poz = oz


@njit(**JIT)
def frames(chain, q, ws):
    """:func:`set_angles` and :func:`link_frames` at ``q`` (one compiled copy of the kinematics, shared by
    :func:`rnea` and :func:`crba`)."""
    set_angles(q, ws)
    link_frames(chain, q.shape[0], ws)


@njit(**JIT)
def aba(chain, q, v, tau, ws, out):
    """Forward dynamics: ``out = D(q)^{-1} (tau - C(q, v) v - G(q))``, shape (n,), rad/s² (m/s² on a
    prismatic joint).

    ``q`` (rad), ``v`` (rad/s), ``tau`` (N·m): shape (n,); on a prismatic joint m, m/s, N.
    ``ws``: :func:`workspace`.
    """
    set_angles(q, ws)
    aba_at_angles(chain, v, tau, ws, out)


@njit(**JIT)
def aba_at_angles(chain, v, tau, ws, out):
    """:func:`aba` at the joint values already stored in ``ws`` by :func:`set_angles` (or an equivalent)."""
    n = v.shape[0]
    link_frames(chain, n, ws)
    # pass 1: velocities, velocity-product accelerations c_i = (V_i × S_i) v_i, bias forces V ×* (I V)
    vx = 0.0
    vy = 0.0
    vz = 0.0
    wx = 0.0
    wy = 0.0
    wz = 0.0
    for i in range(n):
        qd = v[i]
        sl0 = ws[i, WS_S]
        sl1 = ws[i, WS_S + 1]
        sl2 = ws[i, WS_S + 2]
        ax = ws[i, WS_S + 3]
        ay = ws[i, WS_S + 4]
        az = ws[i, WS_S + 5]
        vx = vx + sl0 * qd
        vy = vy + sl1 * qd
        vz = vz + sl2 * qd
        wx = wx + ax * qd
        wy = wy + ay * qd
        wz = wz + az * qd
        ws[i, WS_C] = ((wy * sl2 - wz * sl1) + (vy * az - vz * ay)) * qd
        ws[i, WS_C + 1] = ((wz * sl0 - wx * sl2) + (vz * ax - vx * az)) * qd
        ws[i, WS_C + 2] = ((wx * sl1 - wy * sl0) + (vx * ay - vy * ax)) * qd
        ws[i, WS_C + 3] = (wy * az - wz * ay) * qd
        ws[i, WS_C + 4] = (wz * ax - wx * az) * qd
        ws[i, WS_C + 5] = (wx * ay - wy * ax) * qd
        mi = ws[i, WS_L]
        hx = ws[i, WS_L + 1]
        hy = ws[i, WS_L + 2]
        hz = ws[i, WS_L + 3]
        lx = mi * vx + (wy * hz - wz * hy)
        ly = mi * vy + (wz * hx - wx * hz)
        lz = mi * vz + (wx * hy - wy * hx)
        kx = ws[i, WS_L + 4] * wx + ws[i, WS_L + 5] * wy + ws[i, WS_L + 6] * wz + (hy * vz - hz * vy)
        ky = ws[i, WS_L + 5] * wx + ws[i, WS_L + 7] * wy + ws[i, WS_L + 8] * wz + (hz * vx - hx * vz)
        kz = ws[i, WS_L + 6] * wx + ws[i, WS_L + 8] * wy + ws[i, WS_L + 9] * wz + (hx * vy - hy * vx)
        ws[i, WS_P] = wy * lz - wz * ly
        ws[i, WS_P + 1] = wz * lx - wx * lz
        ws[i, WS_P + 2] = wx * ly - wy * lx
        ws[i, WS_P + 3] = (vy * lz - vz * ly) + (wy * kz - wz * ky)
        ws[i, WS_P + 4] = (vz * lx - vx * lz) + (wz * kx - wx * kz)
        ws[i, WS_P + 5] = (vx * ly - vy * lx) + (wx * ky - wy * kx)
    # pass 2 (tip to base): articulated inertia [[A, B], [B^T, E]] and bias force f, carried from the child
    a00 = 0.0
    a01 = 0.0
    a02 = 0.0
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    b00 = 0.0
    b01 = 0.0
    b02 = 0.0
    b10 = 0.0
    b11 = 0.0
    b12 = 0.0
    b20 = 0.0
    b21 = 0.0
    b22 = 0.0
    e00 = 0.0
    e01 = 0.0
    e02 = 0.0
    e11 = 0.0
    e12 = 0.0
    e22 = 0.0
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    f3 = 0.0
    f4 = 0.0
    f5 = 0.0
    for i in range(n - 1, -1, -1):
        # add the link's rigid inertia [[m 1, -h^], [h^, I_O]]
        mi = ws[i, WS_L]
        hx = ws[i, WS_L + 1]
        hy = ws[i, WS_L + 2]
        hz = ws[i, WS_L + 3]
        a00 += mi
        a11 += mi
        a22 += mi
        b01 += hz
        b02 -= hy
        b10 -= hz
        b12 += hx
        b20 += hy
        b21 -= hx
        e00 += ws[i, WS_L + 4]
        e01 += ws[i, WS_L + 5]
        e02 += ws[i, WS_L + 6]
        e11 += ws[i, WS_L + 7]
        e12 += ws[i, WS_L + 8]
        e22 += ws[i, WS_L + 9]
        f0 += ws[i, WS_P]
        f1 += ws[i, WS_P + 1]
        f2 += ws[i, WS_P + 2]
        f3 += ws[i, WS_P + 3]
        f4 += ws[i, WS_P + 4]
        f5 += ws[i, WS_P + 5]
        s0 = ws[i, WS_S]
        s1 = ws[i, WS_S + 1]
        s2 = ws[i, WS_S + 2]
        s3 = ws[i, WS_S + 3]
        s4 = ws[i, WS_S + 4]
        s5 = ws[i, WS_S + 5]
        u0 = (a00 * s0 + a01 * s1 + a02 * s2) + (b00 * s3 + b01 * s4 + b02 * s5)
        u1 = (a01 * s0 + a11 * s1 + a12 * s2) + (b10 * s3 + b11 * s4 + b12 * s5)
        u2 = (a02 * s0 + a12 * s1 + a22 * s2) + (b20 * s3 + b21 * s4 + b22 * s5)
        u3 = (b00 * s0 + b10 * s1 + b20 * s2) + (e00 * s3 + e01 * s4 + e02 * s5)
        u4 = (b01 * s0 + b11 * s1 + b21 * s2) + (e01 * s3 + e11 * s4 + e12 * s5)
        u5 = (b02 * s0 + b12 * s1 + b22 * s2) + (e02 * s3 + e12 * s4 + e22 * s5)
        dinv = 1.0 / ((s0 * u0 + s1 * u1 + s2 * u2 + s3 * u3 + s4 * u4 + s5 * u5) + chain[i, ARMATURE])
        uu = tau[i] - (s0 * f0 + s1 * f1 + s2 * f2 + s3 * f3 + s4 * f4 + s5 * f5)
        ws[i, WS_U] = u0
        ws[i, WS_U + 1] = u1
        ws[i, WS_U + 2] = u2
        ws[i, WS_U + 3] = u3
        ws[i, WS_U + 4] = u4
        ws[i, WS_U + 5] = u5
        ws[i, WS_W] = dinv
        ws[i, WS_W + 1] = uu
        if i == 0:
            break
        # Ia = IA - U U^T / D ; f = p + Ia c + U u / D
        g0 = u0 * dinv
        g1 = u1 * dinv
        g2 = u2 * dinv
        g3 = u3 * dinv
        g4 = u4 * dinv
        g5 = u5 * dinv
        a00 -= g0 * u0
        a01 -= g0 * u1
        a02 -= g0 * u2
        a11 -= g1 * u1
        a12 -= g1 * u2
        a22 -= g2 * u2
        b00 -= g0 * u3
        b01 -= g0 * u4
        b02 -= g0 * u5
        b10 -= g1 * u3
        b11 -= g1 * u4
        b12 -= g1 * u5
        b20 -= g2 * u3
        b21 -= g2 * u4
        b22 -= g2 * u5
        e00 -= g3 * u3
        e01 -= g3 * u4
        e02 -= g3 * u5
        e11 -= g4 * u4
        e12 -= g4 * u5
        e22 -= g5 * u5
        c0 = ws[i, WS_C]
        c1 = ws[i, WS_C + 1]
        c2 = ws[i, WS_C + 2]
        c3 = ws[i, WS_C + 3]
        c4 = ws[i, WS_C + 4]
        c5 = ws[i, WS_C + 5]
        f0 += ((a00 * c0 + a01 * c1 + a02 * c2) + (b00 * c3 + b01 * c4 + b02 * c5)) + u0 * (uu * dinv)
        f1 += ((a01 * c0 + a11 * c1 + a12 * c2) + (b10 * c3 + b11 * c4 + b12 * c5)) + u1 * (uu * dinv)
        f2 += ((a02 * c0 + a12 * c1 + a22 * c2) + (b20 * c3 + b21 * c4 + b22 * c5)) + u2 * (uu * dinv)
        f3 += ((b00 * c0 + b10 * c1 + b20 * c2) + (e00 * c3 + e01 * c4 + e02 * c5)) + u3 * (uu * dinv)
        f4 += ((b01 * c0 + b11 * c1 + b21 * c2) + (e01 * c3 + e11 * c4 + e12 * c5)) + u4 * (uu * dinv)
        f5 += ((b02 * c0 + b12 * c1 + b22 * c2) + (e02 * c3 + e12 * c4 + e22 * c5)) + u5 * (uu * dinv)
    # pass 3 (base to tip): accelerations, starting from -gravity at the base
    g0 = -chain[n, GRAVITY]
    g1 = -chain[n, GRAVITY + 1]
    g2 = -chain[n, GRAVITY + 2]
    g3 = 0.0
    g4 = 0.0
    g5 = 0.0
    for i in range(n):
        g0 += ws[i, WS_C]
        g1 += ws[i, WS_C + 1]
        g2 += ws[i, WS_C + 2]
        g3 += ws[i, WS_C + 3]
        g4 += ws[i, WS_C + 4]
        g5 += ws[i, WS_C + 5]
        qdd = (ws[i, WS_W + 1] - (ws[i, WS_U] * g0 + ws[i, WS_U + 1] * g1 + ws[i, WS_U + 2] * g2 + ws[i, WS_U + 3] * g3 + ws[i, WS_U + 4] * g4
                          + ws[i, WS_U + 5] * g5)) * ws[i, WS_W]
        out[i] = qdd
        g0 += ws[i, WS_S] * qdd
        g1 += ws[i, WS_S + 1] * qdd
        g2 += ws[i, WS_S + 2] * qdd
        g3 += ws[i, WS_S + 3] * qdd
        g4 += ws[i, WS_S + 4] * qdd
        g5 += ws[i, WS_S + 5] * qdd


@njit(**JIT)
def rnea(chain, q, v, a, ws, out):
    """Inverse dynamics: ``out = D(q) a + C(q, v) v + G(q)``, shape (n,), N·m (N on a prismatic joint;
    armature included)."""
    n = q.shape[0]
    frames(chain, q, ws)
    vx = 0.0
    vy = 0.0
    vz = 0.0
    wx = 0.0
    wy = 0.0
    wz = 0.0
    # spatial acceleration at the base origin: -gravity
    lax = -chain[n, GRAVITY]
    lay = -chain[n, GRAVITY + 1]
    laz = -chain[n, GRAVITY + 2]
    bx = 0.0
    by = 0.0
    bz = 0.0
    for i in range(n):
        qd = v[i]
        qdd = a[i]
        sl0 = ws[i, WS_S]
        sl1 = ws[i, WS_S + 1]
        sl2 = ws[i, WS_S + 2]
        ax = ws[i, WS_S + 3]
        ay = ws[i, WS_S + 4]
        az = ws[i, WS_S + 5]
        vx = vx + sl0 * qd
        vy = vy + sl1 * qd
        vz = vz + sl2 * qd
        wx = wx + ax * qd
        wy = wy + ay * qd
        wz = wz + az * qd
        lax = lax + sl0 * qdd + ((wy * sl2 - wz * sl1) + (vy * az - vz * ay)) * qd
        lay = lay + sl1 * qdd + ((wz * sl0 - wx * sl2) + (vz * ax - vx * az)) * qd
        laz = laz + sl2 * qdd + ((wx * sl1 - wy * sl0) + (vx * ay - vy * ax)) * qd
        bx = bx + ax * qdd + (wy * az - wz * ay) * qd
        by = by + ay * qdd + (wz * ax - wx * az) * qd
        bz = bz + az * qdd + (wx * ay - wy * ax) * qd
        mi = ws[i, WS_L]
        hx = ws[i, WS_L + 1]
        hy = ws[i, WS_L + 2]
        hz = ws[i, WS_L + 3]
        lx = mi * vx + (wy * hz - wz * hy)
        ly = mi * vy + (wz * hx - wx * hz)
        lz = mi * vz + (wx * hy - wy * hx)
        kx = ws[i, WS_L + 4] * wx + ws[i, WS_L + 5] * wy + ws[i, WS_L + 6] * wz + (hy * vz - hz * vy)
        ky = ws[i, WS_L + 5] * wx + ws[i, WS_L + 7] * wy + ws[i, WS_L + 8] * wz + (hz * vx - hx * vz)
        kz = ws[i, WS_L + 6] * wx + ws[i, WS_L + 8] * wy + ws[i, WS_L + 9] * wz + (hx * vy - hy * vx)
        fx = mi * lax + (by * hz - bz * hy)
        fy = mi * lay + (bz * hx - bx * hz)
        fz = mi * laz + (bx * hy - by * hx)
        nx = ws[i, WS_L + 4] * bx + ws[i, WS_L + 5] * by + ws[i, WS_L + 6] * bz + (hy * laz - hz * lay)
        ny = ws[i, WS_L + 5] * bx + ws[i, WS_L + 7] * by + ws[i, WS_L + 8] * bz + (hz * lax - hx * laz)
        nz = ws[i, WS_L + 6] * bx + ws[i, WS_L + 8] * by + ws[i, WS_L + 9] * bz + (hx * lay - hy * lax)
        ws[i, WS_P] = fx + (wy * lz - wz * ly)
        ws[i, WS_P + 1] = fy + (wz * lx - wx * lz)
        ws[i, WS_P + 2] = fz + (wx * ly - wy * lx)
        ws[i, WS_P + 3] = nx + ((vy * lz - vz * ly) + (wy * kz - wz * ky))
        ws[i, WS_P + 4] = ny + ((vz * lx - vx * lz) + (wz * kx - wx * kz))
        ws[i, WS_P + 5] = nz + ((vx * ly - vy * lx) + (wx * ky - wy * kx))
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    f3 = 0.0
    f4 = 0.0
    f5 = 0.0
    for i in range(n - 1, -1, -1):
        f0 += ws[i, WS_P]
        f1 += ws[i, WS_P + 1]
        f2 += ws[i, WS_P + 2]
        f3 += ws[i, WS_P + 3]
        f4 += ws[i, WS_P + 4]
        f5 += ws[i, WS_P + 5]
        out[i] = ((ws[i, WS_S] * f0 + ws[i, WS_S + 1] * f1 + ws[i, WS_S + 2] * f2 + ws[i, WS_S + 3] * f3 + ws[i, WS_S + 4] * f4 + ws[i, WS_S + 5] * f5)
                  + chain[i, ARMATURE] * a[i])


@njit(**JIT)
def crba(chain, q, ws, M):
    """Mass matrix ``M = D(q)``, shape (n, n), kg·m² (kg·m, kg on prismatic rows and columns), symmetric,
    armature on the diagonal."""
    n = q.shape[0]
    frames(chain, q, ws)
    cm = 0.0
    h0 = 0.0
    h1 = 0.0
    h2 = 0.0
    i00 = 0.0
    i01 = 0.0
    i02 = 0.0
    i11 = 0.0
    i12 = 0.0
    i22 = 0.0
    for j in range(n - 1, -1, -1):
        # composite inertia of links j..n-1 about the base origin
        cm += ws[j, WS_L]
        h0 += ws[j, WS_L + 1]
        h1 += ws[j, WS_L + 2]
        h2 += ws[j, WS_L + 3]
        i00 += ws[j, WS_L + 4]
        i01 += ws[j, WS_L + 5]
        i02 += ws[j, WS_L + 6]
        i11 += ws[j, WS_L + 7]
        i12 += ws[j, WS_L + 8]
        i22 += ws[j, WS_L + 9]
        vx = ws[j, WS_S]
        vy = ws[j, WS_S + 1]
        vz = ws[j, WS_S + 2]
        wx = ws[j, WS_S + 3]
        wy = ws[j, WS_S + 4]
        wz = ws[j, WS_S + 5]
        fx = cm * vx + (wy * h2 - wz * h1)
        fy = cm * vy + (wz * h0 - wx * h2)
        fz = cm * vz + (wx * h1 - wy * h0)
        nx = i00 * wx + i01 * wy + i02 * wz + (h1 * vz - h2 * vy)
        ny = i01 * wx + i11 * wy + i12 * wz + (h2 * vx - h0 * vz)
        nz = i02 * wx + i12 * wy + i22 * wz + (h0 * vy - h1 * vx)
        for i in range(j + 1):
            val = ws[i, WS_S] * fx + ws[i, WS_S + 1] * fy + ws[i, WS_S + 2] * fz + ws[i, WS_S + 3] * nx + ws[i, WS_S + 4] * ny + ws[i, WS_S + 5] * nz
            M[i, j] = val
            M[j, i] = val
        M[j, j] += chain[j, ARMATURE]
