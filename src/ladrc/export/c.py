"""C99 code generation for the joint controllers (LADRC and PID).

:func:`c_module` turns a constructed controller (:class:`~ladrc.controllers.LADRC`
or :class:`~ladrc.controllers.PID`) into one header and one source file that do,
sample for sample, what the controller's ``update`` does: the gains, the sample
time and the actuator limits are baked in as named ``static const`` arrays, the
state is a plain struct, and there is no dynamic memory and no dependency beyond
``<math.h>`` (only for ``HUGE_VAL``, when a limit is infinite).

A LADRC with a model (``model = "gravity"`` or ``"inverse-dynamics"``) or with
``b0 = "scheduled"`` carries its nominal model: the serial-chain RNEA/CRBA of
:func:`~ladrc.export.dynamics_c.chain_dynamics_c` for the controller's ``nominal`` arm
(``ladrc_model_rnea``, ``ladrc_model_nonlinear_effects``, ``ladrc_model_gravity``,
``ladrc_model_crba``, declared in the header), evaluated at the measured ``q`` and
the observer's ``z2`` every sample, with fixed-size stack arrays (no dynamic memory).

The generated code repeats the Python controller's floating-point operations in
the same order, and every constant is written with the shortest decimal that
reads back as the same double, so the ``double`` module reproduces the Python
torques to rounding (the test suite measures bit-for-bit equality on x86-64 with
``-std=c99``; with a model, the nominal dynamics are those of the compiled engine
where the Python controller calls Pinocchio, and the torques agree to about 1e-13
of full scale; a compiler that contracts ``a*b + c`` into fused multiply-adds,
e.g. with ``-ffp-contract=fast`` on a target with FMA, still gives the same
controller to about 1e-15 relative). The ``float`` module rounds the same
constants to single precision.

The API (``PREFIX`` is ``LADRC``/``ladrc`` or ``PID``/``pid``; ``real`` is
``double`` or ``float``)::

    #define PREFIX_NJ n                         /* joints */
    #define PREFIX_SAMPLE_TIME h                /* s: call PREFIX_step once every h */
    typedef struct { ... } prefix_state;        /* plain fields, see the header */
    void prefix_reset(prefix_state *s, const real q0[PREFIX_NJ], const real v0[PREFIX_NJ]);
    void prefix_step(prefix_state *s, const real q[PREFIX_NJ], const real q_ref[PREFIX_NJ],
                     const real v_ref[PREFIX_NJ], const real a_ref[PREFIX_NJ], real tau[PREFIX_NJ]);
"""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..controllers import LADRC, PID
from ..errors import InputError

Precision = Literal["double", "float"]
#: The smallest normal and the largest finite single-precision numbers (C's FLT_MIN, FLT_MAX).
FLT_MIN, FLT_MAX = float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)
PRECISIONS: tuple[Precision, ...] = ("double", "float")


@dataclass(frozen=True)
class CModule:
    """A generated C module: file names and their text.

    Attributes
    ----------
    kind : {"ladrc", "pid"}
        The controller type; also the C prefix (``ladrc_step``, ``PID_NJ``, ...).
    precision : {"double", "float"}
    header_name, source_name : str
        ``"ladrc.h"``/``"ladrc.c"`` or ``"pid.h"``/``"pid.c"``.
    header, source : str
        The files' text.
    """

    kind: str
    precision: Precision
    header_name: str
    source_name: str
    header: str
    source: str
    files: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "files", {self.header_name: self.header, self.source_name: self.source})


class _Num:
    """Formats numbers as C literals of one precision."""

    def __init__(self, precision: Precision) -> None:
        if precision not in PRECISIONS:
            raise InputError(f"precision: expected 'double' or 'float', got {precision!r}")
        self.real = precision
        self.suffix = "f" if precision == "float" else ""
        self.huge = "HUGE_VALF" if precision == "float" else "HUGE_VAL"
        self.uses_math = False

    def __call__(self, x: float) -> str:
        x = float(x)
        if x == math.inf:
            self.uses_math = True
            return self.huge
        if x == -math.inf:
            self.uses_math = True
            return f"-{self.huge}"
        if not math.isfinite(x):
            raise InputError(f"export: cannot write the non-finite constant {x!r} as C")
        if self.real == "float" and x != 0 and not FLT_MIN <= abs(x) <= FLT_MAX:
            raise InputError(f"export-c --float: the constant {x!r} is outside float's range (normal numbers "
                             f"{FLT_MIN:.4g} to {FLT_MAX:.4g}; it would become {'inf' if abs(x) > FLT_MAX else '0'}): "
                             f"export in double precision (without --float) or change the scenario")
        text = repr(x)  # shortest decimal that reads back as the same double
        if "e" not in text and "." not in text:
            text += ".0"
        return text + self.suffix

    def zero(self) -> str:
        return "0.0" + self.suffix

    def array(self, name: str, values, nj: str, comment: str) -> str:
        try:
            body = ", ".join(self(v) for v in np.asarray(values, dtype=float))
        except InputError as exc:
            raise InputError(f"{name}: {exc}") from None
        return f"static const {self.real} {name}[{nj}] = {{{body}}}; /* {comment} */"


