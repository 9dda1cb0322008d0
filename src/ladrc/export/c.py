"""C99 modules of the joint controllers, emitted from their per-sample functions' Python source.

:func:`c_module` turns a constructed controller of any registered type
(:mod:`ladrc.controllers.registry`) into one header and one source file that do, sample for
sample, what the controller's ``update`` does. Nothing in them is written by hand for a type: the
step is the type's registered per-sample function (``entry.sample``; for a controller that carries
a nominal model, its declared model-aware step, :func:`ladrc.export.steps.model_sample`),
translated with everything it calls by :mod:`ladrc.export.emit_c`; its parameter and limit arrays
(``controller.params``, ``controller.limits_array``) and the sample time are baked in as
``static const`` tables; the state array (``controller._state``) is a field of a plain struct with
its rows named as in Python; the reset is read off the Python ``reset`` (:func:`reset_rule`). There
is no dynamic memory and no dependency beyond ``<math.h>``.

A controller with a nominal model carries it: the serial-chain RNEA/CRBA of
:mod:`ladrc.export.dynamics_c` (``<prefix>_model_rnea``, ``_nonlinear_effects``, ``_gravity``,
``_crba``, declared in the header), emitted from :mod:`ladrc.compiled.dynamics`.

In ``double``, compiled without FMA contraction (``-ffp-contract=off``), the module reproduces the
Python controller bit for bit (``tests/test_export_c.py``); with a model, where the Python
controller calls Pinocchio, to about 1e-13 of full scale. ``float`` rounds the same constants and
operations to single precision.

The API (``prefix`` is the type's name as an identifier, ``ladrc``, ``pid``, ...; ``P`` its upper
case; ``real`` is ``double`` or ``float``)::

    #define P_NJ n                              /* joints */
    #define P_SAMPLE_TIME h                     /* s: call prefix_step once every h */
    enum { P_Z1 = 0, ... };                     /* the state's named rows (and the parameters') */
    typedef struct { real state[R][P_NJ]; real tau[P_NJ]; real tau_cmd[P_NJ]; ...; int started; } prefix_state;
    void prefix_reset(prefix_state *s, const real q0[P_NJ], const real v0[P_NJ]);
    void prefix_step(prefix_state *s, const real q[P_NJ], const real q_ref[P_NJ],
                     const real v_ref[P_NJ], const real a_ref[P_NJ], real tau[P_NJ]);
"""

from __future__ import annotations

import textwrap

import numpy as np

from ..controllers.registry import ControllerType, controller_type
from ..errors import InputError
from ..simulation.timing import Sampling, controller_sample_time
from .cmodule import PRECISIONS, CModule, Precision, check_precision, comment, literal, table
from .emit_c import INT, REAL, Arr, CEmitter, EmitError
from .escape import c_identifier

__all__ = ["CModule", "Precision", "PRECISIONS", "c_module", "c_module_for", "reset_rule", "step_function"]

#: Where the exported module's arrays come from, in the registered sample function's argument order.
SAMPLE_ARGS = ("par", "limits", "limited", "h", "state", "started", "y", "q_ref", "v_ref", "a_ref", "tau", "tau_cmd")


def step_function(controller: object, entry: ControllerType):
    """The per-sample function the module runs: the type's registered ``sample``, or, for a controller
    that carries a nominal model (its ``nominal`` is not None), the type's model-aware step
    (:func:`~ladrc.export.steps.model_sample_of`: :func:`ladrc.compiled.model_step.model_step` over its
    declared ``model_stages``, as the single-run kernel runs it). Returns ``(function, nominal model or None)``.

    Raises
    ------
    InputError
        A controller with a nominal model whose type declares no ``model_stages``.
    """
    nominal = controller.nominal
    if nominal is None:
        return entry.sample, None
    if entry.model_stages is None:
        raise InputError(f"export-c: the {entry.name!r} controller carries a nominal model but its type declares no "
                         "model-aware step (model_stages)")
    from .steps import model_sample_of

    return model_sample_of(entry), nominal


