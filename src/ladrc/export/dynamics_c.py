"""C99 code generation for the rigid-body dynamics of a serial revolute chain (RNEA and CRBA).

:func:`chain_dynamics_c` turns a :class:`~ladrc.compiled.model.ChainModel` into C99
functions with the chain's constants baked in; :func:`dynamics_c_module` wraps them
into a stand-alone header and source (:class:`~ladrc.export.CModule`). The generated
functions are the compiled engine's :func:`~ladrc.compiled.dynamics.rnea` and
:func:`~ladrc.compiled.dynamics.crba` (same spatial algebra in the base frame, same
floating-point operations in the same order), so in ``double`` they give the Numba
results to rounding (bit for bit on x86-64 with ``-std=c99``, no FMA contraction) and
Pinocchio's ``rnea``, ``crba`` and ``computeGeneralizedGravity`` to about 1e-15 relative
(``tests/test_export_dynamics_c.py``).

The API (``p`` the prefix, ``n`` the number of joints, ``real`` ``double`` or ``float``;
angles rad, velocities rad/s, accelerations rad/s², torques N·m, inertias kg·m²)::

    void p_rnea(const real q[n], const real v[n], const real a[n], real tau[n]);
        /* tau = D(q) a + C(q, v) v + G(q) + F_v v       (inverse dynamics, friction included) */
    void p_nonlinear_effects(const real q[n], const real v[n], real h[n]);
        /* h = C(q, v) v + G(q) + F_v v = p_rnea(q, v, 0) (the n-hat of a computed-torque law)  */
    void p_gravity(const real q[n], real g[n]);
        /* g = G(q) = p_rnea(q, 0, 0)                                                           */
    void p_crba(const real q[n], real M[n * n]);
        /* M = D(q), row-major (M[i*n + j] = D_ij), symmetric, armature on the diagonal          */

``D(q)`` includes the chain's armature (the drives' reflected rotor inertia when the
chain comes from the rigid-equivalent arm, see :func:`nominal_chain`); ``F_v`` is the
``viscous`` vector given to the generator (zero by default, then no friction term is
emitted). Convention for the nominal model of a scenario: :func:`nominal_chain`.

The code needs only ``<math.h>`` (``cos``/``sin``, ``cosf``/``sinf`` in ``float``),
uses fixed-size arrays on the stack and no dynamic memory, and compiles without
warnings with ``cc -std=c99 -Wall -Wextra -pedantic``. Every constant is written
with the shortest decimal that reads back as the same double (at most 17 significant
digits, as :mod:`ladrc.export.c` writes them); the ``float`` code rounds them to
single precision. Outputs may not alias the inputs.
"""

from __future__ import annotations

import re

import numpy as np

from ..compiled.model import ChainModel, chain_from_pinocchio
from ..errors import InputError
from .c import CModule, Precision, _comment, _Num

__all__ = ["chain_dynamics_c", "dynamics_c_module", "nominal_chain"]

_PREFIX = re.compile(r"[a-z_][a-z0-9_]*")


def nominal_chain(plant) -> tuple[ChainModel, np.ndarray]:
    """The nominal model of a :class:`~ladrc.simulation.Plant` as a chain and its viscous friction.

    The rigid-body model of ``[robot]`` with every joint's reflected rotor inertia as
    armature and the payload (``plant.rigid_equivalent``, the arm ``b0 = "model"`` uses),
    and the drives' viscous friction ``F_v`` (N·m·s/rad, shape (n,)). Coulomb and Stribeck
    friction and joint flexibility are not part of it.

    Raises
    ------
    ValueError
        The arm is not a serial chain of revolute joints (see :func:`~ladrc.compiled.model.chain_from_pinocchio`).
    """
    return chain_from_pinocchio(plant.rigid_equivalent.model), np.array(plant.drives.viscous, dtype=float)