def _fmt_list(values) -> str:
    return "[" + ", ".join(f"{float(v):.6g}" for v in np.asarray(values, dtype=float)) + "]"


def _table(headers: list[str], columns: list[list[str]]) -> list[str]:
    """Rows of a fixed-width text table (for comments)."""
    widths = [max(len(h), *(len(c) for c in col)) for h, col in zip(headers, columns)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip()]
    for i in range(len(columns[0])):
        lines.append("  ".join(col[i].ljust(w) for col, w in zip(columns, widths)).rstrip())
    return lines


def _comment(lines: list[str]) -> str:
    out = ["/*"]
    out += [(" * " + line).rstrip() for line in lines]
    out.append(" */")
    return "\n".join(out)


def _step_signature(p: str, real: str, nj: str) -> str:
    """The ``<p>_step`` prototype (no trailing ``;``), shared by the header and the source."""
    pad = " " * (len(p) + 11)
    return (f"void {p}_step({p}_state *s, const {real} q[{nj}],\n"
            f"{pad}const {real} q_ref[{nj}], const {real} v_ref[{nj}],\n"
            f"{pad}const {real} a_ref[{nj}], {real} tau[{nj}])")


def _header(prefix: str, n: int, h: float, num: _Num, doc: list[str], state_fields: list[tuple[str, str]],
            reset_doc: list[str], step_doc: list[str], extra: str = "") -> str:
    P, p, real = prefix.upper(), prefix.lower(), num.real
    guard = f"{P}_H_INCLUDED"
    fields = "\n".join(f"    {decl:<28} /* {what} */" for decl, what in state_fields)
    nj = f"{P}_NJ"
    return f"""{_comment(doc)}
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define {P}_NJ {n}                      /* joints */
#define {P}_SAMPLE_TIME {num(h)}        /* s: call {p}_step() once every {P}_SAMPLE_TIME */

/* Controller state: plain fields, safe to copy, inspect or log. */
typedef struct {{
{fields}
}} {p}_state;

{_comment(reset_doc)}
void {p}_reset({p}_state *s, const {real} q0[{nj}], const {real} v0[{nj}]);

{_comment(step_doc)}
{_step_signature(p, real, nj)};
{extra}
#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""


def _limit_function(P: str, p: str, num: _Num) -> str:
    real = num.real
    return f"""/* Actuator limits (as ladrc.controllers.limits): rate first, then magnitude,
 *   tau(k) = clip(tau(k-1) + clip(tau_cmd - tau(k-1), +-rate*h), +-limit), tau(-1) = 0. */
