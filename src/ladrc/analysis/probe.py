"""A controller as a discrete linear system, read from its own per-sample step.

The coupled analysis (:mod:`.coupled`) does not re-derive any controller's law: it runs the
controller's own ``update`` (which calls its declared per-sample function,
:attr:`~ladrc.controllers.declaration.ControllerType.sample`) on a private copy, with the state
``x`` (the type's :attr:`~ladrc.controllers.declaration.ControllerType.state_rows`, every joint,
row-major: ``x[r·n + j]`` is row ``r`` of joint ``j``) and the inputs ``u = [y, q_ref, v_ref, a_ref]``
(4n; the analysis probes ``y`` alone unless asked, the reference being exogenous) set, and reads the
next state and the torque. Where the limits are inactive the step is affine,

    x(k+1) = A x(k) + B u(k) + c,    τ(k) = C x(k) + D u(k) + d,

so unit perturbations of each state and input about the operating point give ``A, B, C, D`` exactly
(:func:`affine_jacobian`); second probes (all at once, both signs) check that the step is affine there,
and a step that is not (a clamp, a branch) is refused with :class:`~ladrc.errors.InputError`.

What the probe copy changes, in a stated way:

* **limits**: off (``limits = None``): actuator limits are not in the linear model. A controller whose
  torque limit is reached at the operating torque ``τ*`` is refused (:func:`check_limits`).
* **model terms** (the controller's ``model`` is not ``"none"``: its ``model_terms(q, v) -> (k, D)``
  method, the nominal model at the measured ``q`` and the observer's ``v``): replaced by their
  first-order expansion about ``(q*, v*)`` from Pinocchio's derivatives (:func:`linear_model_terms`),
  so the step stays affine. ``"gravity"``: ``k = Ĝ(q) + F̂_v v``, ``∂k/∂q = ∂Ĝ/∂q``
  (``computeGeneralizedGravityDerivatives``), ``∂k/∂v = F̂_v``, ``D`` unused. ``"inverse-dynamics"``:
  ``τ = k + D a`` with ``D = D̂(q*)`` frozen and ``∂k/∂q = ∂RNEÂ/∂q``, ``∂k/∂v = ∂RNEÂ/∂v + F̂_v`` at
  ``(q*, v*, a*)`` (``computeRNEADerivatives``; ``∂RNEÂ/∂q`` holds ``∂D̂/∂q a*``), ``a* = D̂⁻¹(τ* − n̂(q*,
  v*) − F̂_v v*)`` the commanded acceleration that gives the operating torque.
* **scheduled ``b0``** (``b0_j = [D̂(q)⁻¹]_jj`` every sample: the type's declared
  :attr:`~ladrc.controllers.declaration.ModelStages.schedule`, flagged in its parameter row
  :attr:`~ladrc.controllers.declaration.ModelStages.scheduled`): frozen at ``b0(q*)`` in the copy's
  parameters (the declared schedule run once on ``D̂(q*)``, the flag cleared); the schedule's slope enters the output only, ``δτ += −(τ* − k*)_j/b0_j ∂b0_j/∂q δy``
  (``computeABADerivatives``, :func:`b0_schedule`; the observer's prediction input ``b0 τ`` is the
  commanded acceleration whatever ``b0`` is, so it has no slope term). With ``model = "inverse-dynamics"``
  the torque does not read ``b0`` and the observer's input ``b0 a`` has a slope ``a* ∂b0/∂q`` that is
  left out (zero at rest with an exact model).
* **states the output never depends on** (no path of nonzero entries of ``A`` from the state to a
  nonzero column of ``C``) are dropped (:func:`observable_states`): a row the step never reads (PID's
  ``V0``, used only at the first sample) and an integrator whose gain is 0 (PID with ``ki = 0``:
  it would be an eigenvalue at ``z = 1``, reported as not stable).

For the per-joint margins the *decentralized* step is probed: model terms ``k = 0, D = I`` (so the
inverse-dynamics law is seen through ``D̂``, unit gain) and a scheduled ``b0`` at its initial value.
"""

from __future__ import annotations

import copy

import numpy as np
import pinocchio as pin

from ..errors import InputError

#: Relative tolerance of the affinity check (the second probe against the first).
AFFINE_RTOL = 1e-9


