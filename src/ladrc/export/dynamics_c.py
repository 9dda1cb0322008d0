"""C99 rigid-body dynamics of a serial chain (RNEA and CRBA), emitted from the compiled engine's source.

:func:`chain_dynamics_c` writes the functions :func:`~ladrc.compiled.dynamics.rnea` and
:func:`~ladrc.compiled.dynamics.crba` (and the kinematics they call) as C99 through
:mod:`ladrc.export.emit_c`, with the chain packed as the compiled engine packs it
(:func:`~ladrc.compiled.model.chain_array`) baked in as one ``static const`` table; the public
functions are thin bindings of :mod:`ladrc.export.steps`'s ``nominal_rnea``, ``nominal_crba`` and
``add_viscous``. :func:`dynamics_c_module` wraps them into a stand-alone header and source
(:class:`~ladrc.export.CModule`). Being the same operations in the same order, the ``double``
functions give the Numba results bit for bit when compiled without FMA contraction
(``-ffp-contract=off``), and Pinocchio's ``rnea``, ``crba`` and ``computeGeneralizedGravity`` to
about 1e-15 relative (``tests/test_export_dynamics_c.py``).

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

``D(q)`` includes the chain's armature; ``F_v`` is the ``viscous`` vector given to the generator
(none by default: then no friction term is emitted). Convention for the nominal model of a
scenario: :func:`nominal_chain`. The code needs only ``<math.h>`` (``cos``/``sin``, ``cosf``/``sinf``
in ``float``), uses fixed-size arrays on the stack and no dynamic memory. Outputs may not alias
the inputs.
"""

from __future__ import annotations

import re

import numpy as np

from ..compiled.model import CHAIN_COLS, ChainModel, chain_array, chain_from_pinocchio
from ..errors import InputError
from .cmodule import CModule, Precision, check_precision, comment, table
from .emit_c import Arr, CEmitter

__all__ = ["chain_dynamics_c", "dynamics_c_module", "nominal_chain", "dynamics_api"]

_PREFIX = re.compile(r"[a-z_][a-z0-9_]*")
_CHAIN_COLUMNS = ("rotation of frame i' in frame (i-1)' at q_i = 0 (9, row-major), origin of joint i (3, m), "
                  "mass (kg), centre of mass (3, m), inertia about it xx xy xz yy yz zz (6, kg m^2), armature "
                  "(kg m^2); the last row: gravity (3, m/s^2)")


def nominal_chain(plant) -> tuple[ChainModel, np.ndarray]:
    """The nominal model of a :class:`~ladrc.simulation.Plant` as a chain and its viscous friction.

    The rigid-body model of ``[robot]`` with every joint's reflected rotor inertia as
    armature and the payload (``plant.rigid_equivalent``, the arm ``b0 = "model"`` uses),
    and the drives' viscous friction ``F_v`` (N·m·s/rad, shape (n,)). Coulomb and Stribeck
    friction and joint flexibility are not part of it.

    Raises
    ------
    ValueError
        The arm is not a serial chain of supported joints (see :func:`~ladrc.compiled.model.chain_from_pinocchio`).
    """
    return chain_from_pinocchio(plant.rigid_equivalent.model), np.array(plant.drives.viscous, dtype=float)


def dynamics_api(em: CEmitter, p: str, chain: ChainModel, viscous: np.ndarray | None, nj: str) -> tuple[str, str, str]:
    """Emit the four dynamics functions ``p_rnea``, ``p_nonlinear_effects``, ``p_gravity``, ``p_crba`` into ``em``.

    Returns ``(tables, definitions, declarations)``: the chain's ``static const`` tables (they must
    follow ``em.enum()``), the public functions (after ``em.definitions()``) and their prototypes.
    """
    from . import steps  # (imports Numba, through ladrc.compiled.dynamics: only when the dynamics are emitted)

    real, P = em.real, p.upper()
    cols = em.constant("ladrc.compiled.model", "CHAIN_COLS", CHAIN_COLS)
    chain_arr = Arr((f"{nj} + 1", cols), const=True, origin="chain")
    vec, out = Arr((nj,), const=True), Arr((nj,))
    rnea = em.function(steps.nominal_rnea, [chain_arr, vec, vec, vec, out])
    crba = em.function(steps.nominal_crba, [chain_arr, vec, Arr((nj, nj))])
    tables = [table(f"{P}_CHAIN", chain_array(chain), real, (f"{nj} + 1", cols),
                    f"the chain, packed as ladrc.compiled.model.chain_array: per joint {_CHAIN_COLUMNS}")]
    if viscous is not None:
        visc = em.function(steps.add_viscous, [vec, vec, out])
        tables.append(table(f"{P}_VISCOUS", viscous, real, (nj,), "N m s/rad, F_v"))
        friction = f"\n    {visc}({P}_VISCOUS, v, tau);"
    else:
        friction = ""
    z = "{0}"
    defs = f"""
void {p}_rnea(const {real} q[{nj}], const {real} v[{nj}], const {real} a[{nj}], {real} tau[{nj}])
{{
    {rnea}({P}_CHAIN, q, v, a, tau);{friction}
}}

void {p}_nonlinear_effects(const {real} q[{nj}], const {real} v[{nj}], {real} h[{nj}])
{{
    static const {real} zero[{nj}] = {z};
    {p}_rnea(q, v, zero, h);
}}

void {p}_gravity(const {real} q[{nj}], {real} g[{nj}])
{{
    static const {real} zero[{nj}] = {z};
    {rnea}({P}_CHAIN, q, zero, zero, g);
}}

void {p}_crba(const {real} q[{nj}], {real} M[{nj} * {nj}])
{{
    {crba}({P}_CHAIN, q, ({real} (*)[{nj}])M);  /* M, row-major, as rows of {nj} */
}}
"""
    decl = f"""/* Inverse dynamics: tau = D(q) a + C(q, v) v + G(q) + F_v v (N m); q rad, v rad/s, a rad/s^2. */
void {p}_rnea(const {real} q[{nj}], const {real} v[{nj}], const {real} a[{nj}], {real} tau[{nj}]);

/* h = C(q, v) v + G(q) + F_v v = {p}_rnea(q, v, 0) (N m). */
void {p}_nonlinear_effects(const {real} q[{nj}], const {real} v[{nj}], {real} h[{nj}]);

/* g = G(q) (N m), the torques that hold the arm still at q. */
void {p}_gravity(const {real} q[{nj}], {real} g[{nj}]);

/* M = D(q) (kg m^2), row-major: M[i*{nj} + j] = D_ij; symmetric, armature on the diagonal. */
void {p}_crba(const {real} q[{nj}], {real} M[{nj} * {nj}]);
"""
    return "\n".join(tables) + "\n", defs, decl