static {real} {p}_limit_(int j, {real} tau_cmd, {real} tau_prev)
{{
    const {real} step = {P}_RATE_LIMIT[j] * {P}_H;
    {real} d = tau_cmd - tau_prev;
    {real} t;
    if (d < -step) {{
        d = -step;
    }}
    if (d > step) {{
        d = step;
    }}
    t = tau_prev + d;
    if (t < -{P}_TORQUE_LIMIT[j]) {{
        t = -{P}_TORQUE_LIMIT[j];
    }}
    if (t > {P}_TORQUE_LIMIT[j]) {{
        t = {P}_TORQUE_LIMIT[j];
    }}
    return t;
}}
"""


def _limits_lines(ctrl, num: _Num, P: str) -> list[str]:
    if ctrl.limits is None:
        return []
    return [num.array(f"{P}_TORQUE_LIMIT", ctrl.limits.torque_limit, f"{P}_NJ", "N m, |tau| <= limit"),
            num.array(f"{P}_RATE_LIMIT", ctrl.limits.rate_limit, f"{P}_NJ", "N m/s, |tau(k) - tau(k-1)| <= rate*h")]


def _limits_doc(ctrl) -> list[str]:
    if ctrl.limits is None:
        return ["Actuator limits: none (the torque is the control law's command)."]
    return ["Actuator limits (rate first, then magnitude, from tau(-1) = 0):",
            f"  torque_limit      = {_fmt_list(ctrl.limits.torque_limit)} N m",
            f"  torque_rate_limit = {_fmt_list(ctrl.limits.rate_limit)} N m/s"]


#: The C prefix of the nominal model's functions inside an exported model-aware LADRC.
MODEL_PREFIX = "ladrc_model"

_LAWS = {
    False: "tau = (K_p (q_ref - z1) - K_d z2 - z3) / b0   (the paper's law, eq. 10-12 with 1/b0)",
    True: "tau = (a_ref + K_p (q_ref - z1) + K_d (v_ref - z2) - z3) / b0   (tracking law, feedforward = true)",
}


def _law_lines(c: LADRC) -> list[str]:
    """The control law, as the header states it."""
    u0 = ("u0 = a_ref + K_p (q_ref - z1) + K_d (v_ref - z2)   (feedforward = true)" if c.feedforward
          else "u0 = K_p (q_ref - z1) - K_d z2   (the paper's law)")
    b0 = "b0_j = [D^(q)^-1]_jj, recomputed every sample at the measured q (b0 = \"scheduled\")" \
        if c.scheduled_b0 else "b0 constant (below)"
    if c.model == "none" and not c.scheduled_b0:
        return [f"  {_LAWS[c.feedforward]}"]
    if c.model == "none":
        return [f"  tau = (u0 - z3) / b0,  {u0},", f"  {b0}; the LESO is driven by tau."]
    if c.model == "gravity":
        return [f"  tau = (u0 - z3) / b0 + k,  k = G^(q) + F^_v z2,  {u0},", f"  {b0};",
                "  the LESO is driven by tau - k, so z3 estimates what the model misses (model = \"gravity\")."]
    return ["  tau = D^(q) (u0 - z3) + n^(q, z2),  n^ = C^(q, z2) z2 + G^(q) + F^_v z2",
            "  (model = \"inverse-dynamics\"),"
            f"  {u0};",
            "  the LESO is driven by the commanded acceleration u0 - z3 with unit gain (b0 = 1), corrected",
            "  by (tau - tau_cmd) / D^_jj where a limit cuts the torque; z3 estimates the residual acceleration."]


def _nominal_doc(c: LADRC) -> list[str]:
    m = c.nominal
    return ["The nominal model (D^, C^, G^, F^_v; the functions " + MODEL_PREFIX + "_* below): the controller's",
            f"model of the arm ({m.name}, {c.n} revolute joints), its constants baked in; armature",
            "[" + ", ".join(f"{x:.6g}" for x in m.armature) + "] kg m^2 on D's diagonal,",
            "F_v = [" + ", ".join(f"{x:.6g}" for x in m.viscous_friction) + "] N m s/rad. Evaluated at the measured q",
            "and the observer's z2 (no differentiation of the measurement)."]


def _ladrc_model_step(c: LADRC, num: _Num, viscous: bool) -> str:
    """The ``ladrc_step`` body of a LADRC with a model or a scheduled ``b0``: the observer on every
    joint, the schedule, the model terms, then the law (as ladrc_observe, ladrc_schedule_b0 and
    ladrc_law of :mod:`ladrc.controllers.ladrc`, the same operations in the same order)."""
    P, real, z, m = "LADRC", num.real, num.zero(), MODEL_PREFIX
    sched, mode = c.scheduled_b0, c.model
    need_m = sched or mode == "inverse-dynamics"
    g1, g2, b0 = (("s->g1[j]", "s->g2[j]", "s->b0[j]") if sched else ("LADRC_G1[j]", "LADRC_G2[j]", "LADRC_B0[j]"))
    decl = [f"    {real} a[{P}_NJ];  /* commanded acceleration u0 - z3, rad/s^2 */"]
    if need_m:
        decl.append(f"    {real} M[{P}_NJ * {P}_NJ];  /* D^(q), kg m^2, row-major */")
    if mode != "none":
        decl.append(f"    {real} k[{P}_NJ];  /* model torque, N m */")
    decl.append("    int j;" if mode != "inverse-dynamics" else "    int i, j;")
    lines = [*decl]
    if not c.feedforward:
        lines += ["    (void)v_ref;", "    (void)a_ref;"]
    lines += [f"    for (j = 0; j < {P}_NJ; ++j) {{",
              f"        {real} innovation;",
              "        if (s->started) {",
              "            /* predict: z = Phi z + Gamma u_prev (exact ZOH of the extended double integrator) */",
              f"            const {real} z1 = s->z1[j], z2 = s->z2[j], z3 = s->z3[j];",
              f"            s->z1[j] = z1 + {P}_H * z2 + {P}_HALF_H2 * z3 + {g1} * s->u_prev[j];",
              f"            s->z2[j] = z2 + {P}_H * z3 + {g2} * s->u_prev[j];",
              "        }",
              "        /* correct with the measured angle (current form: this sample's measurement) */",
              "        innovation = q[j] - s->z1[j];",
              "        s->z1[j] = s->z1[j] + LADRC_L1[j] * innovation;",
              "        s->z2[j] = s->z2[j] + LADRC_L2[j] * innovation;",
              "        s->z3[j] = s->z3[j] + LADRC_L3[j] * innovation;",
              "    }"]
    if need_m:
        lines.append(f"    {m}_crba(q, M);")
    if sched:
        lines += ["    ladrc_schedule_b0_(s, M);  /* this sample's b0, g1, g2 (the next prediction uses them) */"]
    if mode == "gravity":
        lines.append(f"    {m}_gravity(q, k);")
        if viscous:  # + F^_v z2 (with F^_v = 0 the Python controller adds exact zeros)
            lines += [f"    for (j = 0; j < {P}_NJ; ++j) {{",
                      f"        k[j] = k[j] + {m.upper()}_VISCOUS[j] * s->z2[j];", "    }"]
    elif mode == "inverse-dynamics":
        lines.append(f"    {m}_nonlinear_effects(q, s->z2, k);  /* n^(q, z2), F^_v z2 included */")
    if mode != "none":
        lines += [f"    for (j = 0; j < {P}_NJ; ++j) {{", "        s->tau_model[j] = k[j];", "    }"]
    lines += ["    /* control law */", f"    for (j = 0; j < {P}_NJ; ++j) {{",
              f"        {real} u0 = LADRC_KP[j] * (q_ref[j] - s->z1[j]) - LADRC_KD[j] * s->z2[j];"]
    if c.feedforward:
        lines += [f"        u0 = u0 + LADRC_KD[j] * (v_ref != NULL ? v_ref[j] : {z});",
                  f"        u0 = u0 + (a_ref != NULL ? a_ref[j] : {z});"]
    lines += ["        a[j] = u0 - s->z3[j];", "    }",
              f"    for (j = 0; j < {P}_NJ; ++j) {{", f"        {real} cmd, t;"]
    if mode == "inverse-dynamics":
        lines += ["        cmd = k[j];",
                  f"        for (i = 0; i < {P}_NJ; ++i) {{",
                  f"            cmd = cmd + M[j * {P}_NJ + i] * a[i];",
                  "        }"]
    elif mode == "gravity":
        lines.append(f"        cmd = a[j] / {b0} + k[j];")
    else:
        lines.append(f"        cmd = a[j] / {b0};")
    lines.append("        t = ladrc_limit_(j, cmd, s->tau[j]);" if c.limits is not None else "        t = cmd;")
    lines += ["        s->tau_cmd[j] = cmd;", "        s->tau[j] = t;"]
    fed = "t" if c.anti_windup else "cmd"
    if mode == "inverse-dynamics":  # the applied acceleration, to first order in the limit's cut
        lines.append(f"        s->u_prev[j] = a[j] + ({fed} - cmd) / M[j * {P}_NJ + j];")
    elif mode == "gravity":
        lines.append(f"        s->u_prev[j] = {fed} - k[j];")
    else:
        lines.append(f"        s->u_prev[j] = {fed};")
    lines += ["        tau[j] = t;", "    }", "    s->started = 1;"]
    return "\n".join(lines) + "\n"


def _schedule_function(num: _Num) -> str:
    real, sqrt = num.real, "sqrtf" if num.real == "float" else "sqrt"
    one, z = num(1.0), num.zero()
    return f"""