def reset_rule(controller: object) -> list[tuple[int, int, str, object]]:
    """What the controller's ``reset(q0, v0)`` puts in each element of its state array, read off the
    Python ``reset`` by probing it: ``(row, joint, "q0" | "v0" | "const", joint index or value)``.

    Raises
    ------
    InputError
        An element that is neither a constant nor a copy of one ``q0`` or ``v0`` entry (the C
        module could not reproduce it).
    """
    saved = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(controller).items()}
    n = controller.n
    j = np.arange(n, dtype=float)
    qa, va, qb, vb = 1.25 + j, -3.5 - j, 7.75 + 2.0 * j, -11.5 - 3.0 * j
    try:
        controller.reset(qa, va)
        sa = controller._state.copy()
        controller.reset(qb, vb)
        sb = controller._state.copy()
        controller.reset(qa, None)
        sn = controller._state.copy()
    finally:
        for k, v in saved.items():
            cur = getattr(controller, k, None)
            if isinstance(v, np.ndarray) and isinstance(cur, np.ndarray) and cur.flags.writeable and cur.shape == v.shape:
                cur[...] = v
            elif not isinstance(v, np.ndarray):
                setattr(controller, k, v)
    rule = []
    for r in range(sa.shape[0]):
        for c in range(sa.shape[1]):
            a, b, z = sa[r, c], sb[r, c], sn[r, c]
            if a == b == z:
                rule.append((r, c, "const", float(a)))
            elif a == qa[c] and b == qb[c] and z == qa[c]:
                rule.append((r, c, "q0", c))
            elif a == va[c] and b == vb[c] and z == 0.0:
                rule.append((r, c, "v0", c))
            else:
                raise InputError(f"export: {type(controller).__name__}.reset puts into state row {r}, joint {c + 1} "
                                 "something other than a constant or that joint's q0 or v0; the C reset cannot "
                                 "reproduce it")
    return rule


def _reset_body(rule, n: int, em: CEmitter) -> list[str]:
    """The reset's statements, one loop per state row where every joint follows the same rule."""
    lines = []
    rows = sorted({r for r, *_ in rule})
    for r in rows:
        elems = [e for e in rule if e[0] == r]
        kinds = {(k, v if k == "const" else None) for _, _, k, v in elems}
        rowname = em.rows.get("state", {}).get(r, str(r))
        if len(kinds) == 1 and all(k == "const" or v == c for _, c, k, v in elems):
            k, v = next(iter(kinds))
            value = {"q0": "q0[j]", "v0": f"v0 != NULL ? v0[j] : {em.literal(0.0)}"}.get(k) or em.literal(v)
            lines.append(f"    for (j = 0; j < NJ_; ++j) {{\n        s->state[{rowname}][j] = {value};\n    }}")
        else:
            for _, c, k, v in elems:
                value = {"q0": f"q0[{v}]", "v0": f"v0 != NULL ? v0[{v}] : {em.literal(0.0)}"}.get(k) \
                    if k != "const" else em.literal(v)
                lines.append(f"    s->state[{rowname}][{c}] = {value};")
    return lines


def _spec_lines(spec) -> list[str]:
    """The scenario table's fields as ``key = value`` (what the gains came from)."""
    data = spec.model_dump(exclude_none=True) if hasattr(spec, "model_dump") else dict(vars(spec))
    out = []
    for k, v in data.items():
        out.append(f"{k} = {_short(v)}")
    return out