def _rows(num: _Num, values: np.ndarray) -> str:
    """``{a, b, ...}`` or ``{{...}, {...}}`` for a 1- or 2-dimensional array."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        return "{" + ", ".join(num(x) for x in values) + "}"
    return "{\n    " + ",\n    ".join(_rows(num, row) for row in values) + "\n}"


def _constants(chain: ChainModel, viscous: np.ndarray | None, P: str, num: _Num) -> list[str]:
    n, real = chain.n, num.real
    I = chain.inertia
    inertia = np.column_stack([I[:, 0, 0], I[:, 0, 1], I[:, 0, 2], I[:, 1, 1], I[:, 1, 2], I[:, 2, 2]])
    out = [f"static const {real} {P}_ROT[{n}][9] = {_rows(num, chain.rotation.reshape(n, 9))}; "
           "/* rotation of frame i' in frame (i-1)' at q_i = 0, row-major */",
           f"static const {real} {P}_TRANS[{n}][3] = {_rows(num, chain.translation)}; "
           "/* m, origin of joint i in frame (i-1)' */",
           f"static const {real} {P}_MASS[{n}] = {_rows(num, chain.mass)}; /* kg */",
           f"static const {real} {P}_COM[{n}][3] = {_rows(num, chain.com)}; /* m, centre of mass in frame i' */",
           f"static const {real} {P}_INERTIA[{n}][6] = {_rows(num, inertia)}; "
           "/* kg m^2 about the centre of mass, frame i': xx, xy, xz, yy, yz, zz */",
           f"static const {real} {P}_ARMATURE[{n}] = {_rows(num, chain.armature)}; /* kg m^2, added to D_ii */",
           f"static const {real} {P}_GRAVITY[3] = {_rows(num, chain.gravity)}; /* m/s^2, base frame */"]
    if viscous is not None:
        out.append(f"static const {real} {P}_VISCOUS[{n}] = {_rows(num, viscous)}; /* N m s/rad, F_v */")
    return out


_FRAMES = """
/* Forward kinematics (base frame, spatial vectors about the base origin, linear part first):
 * S[i] = (o_i x a_i, a_i), joint i's motion axis; L[i] = (m, m c_x, m c_y, m c_z, I_xx, I_xy, I_xz,
 * I_yy, I_yz, I_zz), link i's mass, first moment (kg m) and rotational inertia about the base origin. */