/* b0 = "scheduled": b0_j = [D^-1]_jj = |L^-1 e_j|^2 with D = L L^T (Cholesky), as ladrc_schedule_b0. */
static void ladrc_schedule_b0_(ladrc_state *s, const {real} D[LADRC_NJ * LADRC_NJ])
{{
    {real} c[LADRC_NJ][LADRC_NJ], x[LADRC_NJ];
    int i, j, m, r;
    for (j = 0; j < LADRC_NJ; ++j) {{
        for (i = 0; i <= j; ++i) {{
            {real} acc = D[j * LADRC_NJ + i];
            for (m = 0; m < i; ++m) {{
                acc = acc - c[j][m] * c[i][m];
            }}
            c[j][i] = i == j ? {sqrt}(acc) : acc / c[i][i];
        }}
    }}
    for (j = 0; j < LADRC_NJ; ++j) {{
        {real} total = {z};
        for (r = j; r < LADRC_NJ; ++r) {{  /* x = L^-1 e_j by forward substitution (x_r = 0 for r < j) */
            {real} acc = r == j ? {one} : {z};
            for (m = j; m < r; ++m) {{
                acc = acc - c[r][m] * x[m];
            }}
            x[r] = acc / c[r][r];
            total = total + x[r] * x[r];
        }}
        s->b0[j] = total;
        s->g1[j] = LADRC_HALF_H2 * total;
        s->g2[j] = LADRC_H * total;
    }}
}}
"""


def _ladrc_module(c: LADRC, num: _Num, origin: list[str], version: str) -> CModule:
    P, p, real, z = "LADRC", "ladrc", num.real, num.zero()
    n, h = c.n, c.sample_time
    g1 = 0.5 * h * h * c.b0  # exactly the Python controller's _g1 and _g2
    g2 = h * c.b0
    modeled = c.model != "none" or c.scheduled_b0
    joints = [str(j + 1) for j in range(n)]
    fmt = lambda a: [f"{float(v):.6g}" for v in a]  # noqa: E731
    b0_head = ("b0(q0) [1/(kg m^2)]" if c.scheduled_b0 else
               "b0 [1]" if c.model == "inverse-dynamics" else "b0 [1/(kg m^2)]")
    table = _table(["joint", "wc [rad/s]", "wo [rad/s]", "xi", b0_head, "K_p [1/s^2]", "K_d [1/s]"],
                   [joints, fmt(c.wc), fmt(c.wo), fmt(c.xi), fmt(c.b0), fmt(c.kp), fmt(c.kd)])
    if c.model == "none":
        fed_what = "the applied torque" if c.anti_windup else "the unlimited command"
    elif c.model == "gravity":
        fed_what = ("the applied torque minus the model torque" if c.anti_windup
                    else "the command minus the model torque")
    else:
        fed_what = ("the commanded acceleration, corrected for the limits' cut" if c.anti_windup
                    else "the commanded acceleration (anti_windup = false)")
    doc = [f"{p}.h: per-joint LADRC, generated by ladrc {version} (`ladrc export-c`). Regenerate, do not edit.",
           *origin, "",
           f"{n} joints, sample time h = {h!r} s, {real} precision, model = \"{c.model}\""
           + (", b0 = \"scheduled\"." if c.scheduled_b0 else "."),
           "Per joint: a third-order discrete LESO in zero-order-hold current form (Miklosovic,",
           "Radke & Gao 2006) estimating z = [q, dq/dt, f], poles at exp(-wo h), and the law",
           *_law_lines(c),
           "with K_p = wc^2, K_d = 2 xi wc:", *table,
           "Observer gains L = [1 - beta^3, 1.5 (1 - beta)^2 (1 + beta) / h, (1 - beta)^3 / h^2],",
           f"beta = exp(-wo h). The observer is fed {fed_what}"
           + (" (anti-windup)." if c.anti_windup and c.model == "none" else "."),
           *_limits_doc(c),
           *(_nominal_doc(c) if modeled else []),
           "Units: rad, rad/s, rad/s^2, N m. This is the controller of ladrc.controllers.LADRC.update,",
           "with the same floating-point operations in the same order"
           + (";" if modeled else "."),
           *(["the nominal model's are those of ladrc.compiled.dynamics (Python's reference engine",
              "calls Pinocchio: equal to rounding)."] if modeled else [])]
    u_prev_what = ("commanded acceleration the next prediction uses, rad/s^2" if c.model == "inverse-dynamics"
                   else "observer input the next prediction uses (torque minus model torque), N m"
                   if c.model == "gravity" else "torque the next prediction uses, N m")
    fields = [(f"{real} z1[{P}_NJ];", "observer: angle estimate, rad"),
              (f"{real} z2[{P}_NJ];", "observer: velocity estimate, rad/s"),
              (f"{real} z3[{P}_NJ];", "observer: total disturbance estimate, rad/s^2"),
              (f"{real} u_prev[{P}_NJ];", u_prev_what),
              (f"{real} tau[{P}_NJ];", "torque applied at the last step, N m"),
              (f"{real} tau_cmd[{P}_NJ];", "control law's command at the last step (before limits), N m")]
    if c.model != "none":
        fields.append((f"{real} tau_model[{P}_NJ];", "model torque k (gravity) or n^ (inverse dynamics), N m"))
    if c.scheduled_b0:
        fields += [(f"{real} b0[{P}_NJ];", "scheduled b0 of the last step, 1/(kg m^2)"),
                   (f"{real} g1[{P}_NJ];", "h^2 b0 / 2 of the last step"),
                   (f"{real} g2[{P}_NJ];", "h b0 of the last step")]
    fields.append(("int started;", "0 until the first step after a reset"))
    reset_doc = ["Start the observer at the measured state: z = [q0, v0, 0], no peaking.",
                 "q0: measured angles (rad); v0: velocities (rad/s), NULL for zero. Call before the first step."]
    step_doc = ["One controller sample: read the angles q (rad, as measured), the reference q_ref (rad),",
                "v_ref (rad/s), a_ref (rad/s^2) and write the torque to apply until the next sample, tau (N m).",
                ("v_ref and a_ref feed the tracking law; NULL means zero." if c.feedforward else
                 "v_ref and a_ref are unused by the paper's law (NULL allowed)."),
                "tau may not alias the inputs."]
    consts = [f"static const {real} {P}_H = {num(h)}; /* s, sample time */",
              f"static const {real} {P}_HALF_H2 = {num(0.5 * h * h)}; /* s^2, h^2/2 */",
              num.array(f"{P}_KP", c.kp, f"{P}_NJ", "1/s^2, K_p = wc^2" if c.pd_gains == "paper"
                        else "1/s^2, K_p from the exact ZOH pole mapping of wc, xi"),
              num.array(f"{P}_KD", c.kd, f"{P}_NJ", "1/s, K_d = 2 xi wc" if c.pd_gains == "paper"
                        else "1/s, K_d from the exact ZOH pole mapping of wc, xi"),
              *([] if c.model == "inverse-dynamics" else  # b0 = 1: in G1, G2 only
                [num.array(f"{P}_B0", c.b0, f"{P}_NJ", "1/(kg m^2), nominal input gain" if not c.scheduled_b0
                           else "1/(kg m^2), b0 at q0: the first prediction's gain")]),
              num.array(f"{P}_L1", c.L[0], f"{P}_NJ", "1, 1 - beta^3"),
              num.array(f"{P}_L2", c.L[1], f"{P}_NJ", "1/s, 1.5 (1 - beta)^2 (1 + beta) / h"),
              num.array(f"{P}_L3", c.L[2], f"{P}_NJ", "1/s^2, (1 - beta)^3 / h^2"),
              num.array(f"{P}_G1", g1, f"{P}_NJ", "h^2 b0 / 2: input gain of the z1 prediction"),
              num.array(f"{P}_G2", g2, f"{P}_NJ", "h b0: input gain of the z2 prediction"),
              *_limits_lines(c, num, P)]
    extra, model_source = "", ""
    if modeled:
        from ..compiled.model import chain_from_pinocchio
        from .dynamics_c import chain_dynamics_c

        viscous = np.asarray(c.nominal.viscous_friction, dtype=float)
        model_source, decl = chain_dynamics_c(chain_from_pinocchio(c.nominal.model), MODEL_PREFIX, num.real,
                                              viscous=viscous, nj=f"{P}_NJ")
        extra = ("\n/* The controller's nominal model (constants in ladrc.c); usable on their own. */\n" + decl)
        has_viscous = bool(np.any(viscous))
    header = _header(p, n, h, num, doc, fields, reset_doc, step_doc, extra)
    if modeled:
        body_step = _ladrc_model_step(c, num, has_viscous)
        reset_extra = ("".join(f"        s->{f}[j] = {z};\n" for f in ("tau_model",) if c.model != "none")
                       + ("        s->b0[j] = LADRC_B0[j];\n        s->g1[j] = LADRC_G1[j];\n"
                          "        s->g2[j] = LADRC_G2[j];\n" if c.scheduled_b0 else ""))
    else:
        reset_extra = ""
        if c.feedforward:
            u0 = ("        u0 = LADRC_KP[j] * (q_ref[j] - s->z1[j]) - LADRC_KD[j] * s->z2[j];\n"
                  "        u0 = u0 + LADRC_KD[j] * (v_ref != NULL ? v_ref[j] : " + z + ");\n"
                  "        u0 = u0 + (a_ref != NULL ? a_ref[j] : " + z + ");\n")
            unused = ""
        else:
            u0 = "        u0 = LADRC_KP[j] * (q_ref[j] - s->z1[j]) - LADRC_KD[j] * s->z2[j];\n"
            unused = "    (void)v_ref;\n    (void)a_ref;\n"
        apply = "        t = cmd;\n" if c.limits is None else "        t = ladrc_limit_(j, cmd, s->tau[j]);\n"
        feed = "t" if c.anti_windup else "cmd"
        body_step = f"""    int j;
{unused}    for (j = 0; j < {P}_NJ; ++j) {{
        {real} innovation, u0, cmd, t;
        if (s->started) {{
            /* predict: z = Phi z + Gamma u_prev (exact ZOH of the extended double integrator) */
            const {real} z1 = s->z1[j], z2 = s->z2[j], z3 = s->z3[j];
            s->z1[j] = z1 + {P}_H * z2 + {P}_HALF_H2 * z3 + {P}_G1[j] * s->u_prev[j];
            s->z2[j] = z2 + {P}_H * z3 + {P}_G2[j] * s->u_prev[j];
        }}
        /* correct with the measured angle (current form: this sample's measurement) */
        innovation = q[j] - s->z1[j];
        s->z1[j] = s->z1[j] + {P}_L1[j] * innovation;
        s->z2[j] = s->z2[j] + {P}_L2[j] * innovation;
        s->z3[j] = s->z3[j] + {P}_L3[j] * innovation;
        /* control law */
{u0}        cmd = (u0 - s->z3[j]) / {P}_B0[j];
{apply}        s->tau_cmd[j] = cmd;
        s->tau[j] = t;
        s->u_prev[j] = {feed};
        tau[j] = t;
    }}
    s->started = 1;