def _short(v: object) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def c_module(controller: object, *, precision: Precision = "double", origin: list[str] | None = None,
             joint_names: list[str] | None = None, sampling: Sampling | None = None) -> CModule:
    """Generate the C99 module of a controller of a registered type, its tables baked in.

    Parameters
    ----------
    controller : a controller of a registered type (``ladrc.controllers.controller_types()``)
        Constructed; its state is not used (the C code starts from ``prefix_reset``); its ``reset``
        is called to read the reset rule, and its arrays are restored after.
    precision : {"double", "float"}
        The C type of every quantity (default ``"double"``).
    origin : list of str, optional
        Lines for the header comment saying where the gains came from (escaped).
    joint_names : list of str, optional
        The joints' names, for the comments (escaped).
    sampling : Sampling, optional
        The run's sample time and delay (:class:`~ladrc.simulation.timing.Sampling`, a scenario's
        ``Setup.sampling``): ``{P}_SAMPLE_TIME`` is its ``h`` (the controller must be built for it).
        Default: the controller's own ``sample_time``.

    Returns
    -------
    CModule
        ``<prefix>.h``/``<prefix>.c`` with ``prefix = c_identifier(type name)`` (``ladrc.h``, ``pid.h``).

    Raises
    ------
    InputError
        Unknown precision, a controller of no registered type or whose step is outside the emitter's
        subset (:class:`~ladrc.export.emit_c.EmitError`'s message), a constant float cannot hold.
    """
    from .. import __version__

    check_precision(precision)
    entry = controller_type(controller)
    if entry is None:
        raise InputError(f"export: expected a controller of a registered type, got {type(controller).__name__}")
    p = c_identifier(entry.name)
    P, real = p.upper(), precision
    if sampling is not None:
        sampling.check_controller(controller)
    n, h = controller.n, (controller_sample_time(controller) if sampling is None else sampling.sample_time)
    nj = f"{P}_NJ"
    step, nominal = step_function(controller, entry)
    params = np.asarray(controller.params, dtype=float)
    state0 = np.asarray(controller._state, dtype=float)
    limits = np.asarray(controller.limits_array, dtype=float)
    limited = controller.limits is not None
    em = CEmitter(p, precision)
    par_in_state = "par" in em.written(step)
    vec, out = Arr((nj,), const=True), Arr((nj,))
    args = [Arr((str(params.shape[0]), nj), const=not par_in_state, origin="par"),
            Arr((str(limits.shape[0]), nj), const=True, origin="limits"), INT, REAL,
            Arr((str(state0.shape[0]), nj), origin="state"), INT, vec, vec, vec, vec, out, out]
    model_tables = model_defs = model_decl = ""
    if nominal is not None:
        from ..compiled.model import chain_from_pinocchio
        from .dynamics_c import dynamics_api

        chain = chain_from_pinocchio(nominal.model)
        viscous = np.asarray(nominal.viscous_friction, dtype=float)
        friction = viscous if np.any(viscous) else None  # the model functions' F_v (none: no term)
        model_tables, model_defs, model_decl = dynamics_api(em, f"{p}_model", chain, friction, nj)
        if friction is None:  # the step adds F_v z2 all the same, as the compiled engine does
            model_tables += table(f"{P}_MODEL_VISCOUS", viscous, real, (nj,), "N m s/rad, F_v") + "\n"
        args += [Arr((f"{nj} + 1", em.constant("ladrc.compiled.model", "CHAIN_COLS", 23)), const=True, origin="chain"),
                 vec, out]
    try:
        sample = em.function(step, args)
    except EmitError as exc:  # a step outside the emitter's subset: the type cannot be exported (yet)
        raise InputError(f"export-c: the {entry.name!r} controller cannot be written as C: {exc}") from None
    rule = reset_rule(controller)
    row_names = {o: em.rows.get(o, {}) for o in ("state", "par", "limits")}
    for kind, declared in (("state", entry.state_rows), ("par", entry.param_rows)):  # named as the type names
        for r in row_names[kind]:  # them (a shared step, such as the model step, names them generically)
            if r < len(declared):
                row_names[kind][r] = em.constant(entry.cls.__module__, declared[r], r)
    header_consts = sorted({*row_names["state"].values(), *row_names["par"].values()},
                           key=lambda k: (em.constants[k], k))
    source_consts = [k for k in sorted(em.constants, key=lambda k: (em.constants[k], k)) if k not in header_consts]
    state_enum = [k for k in header_consts if k in row_names["state"].values()]
    par_enum = [k for k in header_consts if k not in state_enum]
    names = list(joint_names or [f"joint {j + 1}" for j in range(n)])

    def rows_of(origin: str, count: int) -> list[str]:
        return [row_names[origin].get(r, f"row {r}") for r in range(count)]

    # ---- the header
    sources = em.sources
    cls_doc = (type(controller).__doc__ or entry.name).strip().splitlines()[0]
    par_rows = rows_of("par", params.shape[0])
    width = max(len(r) for r in par_rows)
    tab = [f"  {'':<{width}}  " + "  ".join(f"{nm[:14]:>14}" for nm in names)]
    tab += [f"  {r:<{width}}  " + "  ".join(f"{x:>14.6g}" for x in params[i]) for i, r in enumerate(par_rows)]
    reset_text = []
    for r in range(state0.shape[0]):
        kinds = {k for rr, _, k, _ in rule if rr == r}
        vals = {v for rr, _, k, v in rule if rr == r and k == "const"}
        what = ("q0" if kinds == {"q0"} else "v0 (NULL: 0)" if kinds == {"v0"} else
                f"{next(iter(vals)):g}" if kinds == {"const"} and len(vals) == 1 else "per joint, see the source")
        reset_text.append(f"{rows_of('state', state0.shape[0])[r]} = {what}")
    doc = [f"{p}.h: the {entry.name!r} controller as C99, generated by ladrc.export.c (ladrc {__version__}, "
           "`ladrc export-c`)",
           f"from the Python source of {sources[-1]} and what it calls, through ladrc.export.emit_c:",
           *textwrap.wrap(", ".join(sources[:-1]), 96, initial_indent="  ", subsequent_indent="  "),
           "Regenerate, do not edit.", *(origin or []), "",
           f"{cls_doc}",
           f"{n} joints ({', '.join(names)}), sample time h = {h!r} s, {real} precision.",
           f"Parameters ({P}_PAR{', copied into s->par at reset: the step writes them' if par_in_state else ''}; "
           "rows as the Python controller's params):", *tab,
           ("Actuator limits (" + P + "_LIMITS): torque_limit = [" + ", ".join(f"{x:.6g}" for x in limits[0])
            + "] N m, torque_rate_limit = [" + ", ".join(f"{x:.6g}" for x in limits[1]) + "] N m/s."
            if limited else "Actuator limits: none."),
           "Reset: " + "; ".join(reset_text) + "; tau, tau_cmd = 0.",
           *([f"Nominal model ({p}_model_*): {nominal.name}, {n} joints, its constants in {P}_MODEL_CHAIN."]
             if nominal is not None else []),
           f"One {p}_step is one call of {sources[-1]}, with the same floating-point operations",
           "in the same order: compiled without FMA contraction (-ffp-contract=off), a module exported",
           "without --float gives Python's results bit for bit. Units: rad, rad/s, rad/s^2, N m."]
    fields = [(f"{real} state[{state0.shape[0]}][{nj}];", f"the controller's state, rows {', '.join(state_enum) or '-'}")]
    if par_in_state:
        fields.append((f"{real} par[{params.shape[0]}][{nj}];", f"the parameters the step updates (from {P}_PAR at reset)"))
    fields += [(f"{real} tau[{nj}];", "torque applied at the last step, N m"),
               (f"{real} tau_cmd[{nj}];", "the law's command at the last step (before limits), N m")]
    if nominal is not None:
        fields.append((f"{real} tau_model[{nj}];", "the nominal model's torque at the last step, N m"))
    fields.append(("int started;", "0 until the first step after a reset"))
    field_text = "\n".join(f"    {d:<32} /* {w} */" for d, w in fields)
    enums = ""
    if state_enum:
        enums += em.enum(state_enum, f"Rows of {p}_state.state (the Python controller's state rows)") + "\n"
    if par_enum:
        enums += em.enum(par_enum, f"Rows of the parameter table {P}_PAR") + "\n"
    step_sig = (f"void {p}_step({p}_state *s, const {real} q[{nj}], const {real} q_ref[{nj}],\n"
                f"{' ' * (len(p) + 11)}const {real} v_ref[{nj}], const {real} a_ref[{nj}], {real} tau[{nj}])")
    reset_sig = f"void {p}_reset({p}_state *s, const {real} q0[{nj}], const {real} v0[{nj}])"
    guard = f"{P}_H_INCLUDED"
    header = f"""{comment(doc)}
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define {P}_NJ {n}                      /* joints */
#define {P}_SAMPLE_TIME {literal(h, real, 'sample_time')}        /* s: call {p}_step() once every {P}_SAMPLE_TIME */

{enums}/* Controller state: plain fields, safe to copy, inspect or log. */
typedef struct {{
{field_text}
}} {p}_state;

/* Start the controller at the measured state: q0 (rad), v0 (rad/s; NULL for zero). Call before the
 * first step. */
{reset_sig};

/* One controller sample: the measured angles q (rad), the reference q_ref (rad), v_ref (rad/s),
 * a_ref (rad/s^2) in (NULL for zero), the torque to apply until the next sample, tau (N m), out.
 * tau may not alias the inputs. */
{step_sig};
{model_decl and chr(10) + "/* The controller's nominal model (constants in " + p + ".c); usable on their own. */" + chr(10) + model_decl}
#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""
    # ---- the source
    consts = [f"static const {real} {P}_H = {literal(h, real, 'sample_time')}; /* s, sample time */",
              table(f"{P}_PAR", params, real, (str(params.shape[0]), nj),
                    f"parameters (rows x joints), the Python controller's params", par_rows),
              table(f"{P}_LIMITS", limits, real, (str(limits.shape[0]), nj),
                    "actuator limits: torque (N m), rate (N m/s); HUGE_VAL: none" + ("" if limited else " (unused)"),
                    rows_of("limits", limits.shape[0]))]
    par_arg = "s->par" if par_in_state else f"{P}_PAR"
    model_args = f", {P}_MODEL_CHAIN, {P}_MODEL_VISCOUS, s->tau_model" if nominal is not None else ""
    zero_fields = ["tau", "tau_cmd"] + (["tau_model"] if nominal is not None else [])
    reset_lines = _reset_body(rule, n, em)
    copy_par = (f"    for (r = 0; r < {params.shape[0]}; ++r) {{\n        for (j = 0; j < {nj}; ++j) {{\n"
                f"            s->par[r][j] = {P}_PAR[r][j];\n        }}\n    }}\n") if par_in_state else ""
    zero = em.literal(0.0)
    body = f"""