static void {p}_frames_(const {real} q[{n}], {real} S[{n}][6], {real} L[{n}][10])
{{
    {real} p00 = {one}, p01 = {zero}, p02 = {zero}, p10 = {zero}, p11 = {one}, p12 = {zero};
    {real} p20 = {zero}, p21 = {zero}, p22 = {one}, pox = {zero}, poy = {zero}, poz = {zero};
    int i;
    for (i = 0; i < {n}; ++i) {{
        const {real} *r = {P}_ROT[i];
        const {real} cq = {cos}(q[i]), sq = {sin}(q[i]);
        const {real} t00 = p00 * r[0] + p01 * r[3] + p02 * r[6];
        const {real} t01 = p00 * r[1] + p01 * r[4] + p02 * r[7];
        const {real} t10 = p10 * r[0] + p11 * r[3] + p12 * r[6];
        const {real} t11 = p10 * r[1] + p11 * r[4] + p12 * r[7];
        const {real} t20 = p20 * r[0] + p21 * r[3] + p22 * r[6];
        const {real} t21 = p20 * r[1] + p21 * r[4] + p22 * r[7];
        const {real} ax = p00 * r[2] + p01 * r[5] + p02 * r[8];
        const {real} ay = p10 * r[2] + p11 * r[5] + p12 * r[8];
        const {real} az = p20 * r[2] + p21 * r[5] + p22 * r[8];
        const {real} px = {P}_TRANS[i][0], py = {P}_TRANS[i][1], pz = {P}_TRANS[i][2];
        const {real} ox = pox + (p00 * px + p01 * py + p02 * pz);
        const {real} oy = poy + (p10 * px + p11 * py + p12 * pz);
        const {real} oz = poz + (p20 * px + p21 * py + p22 * pz);
        const {real} w00 = cq * t00 + sq * t01, w01 = cq * t01 - sq * t00;
        const {real} w10 = cq * t10 + sq * t11, w11 = cq * t11 - sq * t10;
        const {real} w20 = cq * t20 + sq * t21, w21 = cq * t21 - sq * t20;
        const {real} mi = {P}_MASS[i];
        const {real} lcx = {P}_COM[i][0], lcy = {P}_COM[i][1], lcz = {P}_COM[i][2];
        const {real} cx = ox + (w00 * lcx + w01 * lcy + ax * lcz);
        const {real} cy = oy + (w10 * lcx + w11 * lcy + ay * lcz);
        const {real} cz = oz + (w20 * lcx + w21 * lcy + az * lcz);
        const {real} *j = {P}_INERTIA[i]; /* xx, xy, xz, yy, yz, zz */
        /* R J R^T + m (|c|^2 1 - c c^T) */
        const {real} u00 = w00 * j[0] + w01 * j[1] + ax * j[2];
        const {real} u01 = w00 * j[1] + w01 * j[3] + ax * j[4];
        const {real} u02 = w00 * j[2] + w01 * j[4] + ax * j[5];
        const {real} u10 = w10 * j[0] + w11 * j[1] + ay * j[2];
        const {real} u11 = w10 * j[1] + w11 * j[3] + ay * j[4];
        const {real} u12 = w10 * j[2] + w11 * j[4] + ay * j[5];
        const {real} u20 = w20 * j[0] + w21 * j[1] + az * j[2];
        const {real} u21 = w20 * j[1] + w21 * j[3] + az * j[4];
        const {real} u22 = w20 * j[2] + w21 * j[4] + az * j[5];
        const {real} mcx = mi * cx, mcy = mi * cy, mcz = mi * cz;
        S[i][0] = oy * az - oz * ay;
        S[i][1] = oz * ax - ox * az;
        S[i][2] = ox * ay - oy * ax;
        S[i][3] = ax;
        S[i][4] = ay;
        S[i][5] = az;
        L[i][0] = mi;
        L[i][1] = mcx;
        L[i][2] = mcy;
        L[i][3] = mcz;
        L[i][4] = (u00 * w00 + u01 * w01 + u02 * ax) + (mcy * cy + mcz * cz);
        L[i][5] = (u00 * w10 + u01 * w11 + u02 * ay) - mcx * cy;
        L[i][6] = (u00 * w20 + u01 * w21 + u02 * az) - mcx * cz;
        L[i][7] = (u10 * w10 + u11 * w11 + u12 * ay) + (mcx * cx + mcz * cz);
        L[i][8] = (u10 * w20 + u11 * w21 + u12 * az) - mcy * cz;
        L[i][9] = (u20 * w20 + u21 * w21 + u22 * az) + (mcx * cx + mcy * cy);
        p00 = w00;
        p01 = w01;
        p02 = ax;
        p10 = w10;
        p11 = w11;
        p12 = ay;
        p20 = w20;
        p21 = w21;
        p22 = az;
        pox = ox;
        poy = oy;
        poz = oz;
    }}
}}
"""

_RNEA = """
/* Inverse dynamics without friction: tau = D(q) a + C(q, v) v + G(q) (armature included). */
static void {p}_rnea_rigid_(const {real} q[{n}], const {real} v[{n}], const {real} a[{n}], {real} tau[{n}])
{{
    {real} S[{n}][6], L[{n}][10], F[{n}][6];
    {real} vx = {zero}, vy = {zero}, vz = {zero}, wx = {zero}, wy = {zero}, wz = {zero};
    /* spatial acceleration at the base origin: -gravity */
    {real} lax = -{P}_GRAVITY[0], lay = -{P}_GRAVITY[1], laz = -{P}_GRAVITY[2];
    {real} bx = {zero}, by = {zero}, bz = {zero};
    {real} f0 = {zero}, f1 = {zero}, f2 = {zero}, f3 = {zero}, f4 = {zero}, f5 = {zero};
    int i;
    {p}_frames_(q, S, L);
    for (i = 0; i < {n}; ++i) {{
        const {real} qd = v[i], qdd = a[i];
        const {real} sl0 = S[i][0], sl1 = S[i][1], sl2 = S[i][2];
        const {real} ax = S[i][3], ay = S[i][4], az = S[i][5];
        {real} mi, hx, hy, hz, lx, ly, lz, kx, ky, kz, fx, fy, fz, nx, ny, nz;
        vx = vx + sl0 * qd;
        vy = vy + sl1 * qd;
        vz = vz + sl2 * qd;
        wx = wx + ax * qd;
        wy = wy + ay * qd;
        wz = wz + az * qd;
        lax = lax + sl0 * qdd + ((wy * sl2 - wz * sl1) + (vy * az - vz * ay)) * qd;
        lay = lay + sl1 * qdd + ((wz * sl0 - wx * sl2) + (vz * ax - vx * az)) * qd;
        laz = laz + sl2 * qdd + ((wx * sl1 - wy * sl0) + (vx * ay - vy * ax)) * qd;
        bx = bx + ax * qdd + (wy * az - wz * ay) * qd;
        by = by + ay * qdd + (wz * ax - wx * az) * qd;
        bz = bz + az * qdd + (wx * ay - wy * ax) * qd;
        mi = L[i][0];
        hx = L[i][1];
        hy = L[i][2];
        hz = L[i][3];
        lx = mi * vx + (wy * hz - wz * hy);
        ly = mi * vy + (wz * hx - wx * hz);
        lz = mi * vz + (wx * hy - wy * hx);
        kx = L[i][4] * wx + L[i][5] * wy + L[i][6] * wz + (hy * vz - hz * vy);
        ky = L[i][5] * wx + L[i][7] * wy + L[i][8] * wz + (hz * vx - hx * vz);
        kz = L[i][6] * wx + L[i][8] * wy + L[i][9] * wz + (hx * vy - hy * vx);
        fx = mi * lax + (by * hz - bz * hy);
        fy = mi * lay + (bz * hx - bx * hz);
        fz = mi * laz + (bx * hy - by * hx);
        nx = L[i][4] * bx + L[i][5] * by + L[i][6] * bz + (hy * laz - hz * lay);
        ny = L[i][5] * bx + L[i][7] * by + L[i][8] * bz + (hz * lax - hx * laz);
        nz = L[i][6] * bx + L[i][8] * by + L[i][9] * bz + (hx * lay - hy * lax);
        F[i][0] = fx + (wy * lz - wz * ly);
        F[i][1] = fy + (wz * lx - wx * lz);
        F[i][2] = fz + (wx * ly - wy * lx);
        F[i][3] = nx + ((vy * lz - vz * ly) + (wy * kz - wz * ky));
        F[i][4] = ny + ((vz * lx - vx * lz) + (wz * kx - wx * kz));
        F[i][5] = nz + ((vx * ly - vy * lx) + (wx * ky - wy * kx));
    }}
    for (i = {n} - 1; i >= 0; --i) {{
        f0 += F[i][0];
        f1 += F[i][1];
        f2 += F[i][2];
        f3 += F[i][3];
        f4 += F[i][4];
        f5 += F[i][5];
        tau[i] = ((S[i][0] * f0 + S[i][1] * f1 + S[i][2] * f2 + S[i][3] * f3 + S[i][4] * f4 + S[i][5] * f5)
                  + {P}_ARMATURE[i] * a[i]);
    }}
}}