"""
    includes = [f'#include "{p}.h"', "#include <stddef.h>"]
    if modeled:
        includes.append("#include <math.h>")
        num.uses_math = False  # included above
    helpers = (_limit_function(P, p, num) if c.limits is not None else "") + (
        _schedule_function(num) if c.scheduled_b0 else "")
    body = f"""{helpers}
void {p}_reset({p}_state *s, const {real} q0[{P}_NJ], const {real} v0[{P}_NJ])
{{
    int j;
    for (j = 0; j < {P}_NJ; ++j) {{
        s->z1[j] = q0[j];
        s->z2[j] = v0 != NULL ? v0[j] : {z};
        s->z3[j] = {z};
        s->u_prev[j] = {z};
        s->tau[j] = {z};
        s->tau_cmd[j] = {z};
{reset_extra}    }}
    s->started = 0;
}}

{_step_signature(p, real, P + "_NJ")}
{{
{body_step}}}
"""
    if model_source:
        body = "\n/* ---- the nominal model (ladrc.export.dynamics_c) ---- */\n" + model_source + body
    source = _source(p, doc[0].replace(".h:", ".c:"), includes, consts, num, body)
    return CModule("ladrc", num.real, f"{p}.h", f"{p}.c", header, source)


def _pid_module(c: PID, num: _Num, origin: list[str], version: str) -> CModule:
    P, p, real, z = "PID", "pid", num.real, num.zero()
    n, h = c.n, c.sample_time
    joints = [str(j + 1) for j in range(n)]
    fmt = lambda a: [f"{float(v):.6g}" for v in a]  # noqa: E731
    ilim = c.integral_limit
    cols = [joints, fmt(c.kp), fmt(c.ki), fmt(c.kd)]
    heads = ["joint", "K_p [N m/rad]", "K_i [N m/(rad s)]", "K_d [N m s/rad]"]
    if ilim is not None:
        heads.append("integral_limit [N m]")
        cols.append(fmt(ilim))
    on_error = c.derivative == "error"
    doc = [f"{p}.h: per-joint discrete PID, generated by ladrc {version} (`ladrc export-c`). Regenerate, do not edit.",
           *origin, "",
           f"{n} joints, sample time h = {h!r} s, {real} precision. With e = q_ref - q:",
           "  I(k) = I(k-1) + h e(k)" + ("   clamped to |K_i I| <= integral_limit" if ilim is not None else ""),
           ("  D(k) = (e(k) - e(k-1)) / h,  first sample: v_ref - v0" if on_error else
            "  D(k) = -(q(k) - q(k-1)) / h,  first sample: -v0  (derivative on the measurement)"),
           "  tau  = K_p e + K_i I + K_d D", *_table(heads, cols),
           *_limits_doc(c),
           *(["While the command is limited in the direction the error pushes, I is frozen (conditional",
              "integration)."] if c.limits is not None else []),
           "Units: rad, rad/s, N m. This is the controller of ladrc.controllers.PID.update, with the same",
           "floating-point operations in the same order."]
    fields = [(f"{real} integral[{P}_NJ];", "I: integral of the error, rad s"),
              (f"{real} prev[{P}_NJ];", "last differentiated signal (e or -q), rad"),
              (f"{real} v0[{P}_NJ];", "initial velocity, for the first derivative, rad/s"),
              (f"{real} tau[{P}_NJ];", "torque applied at the last step, N m"),
              (f"{real} tau_cmd[{P}_NJ];", "PID command at the last step (before limits), N m"),
              ("int started;", "0 until the first step after a reset")]
    reset_doc = ["Clear the integral and remember v0 (rad/s; NULL for zero) for the first derivative.",
                 "q0 (rad) is part of the contract and unused. Call before the first step."]
    step_doc = ["One controller sample: measured angles q (rad), reference q_ref (rad) and v_ref (rad/s)",
                "in, torque to apply until the next sample tau (N m) out. v_ref is used at the first sample",
                "only (NULL means zero); a_ref is unused (NULL allowed). tau may not alias the inputs."]
    header = _header(p, n, h, num, doc, fields, reset_doc, step_doc)
    consts = [f"static const {real} {P}_H = {num(h)}; /* s, sample time */",
              num.array(f"{P}_KP", c.kp, f"{P}_NJ", "N m/rad"),
              num.array(f"{P}_KI", c.ki, f"{P}_NJ", "N m/(rad s)"),
              num.array(f"{P}_KD", c.kd, f"{P}_NJ", "N m s/rad")]
    if ilim is not None:
        with np.errstate(divide="ignore"):  # the PID's own bound: integral_limit / K_i, inf where K_i = 0
            i_max = np.where(c.ki > 0, ilim / np.where(c.ki > 0, c.ki, 1.0), np.inf)
        consts.append(num.array(f"{P}_I_MAX", i_max, f"{P}_NJ",
                                f"rad s, |I| <= integral_limit / K_i ({num.huge} where K_i = 0)"))
        clamp = ("        if (s->integral[j] < -PID_I_MAX[j]) {\n            s->integral[j] = -PID_I_MAX[j];\n        }\n"
                 "        if (s->integral[j] > PID_I_MAX[j]) {\n            s->integral[j] = PID_I_MAX[j];\n        }\n")
    else:
        clamp = ""
    consts += _limits_lines(c, num, P)
    signal = "e" if on_error else "-q[j]"
    first = (f"(v_ref != NULL ? v_ref[j] : {z}) - s->v0[j]" if on_error else "-s->v0[j]")
    unused = "    (void)a_ref;\n" + ("" if on_error else "    (void)v_ref;\n")
    if c.limits is None:
        apply = "        t = cmd;\n"
        sign = ""
    else:
        apply = ("        t = pid_limit_(j, cmd, s->tau[j]);\n"
                 "        if (t != cmd && pid_sign_(e) == pid_sign_(cmd - t)) {\n"
                 "            /* limited in the direction the error pushes: freeze the integral */\n"
                 "            s->integral[j] = i_prev;\n"
                 "            cmd = PID_KP[j] * e + PID_KI[j] * s->integral[j] + PID_KD[j] * d;\n"
                 "            t = pid_limit_(j, cmd, s->tau[j]);\n"
                 "        }\n")
        sign = (f"\nstatic int pid_sign_({real} x)\n{{\n    return (x > {z}) - (x < {z});\n}}\n")
    i_prev_decl = f"        {real} i_prev;\n" if c.limits is not None else ""
    i_prev_set = "        i_prev = s->integral[j];\n" if c.limits is not None else ""
    body = f"""{_limit_function(P, p, num) if c.limits is not None else ""}{sign}