def _viscous(viscous, n: int) -> np.ndarray | None:
    if viscous is None:
        return None
    visc = np.asarray(viscous, dtype=float).reshape(-1)
    if visc.size != n:
        raise InputError(f"viscous: expected {n} values, got {visc.size}")
    return visc if np.any(visc) else None


def chain_dynamics_c(chain: ChainModel, prefix: str, real: Precision = "double", *,
                     viscous: np.ndarray | None = None, nj: str | None = None) -> tuple[str, str]:
    """C99 RNEA, CRBA, gravity and nonlinear effects of a serial chain, constants baked in.

    Parameters
    ----------
    chain : ChainModel
        The chain (e.g. ``nominal_chain(plant)[0]`` or ``chain_from_pinocchio(robot.model)``).
    prefix : str
        C identifier prefix, lower case (``"arm"`` gives ``arm_rnea``, ``ARM_CHAIN``, ...).
    real : {"double", "float"}
        The C type of every quantity.
    viscous : array_like, shape (n,), N·m·s/rad, optional
        Viscous friction ``F_v`` included in ``p_rnea`` and ``p_nonlinear_effects``
        (not in ``p_gravity``). ``None`` (default) or all zero: no friction term.
    nj : str, optional
        The name of a macro holding ``n`` to use in the array sizes (e.g. ``"LADRC_NJ"`` when
        embedding in a module that defines it); default: the number.

    Returns
    -------
    (source, declarations) : tuple of str
        ``source``: the constants, the emitted functions and the four public definitions; it must
        follow ``#include <math.h>`` and the declarations. ``declarations``: the four prototypes.

    Raises
    ------
    InputError
        Bad prefix, precision or ``viscous`` length, or a non-finite constant.
    """
    if not isinstance(prefix, str) or not _PREFIX.fullmatch(prefix):
        raise InputError(f"prefix: expected a lower-case C identifier, got {prefix!r}")
    check_precision(real)
    em = CEmitter(prefix, real)
    nj = str(chain.n) if nj is None else nj
    tables, defs, decl = dynamics_api(em, prefix, chain, _viscous(viscous, chain.n), nj)
    source = em.enum() + "\n" + tables + "\n" + em.definitions() + defs
    return source, decl


def dynamics_c_module(chain: ChainModel, *, prefix: str = "arm", precision: Precision = "double",
                      viscous: np.ndarray | None = None, origin: list[str] | None = None) -> CModule:
    """A stand-alone C module ``<prefix>_dynamics.h``/``.c`` of :func:`chain_dynamics_c`.

    The header defines ``<PREFIX>_NJ`` (the number of joints) and declares the four
    functions; ``origin`` lines go into its comment (where the model came from; escaped).
    """
    from .. import __version__

    P, n, name = prefix.upper() if isinstance(prefix, str) else prefix, chain.n, f"{prefix}_dynamics"
    src, decl = chain_dynamics_c(chain, prefix, precision, viscous=viscous, nj=f"{P}_NJ")
    guard = f"{P}_DYNAMICS_H_INCLUDED"
    visc = _viscous(viscous, n)
    friction = ("F_v = 0 (no friction)." if visc is None else
                "F_v = [" + ", ".join(f"{float(x):.6g}" for x in visc) + "] N m s/rad.")
    doc = [f"{name}.h: rigid-body dynamics of a {n}-joint serial chain, generated by ladrc.export.dynamics_c "
           f"(ladrc {__version__}) from the Python source of ladrc.compiled.dynamics.rnea and crba",
           "(through ladrc.export.emit_c). Regenerate, do not edit.", *(origin or []), "",
           "D(q) q'' + C(q, q') q' + G(q) + F_v q' = tau, with the armature on the diagonal of D:",
           "  armature = [" + ", ".join(f"{x:.6g}" for x in chain.armature) + "] kg m^2; " + friction,
           f"{precision} precision; fixed-size stack arrays, no dynamic memory; needs <math.h>.",
           "The same operations in the same order as the compiled engine (bit for bit in the default",
           "precision when compiled without FMA contraction: -ffp-contract=off)."]
    header = (f"{comment(doc)}\n#ifndef {guard}\n#define {guard}\n\n#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
              f"#define {P}_NJ {n} /* joints */\n\n{decl}\n#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n")
    source = (comment([f"{name}.c: generated by ladrc.export.dynamics_c; see {name}.h for the model and the API."])
              + "\n" f'#include "{name}.h"\n#include <math.h>\n\n' + src)
    return CModule("dynamics", precision, f"{name}.h", f"{name}.c", header, source)