void {p}_rnea(const {real} q[{nj}], const {real} v[{nj}], const {real} a[{nj}], {real} tau[{nj}])
{{
{rnea_body}}}

void {p}_nonlinear_effects(const {real} q[{nj}], const {real} v[{nj}], {real} h[{nj}])
{{
    static const {real} zero[{n}] = {{{zero}}};
    {p}_rnea(q, v, zero, h);
}}

void {p}_gravity(const {real} q[{nj}], {real} g[{nj}])
{{
    static const {real} zero[{n}] = {{{zero}}};
    {p}_rnea_rigid_(q, zero, zero, g);
}}
"""

_CRBA = """
void {p}_crba(const {real} q[{nj}], {real} M[{nj} * {nj}])
{{
    {real} S[{n}][6], L[{n}][10];
    /* composite inertia of links j..n-1 about the base origin */
    {real} cm = {zero}, h0 = {zero}, h1 = {zero}, h2 = {zero};
    {real} i00 = {zero}, i01 = {zero}, i02 = {zero}, i11 = {zero}, i12 = {zero}, i22 = {zero};
    int i, j;
    {p}_frames_(q, S, L);
    for (j = {n} - 1; j >= 0; --j) {{
        {real} vx, vy, vz, wx, wy, wz, fx, fy, fz, nx, ny, nz;
        cm += L[j][0];
        h0 += L[j][1];
        h1 += L[j][2];
        h2 += L[j][3];
        i00 += L[j][4];
        i01 += L[j][5];
        i02 += L[j][6];
        i11 += L[j][7];
        i12 += L[j][8];
        i22 += L[j][9];
        vx = S[j][0];
        vy = S[j][1];
        vz = S[j][2];
        wx = S[j][3];
        wy = S[j][4];
        wz = S[j][5];
        fx = cm * vx + (wy * h2 - wz * h1);
        fy = cm * vy + (wz * h0 - wx * h2);
        fz = cm * vz + (wx * h1 - wy * h0);
        nx = i00 * wx + i01 * wy + i02 * wz + (h1 * vz - h2 * vy);
        ny = i01 * wx + i11 * wy + i12 * wz + (h2 * vx - h0 * vz);
        nz = i02 * wx + i12 * wy + i22 * wz + (h0 * vy - h1 * vx);
        for (i = 0; i <= j; ++i) {{
            const {real} val = S[i][0] * fx + S[i][1] * fy + S[i][2] * fz + S[i][3] * nx + S[i][4] * ny + S[i][5] * nz;
            M[i * {n} + j] = val;
            M[j * {n} + i] = val;
        }}
        M[j * {n} + j] += {P}_ARMATURE[j];
    }}
}}
"""


def _declarations(p: str, real: str, nj: str) -> str:
    return f"""/* Inverse dynamics: tau = D(q) a + C(q, v) v + G(q) + F_v v (N m); q rad, v rad/s, a rad/s^2. */