void {p}_reset({p}_state *s, const {real} q0[{P}_NJ], const {real} v0[{P}_NJ])
{{
    int j;
    (void)q0;
    for (j = 0; j < {P}_NJ; ++j) {{
        s->integral[j] = {z};
        s->prev[j] = {z};
        s->v0[j] = v0 != NULL ? v0[j] : {z};
        s->tau[j] = {z};
        s->tau_cmd[j] = {z};
    }}
    s->started = 0;
}}

{_step_signature(p, real, P + "_NJ")}
{{
    int j;
{unused}    for (j = 0; j < {P}_NJ; ++j) {{
        const {real} e = q_ref[j] - q[j];
        const {real} sig = {signal};
        {real} d, cmd, t;
{i_prev_decl}        if (s->started) {{
            d = (sig - s->prev[j]) / {P}_H;
        }} else {{
            d = {first}; /* no previous sample: the known initial rate */
        }}
        s->prev[j] = sig;
{i_prev_set}        s->integral[j] = s->integral[j] + {P}_H * e;
{clamp}        cmd = PID_KP[j] * e + PID_KI[j] * s->integral[j] + PID_KD[j] * d;
{apply}        s->tau_cmd[j] = cmd;
        s->tau[j] = t;
        tau[j] = t;
    }}
    s->started = 1;
}}
"""
    includes = [f'#include "{p}.h"', "#include <stddef.h>"]
    source = _source(p, doc[0].replace(".h:", ".c:"), includes, consts, num, body)
    return CModule("pid", num.real, f"{p}.h", f"{p}.c", header, source)


def _source(p: str, title: str, includes: list[str], consts: list[str], num: _Num, body: str) -> str:
    if num.uses_math:
        includes = [*includes, "#include <math.h> /* HUGE_VAL: an infinite limit means none */"]
    return (_comment([title, f"See {p}.h for the gains, their origin and the API."]) + "\n"
            + "\n".join(includes) + "\n\n" + "\n".join(consts) + "\n" + body)


def c_module(controller: LADRC | PID, *, precision: Precision = "double", origin: list[str] | None = None) -> CModule:
    """Generate the C99 module of a controller, its gains, sample time and limits baked in.

    Parameters
    ----------
    controller : LADRC or PID
        A constructed controller (its state is not used: the C code starts from
        ``prefix_reset``).
    precision : {"double", "float"}
        The C type of every quantity (default ``"double"``).
    origin : list of str, optional
        Lines for the header comment saying where the gains came from.

    Returns
    -------
    CModule
        ``ladrc.h``/``ladrc.c`` for a LADRC, ``pid.h``/``pid.c`` for a PID.

    Raises
    ------
    InputError
        Unknown precision, or a controller of another type.
    """
    from .. import __version__

    num = _Num(precision)
    lines = list(origin or [])
    if isinstance(controller, LADRC):
        return _ladrc_module(controller, num, lines, __version__)
    if isinstance(controller, PID):
        return _pid_module(controller, num, lines, __version__)
    raise InputError(f"export: expected a LADRC or PID controller, got {type(controller).__name__}")


def c_module_for(setup, name: str, *, precision: Precision = "double") -> CModule:
    """The C module of controller ``name`` of a built scenario (:class:`~ladrc.scenario.Setup`).

    The controller is exactly ``setup.make_controller(name)``: the scenario's gains,
    its resolved ``b0``, its sample time and the actuator limits of ``[robot.joints]``.

    Raises
    ------
    InputError
        ``name`` is not a controller of the scenario.
    """
    sc = setup.scenario
    if name not in sc.controllers:
        raise InputError(f"--controller: no controller named {name!r} in scenario {sc.name!r} "
                         f"(available: {', '.join(sc.controllers)})")
    spec = sc.controllers[name]
    origin = textwrap.wrap(f"Controller [controllers.{name}] of scenario {sc.name!r}"
                           + (f" ({sc.description})" if sc.description else "") + ".", 96)
    if spec.type == "ladrc":
        if spec.model == "inverse-dynamics":
            origin += ["b0: 1 (inverse dynamics: the observer's input is the commanded acceleration)."]
        elif spec.b0 == "model":
            origin += ['b0 = "model": b0_j = [D(q0)^-1]_jj of the rigid-equivalent arm (rotor inertia as',
                       f"armature, payload included) at q0 = {_fmt_list(setup.q0)} rad."]
        elif spec.b0 == "scheduled":
            origin += ['b0 = "scheduled": [D^(q)^-1]_jj of the nominal model every sample (at q0 before the first).']
        else:
            origin += ["b0: given in the scenario."]
    if spec.type == "ladrc" and (spec.model != "none" or spec.b0 == "scheduled"):
        origin += textwrap.wrap("Nominal model: the rigid-body arm of [robot] with its viscous friction and the drives' "
                                "reflected inertia, without the payload (Coulomb/Stribeck friction, joint flexibility "
                                f"and sensor effects not in it), link masses and inertias x {spec.model_mass_scale:g} "
                                "(model_mass_scale).", 96)
    if setup.torque_limit is not None:
        origin += ["Limits: the scenario's [robot.joints] torque_limit and torque_rate_limit."]
    return c_module(setup.make_controller(name), precision=precision, origin=origin)