def affine_jacobian(step, x0: np.ndarray, u0: np.ndarray, what: str = "the controller's step"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of an affine ``step(x, u) -> (x_next, out)`` about ``(x0, u0)``, by unit vectors.

    Parameters
    ----------
    step : callable
        ``step(x, u)`` with ``x`` shape (m,), ``u`` shape (p,); returns ``(x_next (m,), out (r,))``; must not
        keep state of its own between calls.
    x0, u0 : ndarray, shapes (m,), (p,)

    Returns
    -------
    A, B, C, D : ndarray, shapes (m, m), (m, p), (r, m), (r, p)

    Raises
    ------
    InputError
        ``step`` is not affine about ``(x0, u0)``: two second probes, every state and input perturbed at
        once (by ``d`` and ``−2d``, mixed signs), differ from ``J d`` by more than :data:`AFFINE_RTOL`
        relative to the values' size.
    """
    x0, u0 = np.asarray(x0, dtype=float), np.asarray(u0, dtype=float)
    m, p = x0.size, u0.size
    f0 = np.concatenate(step(x0, u0))
    cols = []
    for i in range(m + p):
        e = np.zeros(m + p)
        e[i] = 1.0
        cols.append(np.concatenate(step(x0 + e[:m], u0 + e[m:])) - f0)
    J = np.column_stack(cols)
    scale = max(1.0, float(np.abs(f0).max(initial=0.0)), float(np.abs(J).max(initial=0.0)))
    err = 0.0
    mix = np.where(np.arange(m + p) % 2 == 0, 0.5, -0.25)
    for d in (mix, -2.0 * mix):  # every column at once, both signs: superposition holds where affine
        err = max(err, float(np.abs(np.concatenate(step(x0 + d[:m], u0 + d[m:])) - f0 - J @ d).max()))
    if not err <= AFFINE_RTOL * scale:
        raise InputError(f"analyze: {what} is not affine in its state and inputs at the operating point "
                         f"(a second probe differs by {err:.3g}; a limit, clamp or branch active there?)")
    return J[:m, :m], J[:m, m:], J[m:, :m], J[m:, m:]


def observable_states(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The states the output depends on, in order: those with a nonzero column of ``C``, and every state
    with a nonzero entry of ``A`` into one of them (repeated). Shape (m_kept,), indices into ``A``."""
    keep = np.any(C != 0.0, axis=0)
    while True:
        more = keep | np.any(A[keep] != 0.0, axis=0)
        if (more == keep).all():
            return np.flatnonzero(keep)
        keep = more


def linear_model_terms(ctrl, q: np.ndarray, v: np.ndarray, tau: np.ndarray):
    """The controller's ``model_terms(q, v) -> (k, D)`` to first order about ``(q*, v*)`` (module doc):
    a function of the same signature, affine in ``q`` and ``v``; ``tau``: the operating torque (N·m)."""
    from ..robot.dynamics import gravity_torque

    m = ctrl.nominal
    model, data = m.model, m.model.createData()
    n = q.size
    fv = np.asarray(m.viscous_friction, dtype=float)
    if ctrl.model == "gravity":
        Jq = np.array(pin.computeGeneralizedGravityDerivatives(model, data, q), dtype=float)
        k0, Jv, D = gravity_torque(m, q) + fv * v, np.diag(fv), np.zeros((n, n))
    else:  # "inverse-dynamics"
        D = np.array(pin.crba(model, data, q), dtype=float)
        D = np.triu(D) + np.triu(D, 1).T
        nle = np.array(pin.rnea(model, data, q, v, np.zeros(n)), dtype=float)
        a = np.linalg.solve(D, tau - nle - fv * v)
        dq, dv, _ = (np.array(x, dtype=float) for x in pin.computeRNEADerivatives(model, data, q, v, a))
        k0, Jq, Jv = nle + fv * v, dq, dv + np.diag(fv)
    return lambda qq, vv: (k0 + Jq @ (np.asarray(qq) - q) + Jv @ (np.asarray(vv) - v), D)


def b0_schedule(ctrl, q: np.ndarray, tau: np.ndarray, k_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A scheduled ``b0``'s value ``b0(q*) = diag D̂(q*)⁻¹`` (n,) and its output term
    ``−(τ* − k*)_j/b0_j ∂b0_j/∂q`` (n, n), N·m/rad, on the controller's nominal model.

    ``∂b0_j/∂q`` is row ``j`` of ``∂(D̂⁻¹ e_j)/∂q``, from Pinocchio's ``computeABADerivatives`` at rest
    with ``τ = Ĝ(q*) + e_j``: ``∂q̈/∂q = ∂D̂⁻¹/∂q e_j − D̂⁻¹ ∂Ĝ/∂q``."""
    m = ctrl.nominal
    model, data = m.model, m.model.createData()
    n = q.size
    Minv = np.array(pin.computeMinverse(model, data, q), dtype=float)
    Minv = np.triu(Minv) + np.triu(Minv, 1).T
    dG = np.array(pin.computeGeneralizedGravityDerivatives(model, data, q), dtype=float)
    G = np.array(pin.computeGeneralizedGravity(model, data, q), dtype=float)
    db = np.empty((n, n))
    for j in range(n):
        ddq_dq = np.array(pin.computeABADerivatives(model, data, q, np.zeros(n), G + np.eye(n)[j])[0], dtype=float)
        db[j] = (ddq_dq + Minv @ dG)[j]
    b0 = np.diag(Minv).copy()
    return b0, -((tau - k_star) / b0)[:, None] * db


def check_limits(ctrl, tau: np.ndarray) -> None:
    """Refuse an operating torque at or beyond the controller's torque limit (the step saturates there).

    Raises
    ------
    InputError
    """
    if ctrl.limits is None:
        return
    lim = ctrl.limits.torque_limit
    over = np.flatnonzero(np.abs(tau) >= np.asarray(lim, dtype=float))
    if over.size:
        j = int(over[0])
        raise InputError(f"analyze: joint {j + 1}'s operating torque {tau[j]:.4g} N·m is at the torque_limit "
                         f"{float(lim[j]):.4g} N·m: the controller's step saturates there (not linear)")


def _probe_copy(ctrl):
    """A copy of ``ctrl`` with its own arrays (the original is never touched) and its limits off."""
    c = copy.copy(ctrl)
    for key, value in vars(ctrl).items():
        if isinstance(value, np.ndarray):
            setattr(c, key, value.copy())
    c.limits = None
    return c


def probe_controller(ctrl, q: np.ndarray, v: np.ndarray, tau: np.ndarray, decentralized: bool = False,
                     references: bool = False) -> tuple:
    """The controller's step as ``(A, B, C, D, B_ref, D_ref, kept)`` about the operating point (module doc).

    Parameters
    ----------
    ctrl : a registered controller (the declaration's class contract)
    q, v, tau : ndarray, shape (n,)
        The operating point: pose (rad), velocity (rad/s), the plant's operating torque (N·m).
    decentralized : bool
        Model terms ``k = 0, D = I``, a scheduled ``b0`` at its initial value (the per-joint margins).
    references : bool
        Also probe the reference inputs ``[q_ref, v_ref, a_ref]`` (exogenous: not in the loop's matrix, so
        the coupled analysis leaves them out; the reference is held at ``(q*, v*, 0)`` otherwise).

    Returns
    -------
    A : (m, m); B : (m, n) from ``y`` (rad); C : (n, m) to ``τ`` (N·m); D : (n, n) N·m/rad;
    B_ref, D_ref : (m, 3n) from ``[q_ref, v_ref, a_ref]`` (``None`` unless ``references``); kept : (m,) the kept states' indices in the
    step's state (row-major, ``row·n + joint``).
    """
    from ..controllers.registry import controller_type

    entry = controller_type(ctrl)
    if entry is None:
        raise InputError(f"analyze: no linear model of a {type(ctrl).__name__} controller (not a registered type)")
    n = ctrl.n
    c = _probe_copy(ctrl)
    model = ctrl.model
    stages = entry.model_stages  # a scheduled gain: the declared schedule, its flag row set (module doc)
    flag = entry.param_rows.index(stages.scheduled) if stages is not None else None
    scheduled = flag is not None and ctrl.params[flag, 0] != 0.0
    k_star = np.zeros(n)
    if model != "none":
        if decentralized:
            c.model_terms = lambda qq, vv: (np.zeros(n), np.eye(n))
        else:
            c.model_terms = linear_model_terms(ctrl, q, v, tau)
            k_star = c.model_terms(q, v)[0] if model == "gravity" else k_star
    slope = np.zeros((n, n))
    if scheduled:
        par = np.array(ctrl.params, dtype=float)
        par[flag] = 0.0  # the copy keeps the gain it is given
        if not decentralized:
            from ..robot.dynamics import mass_matrix

            _, slope = b0_schedule(ctrl, q, tau, k_star)
            if model == "inverse-dynamics":  # τ does not read b0; its slope on the observer's input is left out
                slope = np.zeros((n, n))
            stages.schedule(par, ctrl.sample_time, mass_matrix(ctrl.nominal, q), np.empty((n + 1, n)))
        c.params = par
    c.reset(q, v)
    shape = c._state.shape
    u0 = np.concatenate([q, q, v, np.zeros(n)] if references else [q])
    ref = (q, v, np.zeros(n))
    c.update(0.0, q, *ref)  # started: every later sample predicts

    def step(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c._state[:] = x.reshape(shape)
        tau_k = c.update(0.0, u[:n], *(u[n:].reshape(3, n) if references else ref))
        return c._state.reshape(-1).copy(), np.asarray(tau_k, dtype=float)

    A, Bu, C, Du = affine_jacobian(step, np.zeros(c._state.size), u0, f"the {entry.name} controller's step")
    kept = observable_states(A, C)
    A, Bu, C = A[np.ix_(kept, kept)], Bu[kept], C[:, kept]
    refs = (Bu[:, n:], Du[:, n:]) if references else (None, None)
    return A, Bu[:, :n], C, Du[:, :n] + slope, *refs, kept
