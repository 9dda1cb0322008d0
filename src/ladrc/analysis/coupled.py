"""Linear analysis of the whole sampled closed loop on the coupled arm (``ladrc analyze``, ``ladrc run``).

:mod:`.linear` analyses each joint alone as ``q̈ = b u``. This module linearizes what is
really simulated, at a pose ``q*`` (and velocity ``v*``), with time frozen:

**Plant** (:class:`~ladrc.simulation.Plant`), continuous, state
``x = [δq (n), δv (n), δθ (n_f), δw (n_f)]`` (``n_f`` flexible joints, motor angle and velocity,
link side), input ``δτ`` (n), about the operating torque ``τ*`` that gives the reference
acceleration (``τ* = ID(q*, v*, a*)``, gravity included):

    δq̇ = δv
    δv̇ = ∂a/∂q δq + ∂a/∂v δv + D⁻¹ δτ_link          (Pinocchio's ``computeABADerivatives``)
    δτ_link = δτ − F_v δv                  on rigid joints (armature in D)
            = k (δθ − δq) + d (δw − δv) − [F_v δv if friction on the link side]   on flexible joints
    B_m δẇ = δτ − k (δθ − δq) − d (δw − δv) − [F_v δw if friction on the motor side]

so gravity (in ``∂a/∂q``), the coupling between joints (the full ``D⁻¹`` and its derivatives),
viscous friction, drive inertia (armature) and flexible transmissions are all in it. Coulomb and
Stribeck friction are left out: their smoothed sign has a slope ``(F_c + F_s)/ε`` at rest that is
an artefact of the regularization, not a damping the real joint has.

**Zero-order hold**: exact, ``[[A_d, B_d], [0, I]] = expm([[A, B], [0, 0]] h)``.

**Sensor**: ``m(k) = C_m x(k − d)`` with ``C_m`` picking the link angle or, for
``measure = "motor"``, the motor angle; ``d = delay_samples`` becomes ``d·n_m`` shift-register
states. The blended modes (``"motor+link"``, ``"motor+torque"``, :mod:`ladrc.simulation.sensors`)
read two channels, ``m = [m_θ, m_2]`` (``n_m = 2n``; ``m_2`` the link angle, or the joint torque
``k (δθ − δq) + d (δw − δv)``), and the controller sees ``y(k) = m_θ(k) + p(k)`` with the low-pass
``p(k) = (1 − a) p(k−1) + a D m(k)``, ``D m = m_q − m_θ`` or ``−m_τ / k``, ``a = 1 − exp(−w_f h)``:
a first-order system in series before the controller (:func:`sensor_ss`). Quantization and noise
are not in the loop (they set the noise gain below).

**Controllers**: the controller as a discrete state-space system from the measured angles ``y``
to the torques ``u``: ``w(k+1) = A_c w(k) + B_c y(k)``, ``u(k) = C_c w(k) + D_c y(k)``
(:class:`ControllerSS`; the reference is an exogenous input: it does not change the loop),
linearized about an :class:`OperatingPoint` ``(q*, v*, τ*)`` (``τ*`` the plant's operating torque,
:func:`operating_point`). It is not written here: :func:`controller_ss` reads it from the
controller's own step (:mod:`.probe`, unit perturbations of its state rows and its measurement, the
step being affine where no limit is active; the model terms through Pinocchio's derivatives, a
scheduled ``b0`` frozen with its slope on the output, states the torque never depends on dropped —
a PID with ``K_i = 0`` has no integrator state). Every registered type is covered the same way
(:mod:`ladrc.controllers.registry`); the state is the step's own rows (``ControllerSS.states``). The
hats of the model terms are the controller's own nominal model (``ctrl.nominal``: ``[robot]`` with
viscous friction and drive inertia, no payload, ``model_mass_scale``), so model errors are in the loop.

The closed-loop transition matrix (plant, delay line, controllers) is assembled by
:func:`closed_loop`; its eigenvalues ``z_i`` give ``max_real_s = max Re(ln z_i)/h`` (1/s,
positive: unstable) and the *worst joint*, the joint whose angle carries the largest share of
the worst mode's eigenvector. Actuator limits are not in the model.

Per joint, :func:`joint_margins` adds the delay to the single-joint loop of :mod:`.linear`:
the loop broken at joint ``j``'s input, ``L(z) = −C_j(z) z^{−d} P_j(z)``, ``C_j`` the joint's own
controller (:func:`joint_ss`, the decentralized step probed), ``P_j`` the ZOH double integrator
with the joint's model gain ``b_j = [D(q0)⁻¹]_jj`` (``b_j = 1`` with ``model = "inverse-dynamics"``,
the joint seen through ``D̂``); its phase margin, its gain margin at the phase crossovers, and the torque noise ``|C_j(−1)|·σ_y`` that the encoder step ``Δ`` and
the noise ``σ`` put on the torque (``σ_y² = σ² + Δ²/12``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from scipy.linalg import expm

from ..errors import InputError
from ..limits import MAX_LOOP_STATES, MAX_POSES

if TYPE_CHECKING:
    from ..controllers import LADRC, PID

#: Poses along the reference (besides the start pose) analysed by default. At most :data:`MAX_POSES`
#: (``--poses``); the linearized closed loop (plant, delay line ``delay_samples × measured channels``,
#: controllers) has at most :data:`MAX_LOOP_STATES` states (:mod:`ladrc.limits`).
DEFAULT_POSES = 8

#: ``(A_c, B_c, C_c, D_c)`` of one joint's controller, shapes (m, m), (m,), (m,), scalar.
JointSS = tuple[np.ndarray, np.ndarray, np.ndarray, float]


# --- controllers: one function per law --------------------------------------------------------------

@dataclass(frozen=True)
class OperatingPoint:
    """Where the loop is linearized: the plant's pose, velocity and operating torque.

    Attributes
    ----------
    q : ndarray, shape (n,), rad
    v : ndarray, shape (n,), rad/s
    tau : ndarray, shape (n,), N·m
        The torque the drives apply there (``τ* = ID(q*, v*, a*)`` of the plant, friction and the
        flexible drives' rotor inertia included): what the controller's output settles to.
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray


@dataclass(frozen=True)
class ControllerSS:
    """A controller (every joint) as ``w(k+1) = A w(k) + B y(k)``, ``u(k) = C w(k) + D y(k)``.

    Attributes
    ----------
    A : ndarray, shape (m, m)
    B : ndarray, shape (m, n), from the measured angles (rad)
    C : ndarray, shape (n, m), to the torques (N·m)
    D : ndarray, shape (n, n), N·m/rad
    states : tuple of (str, int)
        For a probed controller (:func:`controller_ss`): each state's row name (the type's
        ``state_rows``) and joint (0-based); empty for other systems.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[tuple[str, int], ...] = ()


def decentralized(joints: list[JointSS]) -> ControllerSS:
    """The block-diagonal :class:`ControllerSS` of independent per-joint controllers."""
    n = len(joints)
    sizes = [c[0].shape[0] for c in joints]
    m = sum(sizes)
    A, B, C, D = np.zeros((m, m)), np.zeros((m, n)), np.zeros((n, m)), np.zeros((n, n))
    o = 0
    for j, (a, b, c, d) in enumerate(joints):
        k = sizes[j]
        A[o:o + k, o:o + k] = a
        B[o:o + k, j] = b
        C[j, o:o + k] = c
        D[j, j] = d
        o += k
    return ControllerSS(A, B, C, D)


def _op_arrays(ctrl, op: OperatingPoint | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(q*, v*, τ*)`` of ``op``; without one, the origin at rest (allowed only for a controller without a
    nominal model: its step does not depend on where it is)."""
    if op is None:
        if ctrl.nominal is not None:
            raise InputError(f"analyze: a controller with model = {ctrl.model!r} (or a scheduled b0) is linearized "
                             f"at an operating point (none given)")
        z = np.zeros(ctrl.n)
        return z, z.copy(), z.copy()
    return (np.asarray(op.q, dtype=float), np.asarray(op.v, dtype=float), np.asarray(op.tau, dtype=float))


def _probed(ctrl, op: OperatingPoint | None, decentralized: bool) -> ControllerSS:
    from ..controllers.registry import controller_type
    from .probe import probe_controller

    entry = controller_type(ctrl)
    if entry is None:
        raise InputError(f"analyze: no linear model of a {type(ctrl).__name__} controller (not a registered type)")
    q, v, tau = _op_arrays(ctrl, op)
    A, B, C, D, _, _, kept = probe_controller(ctrl, q, v, tau, decentralized)
    rows, n = entry.state_rows, ctrl.n
    return ControllerSS(A, B, C, D, tuple((rows[i // n], int(i % n)) for i in kept))


def controller_ss(ctrl, op: OperatingPoint | None = None) -> ControllerSS:
    """A controller's :class:`ControllerSS` at ``op``, probed from its own step (:mod:`.probe`: unit
    perturbations of its state and measurement; model terms through Pinocchio's derivatives).

    Raises
    ------
    InputError
        Not a registered controller type; no ``op`` for a controller with a nominal model; the step is not
        affine there (a limit active at the operating torque).
    """
    from ..controllers.registry import controller_type
    from .probe import check_limits

    if op is not None and controller_type(ctrl) is not None:
        check_limits(ctrl, np.asarray(op.tau, dtype=float))
    return _probed(ctrl, op, decentralized=False)


def ladrc_ss(ctrl: LADRC, op: OperatingPoint | None = None) -> ControllerSS:
    """A LADRC in any mode: :func:`controller_ss`."""
    return controller_ss(ctrl, op)


def ladrc_none_ss(ctrl: LADRC, op: OperatingPoint | None = None) -> ControllerSS:
    """``model = "none"`` (the paper's law): :func:`controller_ss`."""
    return controller_ss(ctrl, op)


def ladrc_gravity_ss(ctrl: LADRC, op: OperatingPoint) -> ControllerSS:
    """``model = "gravity"``: :func:`controller_ss`."""
    return controller_ss(ctrl, op)


def ladrc_inverse_dynamics_ss(ctrl: LADRC, op: OperatingPoint) -> ControllerSS:
    """``model = "inverse-dynamics"``: :func:`controller_ss`."""
    return controller_ss(ctrl, op)


def pid_ss(ctrl: PID, op: OperatingPoint | None = None) -> ControllerSS:
    """A PID: :func:`controller_ss` (``op`` is not needed)."""
    return controller_ss(ctrl, op)


def joint_ss(ctrl) -> list[JointSS]:
    """Each joint's own loop ``(A_c, B_c, C_c, D_c)`` for the per-joint margins: the controller's
    decentralized step probed (:mod:`.probe`: model terms ``k = 0, D = I``, so with
    ``model = "inverse-dynamics"`` the joint is seen through ``D̂``; a scheduled ``b0`` at its initial
    value), each joint's block (its states, its measurement, its torque).

    Raises
    ------
    InputError
        Not a registered type, or its decentralized step couples the joints.
    """
    css = _probed(ctrl, None if ctrl.nominal is None else OperatingPoint(np.zeros(ctrl.n), np.zeros(ctrl.n),
                                                                          np.zeros(ctrl.n)), decentralized=True)
    joint = np.array([j for _, j in css.states], dtype=int)
    n = ctrl.n
    out = []
    for j in range(n):
        s = np.flatnonzero(joint == j)
        o = np.flatnonzero(joint != j)
        if (np.abs(css.A[np.ix_(s, o)]).max(initial=0.0) or np.abs(css.C[j, o]).max(initial=0.0)
                or np.abs(np.delete(css.B[s], j, axis=1)).max(initial=0.0)
                or np.abs(np.delete(css.D[j], j)).max(initial=0.0)):
            raise InputError(f"analyze: the controller's decentralized step couples joint {j + 1} to others")
        out.append((css.A[np.ix_(s, s)], css.B[s, j], css.C[j, s], float(css.D[j, j])))
    return out


def ladrc_joint_ss(ctrl: LADRC, j: int) -> JointSS:
    """Joint ``j`` (0-based) of a LADRC's decentralized part: :func:`joint_ss`."""
    return joint_ss(ctrl)[j]


def pid_joint_ss(ctrl: PID, j: int) -> JointSS:
    """Joint ``j`` (0-based) of a PID: :func:`joint_ss` (with ``K_i = 0`` no integrator state: the
    output does not read it, :func:`.probe.observable_states`)."""
    return joint_ss(ctrl)[j]


def operating_point(plant, q: np.ndarray, v: np.ndarray | None = None, a: np.ndarray | None = None) -> OperatingPoint:
    """The plant's operating torque about ``(q, v, a)``: ``ID(q, v, a)`` of the links (rigid joints' rotor
    inertia in it) ``+ B_m a`` on flexible joints ``+ F_v v`` (the drives' viscous friction)."""
    n = plant.n
    q = np.asarray(q, dtype=float)
    v = np.zeros(n) if v is None else np.asarray(v, dtype=float)
    a = np.zeros(n) if a is None else np.asarray(a, dtype=float)
    model = plant.robot.model
    tau = np.array(pin.rnea(model, model.createData(), q, v, a), dtype=float)
    d = plant.drives
    tau += np.where(np.asarray(plant.flexible, dtype=bool), d.rotor_inertia * a, 0.0) + d.viscous * v
    return OperatingPoint(q.copy(), v.copy(), tau)


# --- plant ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PlantLinearization:
    """The continuous linearized plant at one operating point.

    Attributes
    ----------
    A : ndarray, shape (nx, nx)
        State ``[δq, δv, δθ_f, δw_f]`` (rad, rad/s, rad, rad/s), ``nx = 2n + 2 n_f``.
    B : ndarray, shape (nx, n), input ``δτ`` (N·m)
    C : ndarray, shape (n_m, nx), the measured channels: the angles (rad), or for the blended
        modes ``[θ or q (n), q (rad) or tau_J (N·m) (n)]`` (``n_m = 2n``)
    flexible : ndarray, shape (n,), bool
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    flexible: np.ndarray


def linearize_plant(plant, q: np.ndarray, v: np.ndarray | None = None, a: np.ndarray | None = None,
                    measure: str = "link") -> PlantLinearization:
    """Linearize the plant about ``(q, v)`` moving with acceleration ``a`` (see the module docstring).

    Parameters
    ----------
    plant : Plant
    q : ndarray, shape (n,), rad
    v : ndarray, shape (n,), rad/s, optional (default 0)
    a : ndarray, shape (n,), rad/s², optional (default 0): the operating torque is ``ID(q, v, a)``
    measure : {"link", "motor", "motor+link", "motor+torque"}
        What the sensors read on flexible joints (the blended modes: both channels).
    """
    n = plant.n
    q = np.asarray(q, dtype=float)
    v = np.zeros(n) if v is None else np.asarray(v, dtype=float)
    a = np.zeros(n) if a is None else np.asarray(a, dtype=float)
    robot = plant.robot  # armature on rigid joints, no friction (the drives carry it)
    model = robot.model
    data = model.createData()
    tau_link = np.array(pin.rnea(model, data, q, v, a))
    dq, dv, minv = (np.array(m, dtype=float) for m in pin.computeABADerivatives(model, data, q, v, tau_link))
    minv = np.triu(minv) + np.triu(minv, 1).T
    d = plant.drives
    flex = np.asarray(plant.flexible, dtype=bool)
    fi = np.flatnonzero(flex)
    nf = fi.size
    nx = 2 * n + 2 * nf
    iq, iv = np.arange(n), n + np.arange(n)
    ith, iw = 2 * n + np.arange(nf), 2 * n + nf + np.arange(nf)
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n))
    A[iq, iv] = 1.0
    # δτ_link = S_x x + S_u δτ, row per joint
    S_x = np.zeros((n, nx))
    S_u = np.zeros((n, n))
    motor_side = d.friction_side == "motor"
    for j in range(n):
        if not flex[j]:
            S_u[j, j] = 1.0
            S_x[j, iv[j]] -= d.viscous[j]
        else:
            f = int(np.searchsorted(fi, j))
            k, c = d.stiffness[j], d.damping[j]
            S_x[j, ith[f]] += k
            S_x[j, iq[j]] -= k
            S_x[j, iw[f]] += c
            S_x[j, iv[j]] -= c
            if not motor_side:
                S_x[j, iv[j]] -= d.viscous[j]
    A[iv, :] = minv @ S_x
    A[np.ix_(iv, iq)] += dq
    A[np.ix_(iv, iv)] += dv
    B[iv, :] = minv @ S_u
    for f, j in enumerate(fi):
        k, c, bm = d.stiffness[j], d.damping[j], d.rotor_inertia[j]
        A[ith[f], iw[f]] = 1.0
        A[iw[f], ith[f]] -= k / bm
        A[iw[f], iq[j]] += k / bm
        A[iw[f], iw[f]] -= c / bm
        A[iw[f], iv[j]] += c / bm
        if motor_side:
            A[iw[f], iw[f]] -= d.viscous[j] / bm
        B[iw[f], j] = 1.0 / bm
    blended = measure in ("motor+link", "motor+torque")
    C = np.zeros((2 * n if blended else n, nx))
    for j in range(n):
        if flex[j] and (measure == "motor" or blended):
            C[j, ith[int(np.searchsorted(fi, j))]] = 1.0
        else:
            C[j, iq[j]] = 1.0
        if measure == "motor+link":
            C[n + j, iq[j]] = 1.0
        elif measure == "motor+torque" and flex[j]:  # tau_J = k (θ − q) + d (w − v)
            f = int(np.searchsorted(fi, j))
            k, c = d.stiffness[j], d.damping[j]
            C[n + j, ith[f]], C[n + j, iq[j]] = k, -k
            C[n + j, iw[f]], C[n + j, iv[j]] = c, -c
    return PlantLinearization(A, B, C, flex)


#: :func:`zoh`'s memo, ``{(A, B, h) as bytes: (A_d, B_d)}``, at most :data:`ZOH_MEMO_SIZE` entries (emptied
#: when full). ``zoh`` is a pure function of its arguments; the coupled analysis discretizes the same
#: linearized plant for every controller, and for every member of an uncertainty set that shares the plant
#: (members that differ only in their delay or encoder): the matrix exponential is computed once for them.
_ZOH_MEMO: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
ZOH_MEMO_SIZE = 4096


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: ``expm([[A, B], [0, 0]] h) = [[A_d, B_d], [0, I]]``.

    The same ``(A, B, h)`` (bit for bit) gives the same arrays, computed once (:data:`_ZOH_MEMO`); they are
    read-only.

    Returns
    -------
    A_d : ndarray, shape (nx, nx), read-only
    B_d : ndarray, shape (nx, nu), read-only
    """
    A = np.ascontiguousarray(A, dtype=float)
    B = np.ascontiguousarray(B, dtype=float)
    key = (A.shape, B.shape, A.tobytes(), B.tobytes(), float(h))
    hit = _ZOH_MEMO.get(key)
    if hit is not None:
        return hit
    nx, nu = B.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx] = A
    M[:nx, nx:] = B
    E = expm(M * h)
    Ad, Bd = E[:nx, :nx].copy(), E[:nx, nx:].copy()
    Ad.flags.writeable = False
    Bd.flags.writeable = False
    if len(_ZOH_MEMO) >= ZOH_MEMO_SIZE:
        _ZOH_MEMO.clear()
    _ZOH_MEMO[key] = (Ad, Bd)
    return Ad, Bd


# --- closed loop ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClosedLoop:
    """The sampled closed loop at one operating point.

    Attributes
    ----------
    matrix : ndarray, shape (N, N)
        Transition matrix, state ``[plant x (nx), delay line (d·n), controllers (Σ m_j)]``.
    sample_time : float, s
    n, nx, delay : int
        Joints, plant states, delay in samples.
    angle_index : ndarray, shape (n,), int
        Where each joint's link angle sits in the state.
    """

    matrix: np.ndarray
    sample_time: float
    n: int
    nx: int
    delay: int
    angle_index: np.ndarray

    def eigenvalues(self) -> np.ndarray:
        """Closed-loop eigenvalues ``z``, shape (N,), complex."""
        return np.linalg.eigvals(self.matrix)

    def worst_mode(self) -> tuple[float, int, complex]:
        """``(max_real_s, worst joint (1-based), z)``: the largest ``Re(ln z)/h`` (1/s), the joint whose
        angle carries the largest share of that mode's eigenvector, and the eigenvalue."""
        w, V = np.linalg.eig(self.matrix)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.log(w.astype(complex)) / self.sample_time
        re = np.where(np.abs(w) > 0, s.real, -np.inf)
        i = int(np.argmax(re))
        share = np.abs(V[self.angle_index, i])
        return float(re[i]), int(np.argmax(share)) + 1, complex(w[i])


class LoopTooLarge(InputError):
    """The linearized closed loop would have more than :data:`MAX_LOOP_STATES` states."""


def closed_loop(Ad: np.ndarray, Bd: np.ndarray, Cm: np.ndarray, ctrl: ControllerSS | list[JointSS], delay: int,
                h: float, angle_index: np.ndarray | None = None) -> ClosedLoop:
    """Assemble plant ``(A_d, B_d, C_m)``, a ``delay``-sample line and the controller.

    Parameters
    ----------
    Ad, Bd, Cm : ndarray, shapes (nx, nx), (nx, n), (n_m, nx)
    ctrl : ControllerSS (from the ``n_m`` measured channels: compose a blended sensor first,
        :func:`sensed`), or list of JointSS (length n, independent joints)
    delay : int, samples
    h : float, s

    Raises
    ------
    LoopTooLarge
        More than :data:`MAX_LOOP_STATES` states (a long delay line), before anything is allocated.
    """
    nx, n = Bd.shape
    nm = Cm.shape[0]  # measured channels: n, or 2n for a blended sensor (then ctrl takes all of them)
    nd = delay * nm
    c = decentralized(ctrl) if isinstance(ctrl, list) else ctrl
    Ac, Bc, Cc, Dc = c.A, c.B, c.C, c.D
    nc = Ac.shape[0]
    N = nx + nd + nc
    if N > MAX_LOOP_STATES:
        raise LoopTooLarge(f"sensors.delay_samples: the linearized loop with {delay} sample(s) of delay has {N} "
                           f"states (plant {nx}, delay line {nd}, controller {nc}), more than the analysis limit "
                           f"{MAX_LOOP_STATES}: analyze a shorter delay")
    # m(k) = Y z(k): the measured channels, from the plant (no delay) or the line's last stage
    Y = np.zeros((nm, N))
    if delay == 0:
        Y[:, :nx] = Cm
    else:
        Y[:, nx + (delay - 1) * nm:nx + delay * nm] = np.eye(nm)
    U = Cc @ np.hstack([np.zeros((nc, nx + nd)), np.eye(nc)]) if nc else np.zeros((n, N))
    U = U + Dc @ Y  # u(k) = U z(k)
    T = np.zeros((N, N))
    T[:nx, :nx] = Ad
    T[:nx] += Bd @ U
    if delay:
        T[nx:nx + nm, :nx] = Cm
        for s in range(1, delay):
            T[nx + s * nm:nx + (s + 1) * nm, nx + (s - 1) * nm:nx + s * nm] = np.eye(nm)
    T[nx + nd:, nx + nd:] += Ac
    T[nx + nd:] += Bc @ Y
    idx = np.arange(n) if angle_index is None else np.asarray(angle_index)
    return ClosedLoop(T, float(h), n, nx, int(delay), idx)


class LoopMemo:
    """:func:`loop_at`'s two costly parts kept between calls, each a pure function of values: the plant's
    (``C_m``, ``A_d``, ``B_d``, :class:`OperatingPoint`) per plant (its content,
    :func:`.fingerprint.content_key` of the links' model, the drives and the flexible joints), measured
    channels, sample time and ``(q, v, a)``; the controller's :class:`ControllerSS` per controller (its
    content) and operating point. A repeated part is thus bit for bit what computing it again gives: the
    controllers of a scenario share the plant's, and the members of an uncertainty set that differ only
    in their delay or encoder share both. At most ``size`` entries each (emptied when full).
    """

    def __init__(self, size: int = 4096) -> None:
        self.size = int(size)
        self._plants: dict = {}
        self._controllers: dict = {}

    def keys(self, setup, ctrl) -> tuple | None:
        """``(plant key, controller key)`` of ``setup``'s plant and ``ctrl``, or ``None`` where one holds
        something not read by value (then :func:`loop_at` computes without the memo)."""
        from .fingerprint import Unkeyable, content_key

        p = setup.plant
        try:
            return (content_key((p.robot.model, p.drives, np.asarray(p.flexible, dtype=bool))),
                    content_key(ctrl))
        except Unkeyable:
            return None

    @staticmethod
    def _get(store: dict, size: int, key, compute):
        hit = store.get(key)
        if hit is None:
            hit = compute()
            if len(store) >= size:
                store.clear()
            store[key] = hit
        return hit


def pose_free_ss(ctrl) -> ControllerSS | None:
    """``ctrl``'s :class:`ControllerSS` when its realization takes no operating point (PID; LADRC
    ``model = "none"`` with a fixed ``b0``): realized once, at the origin, instead of at each pose; else
    ``None`` (a model-aware law is linearized at each pose). At another pose the probe would give the same
    matrices to rounding (about 1e-16 relative: the unit perturbations added to another angle)."""
    if ctrl.nominal is not None:  # (the controller class contract: the model it knows, or None)
        return None
    try:
        return controller_ss(ctrl, None)
    except InputError:
        return None


def loop_at(setup, ctrl, q: np.ndarray, v: np.ndarray | None = None, a: np.ndarray | None = None, *,
            memo: LoopMemo | None = None, keys: tuple | None = None,
            fixed: ControllerSS | None = None) -> ClosedLoop:
    """The closed loop of controller object ``ctrl`` on ``setup``'s plant about ``(q, v, a)``.

    ``memo`` with ``keys`` (its :meth:`LoopMemo.keys` of ``setup`` and ``ctrl``, computed once by the
    caller): the plant's and the controller's parts are taken from it where computed before. ``fixed``:
    ``ctrl``'s :func:`pose_free_ss`, used at every pose (the operating torque is still checked against
    the controller's torque limit, as :func:`controller_ss` does)."""
    sens = setup.sensor.for_plant(setup.plant.any_flexible)
    sampling = setup.sampling  # the run's h and delay
    h = sampling.sample_time

    def plant_part():
        lin = linearize_plant(setup.plant, q, v, a, sens.measure)
        Ad, Bd = zoh(lin.A, lin.B, h)
        return lin.C, Ad, Bd, operating_point(setup.plant, q, v, a)

    if memo is None or keys is None:
        C, Ad, Bd, op = plant_part()
        if fixed is None:
            css = controller_ss(ctrl, op)
    else:
        n = setup.plant.n
        at = tuple(np.asarray(np.zeros(n) if x is None else x, dtype=float).tobytes() for x in (q, v, a))
        C, Ad, Bd, op = memo._get(memo._plants, memo.size, (keys[0], sens.measure, float(h).hex(), at), plant_part)
        if fixed is None:
            check = (op.q.tobytes(), op.v.tobytes(), op.tau.tobytes())
            css = memo._get(memo._controllers, memo.size, (keys[1], check), lambda: controller_ss(ctrl, op))
    if fixed is not None:
        from .probe import check_limits

        check_limits(ctrl, np.asarray(op.tau, dtype=float))
        css = fixed
    return closed_loop(Ad, Bd, C, sensed(css, sens, setup.plant, h), sampling.delay_samples, h)


def sensor_ss(spec, plant, h: float) -> ControllerSS | None:
    """The blended sensor's low-pass (module docstring) as a system from the two channels
    ``m = [m_θ, m_2]`` (2n) to the controller's measurement ``y`` (n), state ``p(k−1)``; ``None``
    for a one-channel ``measure``.

    Parameters
    ----------
    spec : SensorSpec, as simulated (``spec.for_plant``)
    plant : Plant (its stiffness for ``"motor+torque"``)
    h : float, s
    """
    if spec.channels == 1:
        return None
    n = plant.n
    a = spec.filter_coefficient(h)
    Dm = np.zeros((n, 2 * n))  # the measured deflection d = D m
    if spec.measure == "motor+link":
        Dm[:, :n], Dm[:, n:] = -np.eye(n), np.eye(n)
    else:  # motor+torque: d = −m_τ / k on flexible joints, 0 on rigid ones
        for j in np.flatnonzero(np.asarray(plant.flexible, dtype=bool)):
            Dm[j, n + j] = -1.0 / plant.drives.stiffness[j]
    pick = np.hstack([np.eye(n), np.zeros((n, n))])
    return ControllerSS((1.0 - a) * np.eye(n), a * Dm, (1.0 - a) * np.eye(n), pick + a * Dm)


def series(first: ControllerSS, second: ControllerSS) -> ControllerSS:
    """``second`` driven by the output of ``first`` (state ``[w_first, w_second]``)."""
    m1, m2 = first.A.shape[0], second.A.shape[0]
    A = np.zeros((m1 + m2, m1 + m2))
    A[:m1, :m1] = first.A
    A[m1:, :m1] = second.B @ first.C
    A[m1:, m1:] = second.A
    B = np.vstack([first.B, second.B @ first.D])
    C = np.hstack([second.D @ first.C, second.C])
    return ControllerSS(A, B, C, second.D @ first.D)


def sensed(ctrl: ControllerSS, spec, plant, h: float) -> ControllerSS:
    """``ctrl`` fed through the blended sensor's low-pass where ``spec`` has one (:func:`sensor_ss`)."""
    s = sensor_ss(spec, plant, h)
    return ctrl if s is None else series(s, ctrl)


@dataclass(frozen=True)
class PoseStability:
    """The coupled loop at one pose.

    Attributes
    ----------
    t : float, s
        Time on the reference (0 for the start pose).
    pose : {"start", "reference"}
    q : ndarray, shape (n,), rad
    max_real_s : float, 1/s
    worst_joint : int (1-based)
    """

    t: float
    pose: str
    q: np.ndarray
    max_real_s: float
    worst_joint: int

    @property
    def stable(self) -> bool:
        """All closed-loop eigenvalues strictly inside the unit circle."""
        return self.max_real_s < 0.0

    def to_dict(self) -> dict:
        return {"t": float(self.t), "pose": self.pose, "q": [float(x) for x in self.q],
                "max_real_s": float(self.max_real_s), "stable": bool(self.stable), "worst_joint": self.worst_joint}

    def line(self) -> str:
        where = "start pose q0" if self.pose == "start" else f"reference at t = {self.t:g} s"
        verdict = "stable" if self.stable else "UNSTABLE"
        return (f"{where}: coupled loop {verdict}, slowest mode Re(s) = {self.max_real_s:+.4g} 1/s "
                f"(mostly joint {self.worst_joint})")


def start_pose_stability(setup, name: str) -> PoseStability:
    """The coupled loop of controller ``name`` at the start pose (``q0``, at rest, holding gravity)."""
    cl = loop_at(setup, setup.make_controller(name), setup.q0)
    mr, worst, _ = cl.worst_mode()
    return PoseStability(0.0, "start", setup.q0.copy(), mr, worst)


def coupled_stability(setup, name: str, poses: int = DEFAULT_POSES) -> list[PoseStability]:
    """The start pose, then ``poses`` poses of the reference at ``t = k·duration/poses`` (k = 0..poses−1),
    each linearized about the reference's angle, velocity and acceleration (frozen time); ``poses`` at
    most :data:`MAX_POSES` (``InputError``)."""
    if not 0 <= poses <= MAX_POSES:
        raise InputError(f"--poses: expected an integer from 0 to {MAX_POSES}, got {poses}")
    ctrl = setup.make_controller(name)
    out = [start_pose_stability(setup, name)]
    for t in np.arange(poses) * setup.scenario.duration / max(poses, 1):
        qr, vr, ar = setup.reference.evaluate(float(t))
        mr, worst, _ = loop_at(setup, ctrl, qr, vr, ar).worst_mode()
        out.append(PoseStability(float(t), "reference", np.array(qr, dtype=float), mr, worst))
    return out


# --- per-joint margins with the delay, noise gain with the encoder ----------------------------------

@dataclass(frozen=True)
class JointMargins:
    """Single-joint loop ``L(z) = −C_j(z) z^{−d} P_j(z)`` at ``b_j`` (see the module docstring).

    Attributes
    ----------
    joint : int (1-based)
    b : float, 1/(kg·m²), the plant gain used
    phase_margin_deg, crossover_rad_s : float (``inf``, ``nan`` without a crossover)
    gain_margin_db : float: ``−20 log10 |L|`` at the phase crossover nearest 0 dB (``inf`` if none)
    noise_gain_nyquist : float, N·m/rad, ``|C_j(−1)|``
    torque_noise : float, N·m, ``|C_j(−1)| σ_y`` (0 with an ideal sensor)
    """

    joint: int
    b: float
    phase_margin_deg: float
    crossover_rad_s: float
    gain_margin_db: float
    noise_gain_nyquist: float
    torque_noise: float

    def to_dict(self) -> dict:
        num = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
        return {"joint": self.joint, "b": self.b, "phase_margin_deg": num(self.phase_margin_deg),
                "crossover_rad_s": num(self.crossover_rad_s), "gain_margin_db": num(self.gain_margin_db),
                "noise_gain_nyquist": num(self.noise_gain_nyquist), "torque_noise": num(self.torque_noise)}


def _siso(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float, z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=complex).reshape(-1)
    M = z[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex)[:, None], (z.size, B.size, 1)))
    return (C @ x)[:, 0] + D


def measurement_std(encoder_counts: int | None, noise_std: float) -> float:
    """``σ_y = sqrt(σ² + Δ²/12)``, rad, with ``Δ = 2π/encoder_counts`` (0 without an encoder)."""
    step = 0.0 if encoder_counts is None else 2.0 * math.pi / encoder_counts
    return math.sqrt(noise_std**2 + step**2 / 12.0)


def joint_margins(css: JointSS, b: float, h: float, delay: int, sigma_y: float, joint: int = 1,
                  points: int = 4000) -> JointMargins:
    """Phase and gain margins of one joint's loop with ``delay`` samples, and its torque noise.

    Parameters
    ----------
    css : JointSS
    b : float, 1/(kg·m²)
        The joint's plant gain.
    h : float, s
    delay : int, samples
    sigma_y : float, rad
    """
    from scipy.optimize import brentq

    Ac, Bc, Cc, Dc = css
    Ap = np.array([[1.0, h], [0.0, 1.0]])
    Bp = b * np.array([0.5 * h * h, h])
    Cp = np.array([1.0, 0.0])

    def L(w: np.ndarray) -> np.ndarray:
        z = np.exp(1j * np.asarray(w, dtype=float) * h)
        return -_siso(Ac, Bc, Cc, Dc, z) * _siso(Ap, Bp, Cp, 0.0, z) * z ** (-delay)

    nyq = math.pi / h
    omega = np.logspace(math.log10(nyq * 1e-6), math.log10(nyq * (1 - 1e-9)), points)
    resp = L(omega)
    g = np.log(np.abs(resp))
    pm, wgc = math.inf, math.nan
    for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        w = brentq(lambda x: float(np.log(np.abs(L(np.array([x]))[0]))), omega[k], omega[k + 1], xtol=1e-12)
        p = (math.degrees(float(np.angle(L(np.array([w]))[0]))) + 360.0) % 360.0 - 180.0
        if abs(p) < abs(pm):
            pm, wgc = p, w
    im = resp.imag
    gm = math.inf
    for k in np.flatnonzero((np.sign(im[:-1]) * np.sign(im[1:]) < 0) & (resp.real[:-1] < 0)):
        w = brentq(lambda x: float(L(np.array([x]))[0].imag), omega[k], omega[k + 1], xtol=1e-12)
        val = L(np.array([w]))[0]
        if val.real < 0:
            m = -20.0 * math.log10(abs(val))
            if abs(m) < abs(gm):
                gm = m
    cn = float(abs(_siso(Ac, Bc, Cc, Dc, np.array([-1.0]))[0]))
    return JointMargins(joint, float(b), pm, wgc, gm, cn, cn * sigma_y)


def margins_of(setup, name: str) -> list[JointMargins]:
    """:func:`joint_margins` of every joint of controller ``name``, ``b_j = [D(q0)⁻¹]_jj`` of the
    rigid-equivalent arm (1 with ``model = "inverse-dynamics"``), the scenario's delay, encoder and noise.
    The noise gain is the whole controller's at the start pose (:func:`controller_ss`): joint ``j``'s
    torque noise is ``‖row j of C(−1)‖ σ_y`` (independent noise on every encoder), so the model terms'
    coupling (and, with inverse dynamics, ``D̂`` turning accelerations into torques) is in it."""
    from ..robot.dynamics import inverse_inertia_diagonal

    ctrl = setup.make_controller(name)
    b = inverse_inertia_diagonal(setup.robot, setup.q0)
    s = setup.sensor
    sig = measurement_std(s.encoder_counts, s.noise_std)
    sampling = setup.sampling
    if ctrl.model == "inverse-dynamics":
        b = np.ones(setup.n)  # q̈ = D⁻¹ D̂ a ≈ a: unit gain with the exact model
    out = [joint_margins(c, float(b[j]), sampling.sample_time, sampling.delay_samples, sig, j + 1)
           for j, c in enumerate(joint_ss(ctrl))]
    full = controller_ss(ctrl, operating_point(setup.plant, setup.q0))
    m = full.A.shape[0]
    nyq = full.C @ np.linalg.solve(-np.eye(m) - full.A, full.B) + full.D  # C(z = −1), shape (n, n)
    gains = np.linalg.norm(nyq, axis=1)
    return [dataclasses.replace(jm, noise_gain_nyquist=float(g), torque_noise=float(g) * sig)
            for jm, g in zip(out, gains)]


@dataclass(frozen=True)
class CoupledAnalysis:
    """The coupled-loop read-out of one controller of a scenario.

    Attributes
    ----------
    controller : str
    poses : list of PoseStability (the start pose first)
    margins : list of JointMargins
    """

    controller: str
    poses: list[PoseStability]
    margins: list[JointMargins]

    @property
    def stable_along_reference(self) -> bool:
        """Stable at every analysed pose (the start pose included)."""
        return all(p.stable for p in self.poses)

    def to_dict(self) -> dict:
        return {"coupled": [p.to_dict() for p in self.poses], "stable_along_reference": self.stable_along_reference,
                "margins_with_delay": [m.to_dict() for m in self.margins]}

    def text(self, delay: int, sigma_y: float) -> str:
        out = [f"{self.controller}: the whole sampled loop linearized on the coupled arm (gravity, coupling, "
               f"viscous friction, drive inertia, flexible joints, ZOH, {delay} sample(s) of delay; frozen time):"]
        out += [f"  {p.line()}" for p in self.poses]
        out.append(f"  stable along the reference: {'yes' if self.stable_along_reference else 'NO'}")
        out.append(f"  per-joint margins with the delay, torque noise with sigma_y = {sigma_y:.3g} rad:")
        for m in self.margins:
            pm = "none" if not math.isfinite(m.phase_margin_deg) else f"{m.phase_margin_deg:.1f} deg"
            gm = "inf" if not math.isfinite(m.gain_margin_db) else f"{m.gain_margin_db:.2f} dB"
            wc = "-" if not math.isfinite(m.crossover_rad_s) else f"{m.crossover_rad_s:.3g} rad/s"
            out.append(f"    joint {m.joint}: PM {pm} at {wc}, GM {gm}, |C(-1)| {m.noise_gain_nyquist:.4g} N m/rad, "
                       f"torque noise {m.torque_noise:.3g} N m")
        return "\n".join(out)


def analyze_coupled(setup, name: str, poses: int = DEFAULT_POSES) -> CoupledAnalysis:
    """:func:`coupled_stability` and :func:`margins_of` of controller ``name`` (any registered type)."""
    if name not in setup.scenario.controllers:
        raise InputError(f"--controller: no controller named {name!r} in scenario {setup.scenario.name!r} "
                         f"(available: {', '.join(setup.scenario.controllers)})")
    return CoupledAnalysis(name, coupled_stability(setup, name, poses), margins_of(setup, name))


def start_pose_warnings(setup) -> list[str]:
    """One line per controller of ``setup`` whose coupled loop is unstable at the start pose, or whose
    check was skipped (too many states, a numerically unusable linearization): ``ladrc run`` prints
    them on stderr before it runs."""
    out = []
    for name in setup.scenario.controllers:
        try:
            with np.errstate(all="ignore"):
                p = start_pose_stability(setup, name)
        except LoopTooLarge as exc:
            out.append(f"{name}: start-pose stability check skipped ({exc})")
            continue
        except InputError:  # a controller law without a linear model: nothing to say about it
            continue
        except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError, ValueError) as exc:
            out.append(f"{name}: start-pose stability check skipped (the linearized loop is not numerically "
                       f"usable: {type(exc).__name__})")
            continue
        if not p.stable:
            out.append(f"{name}: the coupled loop is unstable at the start pose (linearized: "
                       f"Re(s) = {p.max_real_s:+.3g} 1/s, mostly joint {p.worst_joint}); running anyway "
                       f"(ladrc analyze explains)")
    return out