{reset_sig}
{{
    int j;{chr(10) + "    int r;" if par_in_state else ""}{"" if any(k == "q0" for _, _, k, _ in rule) else chr(10) + "    (void)q0;"}
{chr(10).join(reset_lines).replace("NJ_", nj)}
{copy_par}    for (j = 0; j < {nj}; ++j) {{
{chr(10).join(f"        s->{f}[j] = {zero};" for f in zero_fields)}
    }}
    s->started = 0;
}}

{step_sig}
{{
    static const {real} zero[{nj}] = {{0}};
    int j;
    {sample}({par_arg}, {P}_LIMITS, {int(limited)}, {P}_H, s->state, s->started, q,
        q_ref != NULL ? q_ref : zero, v_ref != NULL ? v_ref : zero, a_ref != NULL ? a_ref : zero,
        s->tau, s->tau_cmd{model_args});
    for (j = 0; j < {nj}; ++j) {{
        tau[j] = s->tau[j];
    }}
    s->started = 1;
}}
"""
    includes = [f'#include "{p}.h"', "#include <stddef.h>"]
    if em.uses_math or nominal is not None or np.isinf(params).any() or np.isinf(limits).any():
        includes.append("#include <math.h>")
    source = (comment([f"{p}.c: generated by ladrc.export.c from the Python source of {sources[-1]}; "
                       f"see {p}.h for the parameters, their origin and the API."]) + "\n"
              + "\n".join(includes) + "\n\n"
              + (em.enum(source_consts, "Constants of the Python source (its named rows and columns)") + "\n"
                 if source_consts else "")
              + "\n".join(consts) + "\n" + model_tables + "\n" + em.definitions() + model_defs + body)
    return CModule(entry.name, precision, f"{p}.h", f"{p}.c", header, source)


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
                           + (f" ({sc.description})" if sc.description else "") + ":", 96)
    origin += textwrap.wrap(", ".join(_spec_lines(spec)) + ".", 96, initial_indent="  ", subsequent_indent="  ")
    origin += textwrap.wrap(f"Robot {setup.robot.name!r}; initial q0 = [" + ", ".join(f"{x:.6g}" for x in setup.q0)
                            + "] rad (b0 = \"model\" is taken there); actuator limits from [robot.joints].", 96)
    sampling = setup.sampling
    delay = sampling.delay_samples
    origin += textwrap.wrap(f"Sample time h = {sampling.sample_time:.6g} s; sensor delay in the scenario: {delay} "
                            f"sample{'' if delay == 1 else 's'} (the plant's; this module adds none).", 96)
    return c_module(setup.make_controller(name), precision=precision, origin=origin,
                    joint_names=list(setup.robot.joint_names), sampling=sampling)