void {p}_rnea(const {real} q[{nj}], const {real} v[{nj}], const {real} a[{nj}], {real} tau[{nj}]);

/* h = C(q, v) v + G(q) + F_v v = {p}_rnea(q, v, 0) (N m). */
void {p}_nonlinear_effects(const {real} q[{nj}], const {real} v[{nj}], {real} h[{nj}]);

/* g = G(q) (N m), the torques that hold the arm still at q. */
void {p}_gravity(const {real} q[{nj}], {real} g[{nj}]);

/* M = D(q) (kg m^2), row-major: M[i*{nj} + j] = D_ij; symmetric, armature on the diagonal. */
void {p}_crba(const {real} q[{nj}], {real} M[{nj} * {nj}]);
"""


def chain_dynamics_c(chain: ChainModel, prefix: str, real: Precision = "double", *,
                     viscous: np.ndarray | None = None, nj: str | None = None) -> tuple[str, str]:
    """C99 RNEA, CRBA, gravity and nonlinear effects of a serial revolute chain, constants baked in.

    Parameters
    ----------
    chain : ChainModel
        The chain (e.g. ``nominal_chain(plant)[0]`` or ``chain_from_pinocchio(robot.model)``).
    prefix : str
        C identifier prefix, lower case (``"arm"`` gives ``arm_rnea``, ``ARM_ROT``, ...).
    real : {"double", "float"}
        The C type of every quantity.
    viscous : array_like, shape (n,), N·m·s/rad, optional
        Viscous friction ``F_v`` included in ``p_rnea`` and ``p_nonlinear_effects``
        (not in ``p_gravity``). ``None`` (default): no friction term.
    nj : str, optional
        The name of a macro holding ``n`` to use in the prototypes' array sizes (e.g.
        ``"LADRC_NJ"`` when embedding in a module that defines it); default: the number.

    Returns
    -------
    (source, declarations) : tuple of str
        ``source``: the constants (``static const``), a static kinematics helper and the
        four function definitions; it must follow ``#include <math.h>`` and the
        declarations. ``declarations``: the four prototypes with their comments, for a header.

    Raises
    ------
    InputError
        Bad prefix, precision or ``viscous`` length, a non-finite constant, or a prismatic joint (this
        emitter writes revolute joints only; the compiled dynamics have both).
    """
    if np.any(chain.prismatic):
        raise InputError("C export: the arm has prismatic joints (joints "
                         f"{[int(i) + 1 for i in np.flatnonzero(chain.prismatic)]}); the C dynamics are written for "
                         "revolute joints only")
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise InputError(f"prefix: expected a lower-case C identifier, got {prefix!r}")
    num = _Num(real)
    n = chain.n
    visc = None
    if viscous is not None:
        visc = np.asarray(viscous, dtype=float).reshape(-1)
        if visc.size != n:
            raise InputError(f"viscous: expected {n} values, got {visc.size}")
        if not np.any(visc):
            visc = None
    p, P = prefix, prefix.upper()
    nj = str(n) if nj is None else nj
    if visc is None:
        rnea_body = "    {p}_rnea_rigid_(q, v, a, tau);\n"
    else:
        rnea_body = ("    int i;\n    {p}_rnea_rigid_(q, v, a, tau);\n"
                     "    for (i = 0; i < {n}; ++i) {{\n        tau[i] = tau[i] + {P}_VISCOUS[i] * v[i];\n    }}\n")
    fmt = dict(p=p, P=P, n=n, nj=nj, real=num.real, zero=num.zero(), one=num(1.0),
               cos="cosf" if real == "float" else "cos", sin="sinf" if real == "float" else "sin")
    fmt["rnea_body"] = rnea_body.format(**fmt)
    source = "\n".join(_constants(chain, visc, P, num)) + "\n" + "".join(
        t.format(**fmt) for t in (_FRAMES, _RNEA, _CRBA))
    return source, _declarations(p, num.real, nj)


def dynamics_c_module(chain: ChainModel, *, prefix: str = "arm", precision: Precision = "double",
                      viscous: np.ndarray | None = None, origin: list[str] | None = None) -> CModule:
    """A stand-alone C module ``<prefix>_dynamics.h``/``.c`` of :func:`chain_dynamics_c`.

    The header defines ``<PREFIX>_NJ`` (the number of joints) and declares the four
    functions; ``origin`` lines go into its comment (where the model came from).
    """
    from .. import __version__

    src, decl = chain_dynamics_c(chain, prefix, precision, viscous=viscous, nj=f"{prefix.upper()}_NJ")
    P, n, name = prefix.upper(), chain.n, f"{prefix}_dynamics"
    guard = f"{P}_DYNAMICS_H_INCLUDED"
    friction = ("F_v = 0 (no friction)." if viscous is None or not np.any(viscous) else
                "F_v = [" + ", ".join(f"{float(x):.6g}" for x in np.asarray(viscous, dtype=float)) + "] N m s/rad.")
    doc = [f"{name}.h: rigid-body dynamics of a {n}-joint serial revolute chain, generated by ladrc "
           f"{__version__}. Regenerate, do not edit.", *(origin or []), "",
           "D(q) q'' + C(q, q') q' + G(q) + F_v q' = tau, with the armature on the diagonal of D:",
           "  armature = [" + ", ".join(f"{x:.6g}" for x in chain.armature) + "] kg m^2; " + friction,
           f"{precision} precision; fixed-size stack arrays, no dynamic memory; needs <math.h>.",
           "Recursive Newton-Euler (RNEA) and composite-rigid-body (CRBA) algorithms in the base frame,",
           "the same operations in the same order as ladrc.compiled.dynamics.rnea and crba."]
    header = (f"{_comment(doc)}\n#ifndef {guard}\n#define {guard}\n\n#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
              f"#define {P}_NJ {n} /* joints */\n\n{decl}\n#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n")
    source = (_comment([f"{name}.c: see {name}.h for the model and the API."]) + "\n"
              f'#include "{name}.h"\n#include <math.h>\n\n' + src)
    return CModule("dynamics", precision, f"{name}.h", f"{name}.c", header, source)
