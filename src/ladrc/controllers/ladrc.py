"""Per-joint linear active disturbance rejection control (LADRC).

Each joint ``j`` is treated as ``q̈_j = f_j + b0_j tau_j`` (the paper's eq. 8):
``f_j`` lumps the nonlinear dynamics, the coupling of the other joints, friction,
external torques and the error of the nominal gain ``b0_j``. A third-order linear
extended state observer (LESO) estimates ``z = [q_j, q̇_j, f_j]`` and the control
law cancels the estimate.

Discretization: the LESO is the zero-order-hold *current* observer of
Miklosovic, Radke & Gao (2006). With ``Φ`` and ``Γ`` the exact ZOH discretization
of the double integrator plus extended state, one sample is

    predict:  z̄ = Φ ẑ(k-1) + Γ u(k-1)
    correct:  ẑ(k) = z̄ + L (y(k) - z̄_1)

with ``L = [1 - β³, 3(1-β)²(1+β)/(2h), (1-β)³/h²]`` and ``β = exp(-ω_o h)``,
so the estimation error obeys ``e(k) = (I - L C) Φ e(k-1)`` whose three
eigenvalues are all ``β`` (observer poles at ``exp(-ω_o h)``).

Control laws (the 1/b0 that the paper's eq. 12 omits is restored):

* paper (default): ``tau = (K_p (q_ref - ẑ1) - K_d ẑ2 - ẑ3) / b0``
* tracking (``feedforward=True``):
  ``tau = (a_ref + K_p (q_ref - ẑ1) + K_d (v_ref - ẑ2) - ẑ3) / b0``

with ``K_p = ω_c²`` and ``K_d = 2 ξ ω_c`` (``pd_gains="paper"``, the default).
Sampled at ``h``, those gains put the loop's pair of poles at ``exp(s h)`` of
``(s² + 2ξω_c s + ω_c²)`` only to first order in ``ω_c h``;
``pd_gains="exact"`` (:func:`bandwidth_pd_gains`) chooses ``K_p, K_d`` so that the ZOH
double integrator under state feedback has exactly those poles.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, PlainSerializer, PlainValidator, model_validator

from .._fields import Vec, _keyword_or_vec, _Strict, _values
from .._subset import numba_subset
from ..errors import InputError
from ._arrays import joint_vector, named_vector as _named_vector, sample_inputs
from .declaration import (MODEL_GRAVITY, MODEL_INVERSE_DYNAMICS, MODEL_NONE, MODEL_TERMS, ControllerType, ModelStages,
                          SweepKey, Tunable, TuneHooks)
from .limits import limit_torque, limits_array, make_limits

PdGains = Literal["paper", "exact"]

#: Default ``ω_o / ω_c`` when neither ``wo`` nor ``wo_ratio`` is given (resolved once, here).
DEFAULT_WO_RATIO = 5.0
#: The value of every optional key of a ``type = "ladrc"`` table (:class:`LadrcSpec` takes its defaults
#: from here; ``wo_ratio`` applies when the table gives neither ``wo`` nor ``wo_ratio``).
DEFAULTS = {"wo_ratio": DEFAULT_WO_RATIO, "xi": 1.0, "b0": "model", "feedforward": False, "anti_windup": True,
            "pd_gains": "paper", "model": "none", "model_mass_scale": 1.0}

#: Rows of a LADRC's parameter array (shape (LADRC_PARAMS, n)): corrector gains, PD gains,
#: b0, the prediction's input gains ``g1 = h² b0 / 2``, ``g2 = h b0``, two flags (1.0 / 0.0), the
#: law (:data:`MODEL_NONE`, :data:`MODEL_GRAVITY`, :data:`MODEL_INVERSE_DYNAMICS`) and whether b0 is
#: scheduled (1.0: ``b0_j = [D̂(q)⁻¹]_jj`` every sample, :func:`ladrc_schedule_b0`).
L1, L2, L3, KP, KD, B0, G1, G2, FEEDFORWARD, ANTI_WINDUP, MODEL, SCHEDULED, LADRC_PARAMS = range(13)
#: Rows of a LADRC's state array (shape (LADRC_STATE, n)): ``ẑ1, ẑ2, ẑ3`` and the observer's input for
#: its next prediction (torque N·m, or acceleration rad/s² with ``model = "inverse-dynamics"``).
Z1, Z2, Z3, U_PREV, LADRC_STATE = range(5)
#: The three laws (``model`` = "none", "gravity", "inverse-dynamics"; module doc), coded in row
#: :data:`MODEL` as the declaration's model terms (:data:`~.declaration.MODEL_NONE` ...).
Model = Literal["none", "gravity", "inverse-dynamics"]
MODELS: tuple[str, ...] = MODEL_TERMS


@numba_subset
def leso_predict(par, h, state, j, r1, r2, r3):
    """Joint ``j``'s LESO prediction ``z̄ = Φ ẑ(k-1) + Γ u(k-1)`` (module doc), in place: the estimates in
    the state rows ``r1, r2, r3`` (position rad, velocity rad/s, extended state rad/s²) advance one sample
    ``h`` (s) with the input in row :data:`U_PREV` through the gains in rows :data:`G1`, :data:`G2`
    (``Γ = [h² b0 / 2, h b0, 0]``). ``par``: shape (LADRC_PARAMS or more, n); ``state``: (rows, n)."""
    hh = 0.5 * h * h
    z0 = state[r1, j]
    z1 = state[r2, j]
    z2 = state[r3, j]
    state[r1, j] = ((z0 + h * z1) + hh * z2) + par[G1, j] * state[U_PREV, j]
    state[r2, j] = (z1 + h * z2) + par[G2, j] * state[U_PREV, j]


@numba_subset
def ladrc_observe(par, h, state, started, y):
    """The LESO's sample on every joint: predict from the last input (:func:`leso_predict`, unless
    ``started`` is False), then correct with the measurement ``y`` (shape (n,), rad). ``state``
    (LADRC_STATE, n) in place."""
    for j in range(y.shape[0]):
        if started:
            leso_predict(par, h, state, j, Z1, Z2, Z3)
        innov = y[j] - state[Z1, j]
        state[Z1, j] = state[Z1, j] + par[L1, j] * innov
        state[Z2, j] = state[Z2, j] + par[L2, j] * innov
        state[Z3, j] = state[Z3, j] + par[L3, j] * innov


@numba_subset
def ladrc_schedule_b0(par, h, D, scratch):
    """``b0 = "scheduled"``: ``b0_j = [D̂(q)⁻¹]_jj`` from the nominal mass matrix ``D`` (n, n) at the measured
    ``q``, into ``par``'s rows :data:`B0`, :data:`G1`, :data:`G2` (so the next prediction uses this
    sample's gain with this sample's input). ``[D⁻¹]_jj = |L⁻¹ e_j|²`` with ``D = L Lᵀ`` (Cholesky);
    ``scratch``: shape (n + 1, n)."""
    n = D.shape[0]
    for j in range(n):  # L into scratch[:n] (lower triangle)
        for i in range(j + 1):
            acc = D[j, i]
            for m in range(i):
                acc = acc - scratch[j, m] * scratch[i, m]
            scratch[j, i] = np.sqrt(acc) if i == j else acc / scratch[i, i]
    x = scratch[n]
    for j in range(n):
        total = 0.0
        for r in range(n):  # x = L⁻¹ e_j by forward substitution (x_r = 0 for r < j)
            if r < j:
                x[r] = 0.0
                continue
            acc = 1.0 if r == j else 0.0
            for m in range(j, r):
                acc = acc - scratch[r, m] * x[m]
            x[r] = acc / scratch[r, r]
            total = total + x[r] * x[r]
        par[B0, j] = total
        par[G1, j] = 0.5 * h * h * total
        par[G2, j] = h * total


@numba_subset
def ladrc_law(par, limits, limited, h, state, q_ref, v_ref, a_ref, k, D, tau, tau_cmd):
    """The control law of every joint after :func:`ladrc_observe`, the output stage and the observer's
    input for the next prediction.

    ``k`` (n,), N·m: the model torque (``model = "gravity"``: ``Ĝ(q) + F̂_v ẑ2``; "inverse-dynamics":
    ``n̂(q, ẑ2)``); ``D`` (n, n), kg·m²: ``D̂(q)`` ("inverse-dynamics" only). Neither is read with
    ``model = "none"`` (any arrays will do). ``tau`` in: the previous applied torque, out: this
    sample's; ``tau_cmd`` out: the command before the limits (N·m).
    """
    n = q_ref.shape[0]
    for j in range(n):  # the commanded acceleration u0 - z3, kept in tau_cmd until the torque is known
        u0 = par[KP, j] * (q_ref[j] - state[Z1, j]) - par[KD, j] * state[Z2, j]
        if par[FEEDFORWARD, j] != 0.0:
            u0 = u0 + par[KD, j] * v_ref[j]
            u0 = u0 + a_ref[j]
        tau_cmd[j] = u0 - state[Z3, j]
    mode = par[MODEL, 0]
    if mode == MODEL_INVERSE_DYNAMICS:
        for j in range(n):  # U_PREV holds the commanded acceleration until the output stage
            state[U_PREV, j] = tau_cmd[j]
        for j in range(n):
            cmd = k[j]
            for i in range(n):
                cmd = cmd + D[j, i] * state[U_PREV, i]
            tau_cmd[j] = cmd
    for j in range(n):
        if mode == MODEL_INVERSE_DYNAMICS:
            cmd = tau_cmd[j]
        elif mode == MODEL_GRAVITY:
            cmd = tau_cmd[j] / par[B0, j] + k[j]
        else:
            cmd = tau_cmd[j] / par[B0, j]
        applied = limit_torque(j, cmd, tau[j], limits, h) if limited else cmd
        tau_cmd[j] = cmd
        tau[j] = applied
        fed = applied if par[ANTI_WINDUP, j] != 0.0 else cmd
        if mode == MODEL_INVERSE_DYNAMICS:  # the applied acceleration, to first order in the limit's cut
            state[U_PREV, j] = state[U_PREV, j] + (fed - cmd) / D[j, j]
        elif mode == MODEL_GRAVITY:
            state[U_PREV, j] = fed - k[j]
        else:
            state[U_PREV, j] = fed


@numba_subset
def ladrc_sample(par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd):
    """One LADRC sample with ``model = "none"`` on every joint: :func:`ladrc_observe`, then
    :func:`ladrc_law`. The registered sample function (:mod:`.registry`).

    Parameters
    ----------
    par : ndarray, shape (LADRC_PARAMS, n)
        Rows :data:`L1` .. :data:`MODEL`.
    limits : ndarray, shape (2, n)
        :func:`~.limits.limit_torque`'s array; used when ``limited``.
    h : float, s
    state : ndarray, shape (LADRC_STATE, n)
        Updated in place (rows :data:`Z1` .. :data:`U_PREV`).
    started : bool
        False at the first sample after a reset (no prediction).
    y, q_ref, v_ref, a_ref : ndarray, shape (n,)
        Measured angle (rad), reference angle, velocity and acceleration.
    tau : ndarray, shape (n,), N·m
        In: the torque applied at the previous sample; out: this sample's.
    tau_cmd : ndarray, shape (n,), N·m
        Out: the law's command before the limits.
    """
    ladrc_observe(par, h, state, started, y)
    ladrc_law(par, limits, limited, h, state, q_ref, v_ref, a_ref, y, limits, tau, tau_cmd)


@numba_subset
def ladrc_total_disturbance(par, acceleration, tau, state, out):
    """The true total disturbance (rad/s²) the observer's ``ẑ3`` estimates, into ``out``: ``q̈ − b0 τ``
    with ``model = "none"``, ``q̈ − b0 (τ − k)`` with "gravity", ``q̈ − (u0 − ẑ3)`` with
    "inverse-dynamics" (the observer's input, :data:`U_PREV`, after the sample).
    ``acceleration``: of the measured coordinate (rad/s²); ``tau``: applied (N·m); shape (n,)."""
    for j in range(out.shape[0]):
        if par[MODEL, 0] == MODEL_NONE:
            out[j] = acceleration[j] - par[B0, j] * tau[j]
        else:
            out[j] = acceleration[j] - par[B0, j] * state[U_PREV, j]


def bandwidth_pd_gains(wc: np.ndarray, xi: np.ndarray, sample_time: float, design: PdGains = "paper"
             ) -> tuple[np.ndarray, np.ndarray]:
    """The PD gains ``(K_p, K_d)`` of the LADRC law.

    Parameters
    ----------
    wc : ndarray, shape (n,), rad/s
    xi : ndarray, shape (n,)
    sample_time : float, s
    design : {"paper", "exact"}
        ``"paper"``: ``K_p = ω_c²``, ``K_d = 2ξω_c``. ``"exact"``: the gains for which
        ``z² - (2 - K_p h²/2 - K_d h) z + (1 - K_d h + K_p h²/2)``, the characteristic
        polynomial of the ZOH double integrator under ``u = -(K_p x1 + K_d x2)``, equals
        ``(z - exp(s1 h))(z - exp(s2 h))`` with ``s1, s2`` the roots of ``s² + 2ξω_c s + ω_c²``.

    Returns
    -------
    kp : ndarray, shape (n,), 1/s²
    kd : ndarray, shape (n,), 1/s
    """
    wc = np.asarray(wc, dtype=float)
    xi = np.asarray(xi, dtype=float)
    if design == "paper":
        return wc**2, 2.0 * xi * wc
    if design != "exact":
        raise InputError(f"pd_gains: expected 'paper' or 'exact', got {design!r}")
    h = float(sample_time)
    s1 = -xi * wc + wc * np.sqrt((xi**2 - 1.0).astype(complex))
    s2 = -xi * wc - wc * np.sqrt((xi**2 - 1.0).astype(complex))
    z1, z2 = np.exp(s1 * h), np.exp(s2 * h)
    trace = np.real(z1 + z2)
    det = np.real(z1 * z2)
    return (1.0 - trace + det) / h**2, (3.0 - trace - det) / (2.0 * h)



def leso_gains(wo: np.ndarray, sample_time: float) -> np.ndarray:
    """Current-form discrete LESO gains.

    Parameters
    ----------
    wo : ndarray, shape (n,), rad/s
        Observer bandwidths ``ω_o``.
    sample_time : float, s

    Returns
    -------
    L : ndarray, shape (3, n)
        Corrector gains; the error-dynamics poles are ``exp(-ω_o h)`` (triple).
    """
    h = float(sample_time)
    beta = leso_pole(wo, h)
    return np.array([1.0 - beta**3,
                     1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h,
                     (1.0 - beta) ** 3 / h**2])


def leso_pole(wo: np.ndarray, sample_time: float) -> np.ndarray:
    """The discrete observer pole ``β = exp(−ω_o h)`` of bandwidths ``wo`` (rad/s, shape (n,)) sampled at
    ``sample_time`` (s), shape (n,): where :func:`leso_gains` puts the error dynamics' poles."""
    return np.exp(-np.asarray(wo, dtype=float) * float(sample_time))


def leso_matrices(b0: float, sample_time: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH discretization ``(Φ, Γ)`` of ``[z1, z2, z3]' = [z2, z3 + b0 u, 0]``.

    Returns
    -------
    Phi : ndarray, shape (3, 3)
    Gamma : ndarray, shape (3,)
    """
    h = float(sample_time)
    Phi = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    Gamma = np.array([0.5 * b0 * h * h, b0 * h, 0.0])
    return Phi, Gamma


class LADRC:
    """Per-joint LADRC with a discrete current-form LESO.

    Parameters
    ----------
    sample_time : float, s
        Controller period ``h``.
    wc : array_like, shape (n,), rad/s
        Closed-loop bandwidths ``ω_c`` (the length fixes the number of joints ``n``).
    b0 : array_like, shape (n,), 1/(kg·m²)
        Nominal input gains (``q̈ ≈ b0 tau``); a scalar applies to every joint.
    wo : array_like, shape (n,), rad/s, optional
        Observer bandwidths ``ω_o``. Give either ``wo`` or ``wo_ratio``.
    wo_ratio : float or array_like, optional
        ``ω_o = wo_ratio · ω_c``; default :data:`DEFAULT_WO_RATIO` (5) when ``wo`` is not given.
    xi : float or array_like, shape (n,)
        Closed-loop damping ratio ``ξ`` (default 1, critically damped).
    feedforward : bool
        ``False``: the paper's law; ``True``: the reference feed-forward (tracking) law.
    torque_limit : array_like, shape (n,), N·m, optional
        Output saturation ``|tau| <= torque_limit`` (see :mod:`.limits`).
    torque_rate_limit : array_like, shape (n,), N·m/s, optional
        Output rate limit.
    anti_windup : bool
        ``True`` (default): the observer is fed the torque actually applied (after
        the limits). ``False``: it is fed the unlimited command, which winds up its
        disturbance estimate under saturation (for comparison only).
    pd_gains : {"paper", "exact"}
        How ``K_p, K_d`` follow from ``ω_c, ξ`` (see :func:`bandwidth_pd_gains`).
    model : {"none", "gravity", "inverse-dynamics"}
        What the controller knows of the arm (``docs/controllers.md``, "Three laws"): nothing (the
        paper's law, default); gravity and viscous friction, added to the command; the whole
        rigid-body model, as computed torque around the observer (``b0`` is then 1: the observer's
        input is the commanded acceleration).
    nominal : Robot, optional
        The controller's model of the arm (required unless ``model = "none"``).

    Notes
    -----
    State (read-only properties): ``z`` (shape (3, n): ``ẑ1`` rad, ``ẑ2`` rad/s,
    ``ẑ3`` rad/s²), ``u_prev`` (shape (n,), N·m, the torque fed to the observer's
    next prediction). ``reset`` must be called before the first ``update``.
    """

    def __init__(self, sample_time: float, wc, b0, wo=None, wo_ratio=None, xi=1.0,
                 feedforward: bool = False, torque_limit=None, torque_rate_limit=None,
                 anti_windup: bool = True, pd_gains: PdGains = "paper", model: Model = "none",
                 nominal=None, scheduled_b0: bool = False) -> None:
        if not (np.isfinite(sample_time) and sample_time > 0):
            raise InputError(f"sample_time: must be > 0, got {sample_time!r}")
        self.sample_time = float(sample_time)
        self.wc = joint_vector(wc, None, "wc", positive=True)
        n = self.wc.size
        if wo is not None and wo_ratio is not None:
            raise InputError("wo, wo_ratio: give one of them, not both")
        if wo is None:
            ratio = joint_vector(DEFAULT_WO_RATIO if wo_ratio is None else wo_ratio, n, "wo_ratio", positive=True)
            wo = ratio * self.wc
        self.wo = joint_vector(wo, n, "wo", positive=True)
        if model not in MODELS:
            raise InputError(f"model: expected one of {', '.join(MODELS)}, got {model!r}")
        if (model != "none" or scheduled_b0) and (nominal is None or getattr(nominal, "n", None) != n):
            what = f"model: {model!r}" if model != "none" else "b0: 'scheduled'"
            raise InputError(f"{what} needs the nominal model of the arm (a Robot with {n} joints)")
        if scheduled_b0 and model == "inverse-dynamics":
            raise InputError("b0: 'scheduled' is for model = 'none' or 'gravity' (inverse dynamics has unit gain)")
        #: The law: "none" (the paper's), "gravity" or "inverse-dynamics" (module doc).
        self.model: Model = model
        #: The controller's nominal model (a :class:`~ladrc.robot.Robot`), or None with ``model = "none"``.
        self.nominal = nominal if (model != "none" or scheduled_b0) else None
        # inverse dynamics: the observer's input is the commanded acceleration, with unit gain
        self.b0 = joint_vector(1.0 if model == "inverse-dynamics" else b0, n, "b0", positive=True)
        self.xi = joint_vector(xi, n, "xi", positive=True)
        self.feedforward = bool(feedforward)
        self.pd_gains = pd_gains
        self.kp, self.kd = bandwidth_pd_gains(self.wc, self.xi, self.sample_time, pd_gains)
        self.L = leso_gains(self.wo, self.sample_time)
        h = self.sample_time
        self.limits = make_limits(n, torque_limit, torque_rate_limit)
        self.anti_windup = bool(anti_windup)
        par = np.zeros((LADRC_PARAMS, n))
        par[L1:L3 + 1] = self.L
        par[KP], par[KD], par[B0] = self.kp, self.kd, self.b0
        par[G1] = 0.5 * h * h * self.b0
        par[G2] = h * self.b0
        par[FEEDFORWARD] = float(self.feedforward)
        par[ANTI_WINDUP] = float(self.anti_windup)
        par[MODEL] = float(MODELS.index(model))
        par[SCHEDULED] = float(bool(scheduled_b0))
        par.setflags(write=False)
        self._par = par.copy()  # the working copy the scheduled gain is written into
        #: Parameter array of :func:`ladrc_sample`, shape (LADRC_PARAMS, n) (read-only).
        self.params = par
        #: Limits array of :func:`~.limits.limit_torque`, shape (2, n).
        self.limits_array = limits_array(self.limits, n)
        self._state = np.zeros((LADRC_STATE, n))
        self._tau = np.zeros(n)
        self._tau_cmd = np.zeros(n)
        self._tau_model = np.zeros(n)
        self._started = False

    @classmethod
    def from_spec(cls, spec, n: int, sample_time: float, *, b0: np.ndarray, torque_limit=None,
                  torque_rate_limit=None, where: str = "controllers.LADRC", nominal=None) -> "LADRC":
        """The controller of a scenario's ``[controllers.NAME] type = "ladrc"`` table (its fields:
        ``wc, wo | wo_ratio, xi, feedforward, anti_windup, pd_gains``), ``b0`` resolved by the caller;
        errors name ``where.field``."""
        return cls(sample_time, b0=b0, torque_limit=torque_limit, torque_rate_limit=torque_rate_limit,
                   model=spec.model, nominal=nominal, scheduled_b0=spec.b0 == "scheduled",
                   **plain_ladrc_arguments(spec, n, where))

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.wc.size

    @property
    def z(self) -> np.ndarray:
        """Observer state after the last update, shape (3, n) (a copy)."""
        return self._state[Z1:Z3 + 1].copy()

    @property
    def u_prev(self) -> np.ndarray:
        """Torque the observer's next prediction uses, shape (n,), N·m (a copy)."""
        return self._state[U_PREV].copy()

    @property
    def tau_cmd(self) -> np.ndarray:
        """Torque the control law asked for at the last update, before limits, shape (n,), N·m."""
        return self._tau_cmd.copy()

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start the observer at the measured state: ``ẑ = [q0, v0, 0]`` (no peaking).

        Parameters
        ----------
        q0 : ndarray, shape (n,), rad
        v0 : ndarray, shape (n,), rad/s, optional (default zero)
        """
        n = self.n
        self._state[Z1] = joint_vector(q0, n, "q0")
        self._state[Z2] = 0.0 if v0 is None else joint_vector(v0, n, "v0")
        self._state[Z3] = 0.0
        self._state[U_PREV] = 0.0
        self._par[:] = self.params  # scheduled gains start from b0 again
        self._tau_model[:] = 0.0
        self._tau[:] = 0.0
        self._tau_cmd[:] = 0.0
        self._started = False

    def update(self, t: float, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray | None = None,
               a_ref: np.ndarray | None = None) -> np.ndarray:
        """One controller sample.

        Parameters
        ----------
        t : float, s
            Sample time (unused by the law; part of the controller contract).
        q : ndarray, shape (n,), rad
            Measured joint angles.
        q_ref, v_ref, a_ref : ndarray, shape (n,)
            Reference angle (rad), velocity (rad/s) and acceleration (rad/s²);
            ``v_ref`` and ``a_ref`` are used by the tracking law only (default zero).

        Returns
        -------
        tau : ndarray, shape (n,), N·m
            The applied torque (after the limits, if any).

        Raises
        ------
        ValueError
            ``q`` is not a finite vector of exactly ``n`` values (the state is left untouched).
        """
        n = self.n
        y, q_ref, v_ref, a_ref = sample_inputs(q, q_ref, v_ref, a_ref, n)
        if self.model == "none" and not self.scheduled_b0:
            ladrc_sample(self.params, self.limits_array, self.limits is not None, self.sample_time, self._state,
                         self._started, y, q_ref, v_ref, a_ref, self._tau, self._tau_cmd)
        else:
            par = self._par
            ladrc_observe(par, self.sample_time, self._state, self._started, y)
            if self.scheduled_b0:
                from ..robot.dynamics import mass_matrix

                ladrc_schedule_b0(par, self.sample_time, mass_matrix(self.nominal, y), np.empty((self.n + 1, self.n)))
            if self.model == "none":
                k, D = self._tau_model, self._tau_model[None, :]  # not read by the law
            else:
                k, D = self.model_terms(y, self._state[Z2])
                self._tau_model[:] = k
            ladrc_law(par, self.limits_array, self.limits is not None, self.sample_time, self._state,
                      q_ref, v_ref, a_ref, k, D, self._tau, self._tau_cmd)
        self._started = True
        return self._tau.copy()

    def model_terms(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nominal model at the measured ``q`` (rad) and the observer's velocity ``v`` (rad/s), shape (n,):
        ``(k, D)`` with ``k = Ĝ(q) + F̂_v v`` ("gravity") or ``n̂ = Ĉ(q, v) v + Ĝ(q) + F̂_v v``
        ("inverse-dynamics"), N·m, and ``D = D̂(q)`` (n, n), kg·m² (zeros with "gravity")."""
        from ..robot.dynamics import gravity_torque, mass_matrix, nonlinear_effects

        m = self.nominal
        if self.model == "gravity":
            return gravity_torque(m, q) + m.viscous_friction * v, np.zeros((self.n, self.n))
        return nonlinear_effects(m, q, v) + m.viscous_friction * v, mass_matrix(m, q)

    @property
    def scheduled_b0(self) -> bool:
        """``b0 = "scheduled"``: ``b0_j = [D̂(q)⁻¹]_jj`` at the measured ``q`` every sample (``b0`` is then the
        initial gain; the current one is ``params[B0]`` of a working copy, see :attr:`b0_now`). Read from
        :attr:`params`' row :data:`SCHEDULED`, as the kernels read it (declared as the model stages' flag)."""
        return bool(self.params[SCHEDULED, 0] != 0.0)

    @property
    def working_params(self) -> np.ndarray:
        """The parameter array the next sample reads, shape (LADRC_PARAMS, n): :attr:`params`, or with a
        scheduled ``b0`` the working copy the gain is written into (not a copy)."""
        return self._par

    @property
    def b0_now(self) -> np.ndarray:
        """The ``b0`` the last update used, shape (n,), 1/(kg·m²) (``b0`` unless scheduled)."""
        return self._par[B0].copy()

    @property
    def tau_model(self) -> np.ndarray:
        """The model torque ``k`` (or ``n̂``) of the last update, shape (n,), N·m (zeros with ``model = "none"``)."""
        return self._tau_model.copy()


# ----------------------------------------------------------------------------------------------
# The declaration: the scenario table, and what every tool reads (ladrc.controllers.declaration)
# ----------------------------------------------------------------------------------------------

def _b0_value(x: object) -> str | float | list[float]:
    """``b0``: ``"model"``, ``"scheduled"`` (recomputed every sample) or a per-joint vector."""
    return "scheduled" if x == "scheduled" else _keyword_or_vec("model", False)(x)


#: A table's ``b0``: ``"model"``, ``"scheduled"`` or numbers (1/(kg·m²)).
B0Value = Annotated[object, PlainValidator(_b0_value), PlainSerializer(lambda v: v)]


class LadrcSpec(_Strict):
    """``[controllers.NAME]`` with ``type = "ladrc"`` (defaults: :data:`DEFAULTS`)."""

    type: Literal["ladrc"]
    wc: Vec
    wo: Vec | None = None
    wo_ratio: Vec | None = None  # DEFAULTS["wo_ratio"] when wo is not given either
    xi: Vec = DEFAULTS["xi"]
    b0: B0Value = DEFAULTS["b0"]
    feedforward: bool = DEFAULTS["feedforward"]
    anti_windup: bool = DEFAULTS["anti_windup"]
    pd_gains: PdGains = DEFAULTS["pd_gains"]
    model: Model = DEFAULTS["model"]  # what the controller knows (docs/controllers.md)
    # links' mass and inertia in that model
    model_mass_scale: float = Field(DEFAULTS["model_mass_scale"], gt=0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _one_wo(self) -> "LadrcSpec":
        if self.wo is not None and self.wo_ratio is not None:
            raise ValueError("give either wo or wo_ratio, not both")
        return self

    def check(self, where: str) -> None:
        """``wc``, ``wo`` (or ``wo_ratio · wc``) and ``xi`` small enough that ``kp = wc²``,
        ``kd = 2 ξ wc`` and ``wo²`` are finite numbers; errors name ``where.key``.

        Raises
        ------
        ValueError
        """
        wc = _values(self.wc)
        xi = _values(self.xi)
        wo = (_values(self.wo) if self.wo is not None
              else [r * w for r in _values(self.wo_ratio or DEFAULT_WO_RATIO) for w in wc])
        for key, vals in (("wc", wc), ("wo" if self.wo is not None else "wo_ratio", wo)):
            for x in vals:
                if not (math.isfinite(x * x) and all(math.isfinite(2.0 * k * x) for k in xi)):
                    what = "wo = wo_ratio·wc = " if key == "wo_ratio" else ""
                    raise ValueError(f"{where}.{key}: {what}{x:g} rad/s is too large: the gains (wc², 2·xi·wc, "
                                     f"wo²) overflow")


# LADRC without a model of the arm: the table and tuning hooks of its variants (the cascade,
# controllers/ladrc_cascade.py, and the reduced-order observer, controllers/ladrc_reduced.py)

#: Every optional key of a :class:`PlainLadrcSpec` table: :data:`DEFAULTS` but the model's.
PLAIN_DEFAULTS = {k: v for k, v in DEFAULTS.items() if k not in ("model", "model_mass_scale")}

#: A model-free table's ``b0``: ``"model"`` (``[D(q0)⁻¹]_jj``) or numbers (1/(kg·m²)).
PlainB0 = Annotated[object, PlainValidator(_keyword_or_vec("model", False)), PlainSerializer(lambda v: v)]


class PlainLadrcSpec(_Strict):
    """The keys of a decentralized LADRC table without a model of the arm (``model = "none"``, constant
    ``b0``), as :class:`LadrcSpec`'s (defaults: :data:`PLAIN_DEFAULTS`): the table of a LADRC variant
    (``controllers/ladrc_cascade.py``, ``controllers/ladrc_reduced.py``), which adds ``type`` and its own keys."""

    wc: Vec
    wo: Vec | None = None
    wo_ratio: Vec | None = None  # PLAIN_DEFAULTS["wo_ratio"] when wo is not given either
    xi: Vec = PLAIN_DEFAULTS["xi"]
    b0: PlainB0 = PLAIN_DEFAULTS["b0"]
    feedforward: bool = PLAIN_DEFAULTS["feedforward"]
    anti_windup: bool = PLAIN_DEFAULTS["anti_windup"]
    pd_gains: PdGains = PLAIN_DEFAULTS["pd_gains"]

    @model_validator(mode="after")
    def _one_wo(self) -> "PlainLadrcSpec":
        if self.wo is not None and self.wo_ratio is not None:
            raise ValueError("give either wo or wo_ratio, not both")
        return self

    def check(self, where: str) -> None:
        """:meth:`LadrcSpec.check` (the gains stay finite)."""
        LadrcSpec.check(self, where)


def plain_ladrc_arguments(spec: PlainLadrcSpec | LadrcSpec, n: int, where: str) -> dict:
    """The :class:`LADRC` keyword arguments of the keys every LADRC table has (``wc, wo | wo_ratio, xi,
    feedforward, anti_windup, pd_gains``; :class:`PlainLadrcSpec`'s) for ``n`` joints; errors name
    ``where.key``."""
    vec = lambda key, value: _named_vector(value, n, f"{where}.{key}", positive=True)  # noqa: E731
    return {"wc": vec("wc", spec.wc), "wo": None if spec.wo is None else vec("wo", spec.wo),
            "wo_ratio": None if spec.wo_ratio is None else vec("wo_ratio", spec.wo_ratio), "xi": vec("xi", spec.xi),
            "feedforward": spec.feedforward, "anti_windup": spec.anti_windup, "pd_gains": spec.pd_gains}


def plain_tune_start(ctrl: LADRC) -> dict[str, np.ndarray]:
    """``wc``, ``wo_ratio = ω_o/ω_c`` and ``b0_scale = 1`` of a built controller, shape (n,) each."""
    return {"wc": np.array(ctrl.wc), "wo_ratio": np.array(ctrl.wo) / np.array(ctrl.wc), "b0_scale": np.ones(ctrl.n)}


def plain_tune_apply(spec: PlainLadrcSpec, params: dict) -> tuple[dict, np.ndarray | None]:
    """Tuned values back into the table (every key of ``params`` but ``b0_scale``, with ``wo`` cleared) and the
    factor on the resolved ``b0``."""
    update = {k: [float(x) for x in v] for k, v in params.items() if k != "b0_scale"}
    factor = np.asarray(params["b0_scale"], dtype=float) if "b0_scale" in params else None
    return {**update, "wo": None}, factor


def plain_tune_seed(spec: PlainLadrcSpec, d: np.ndarray, b0_ratio: np.ndarray | None, w: float) -> dict:
    """``wc = ω`` (``w``, rad/s), ``wo_ratio`` the default, ``b0`` back to the model's ``[D(q0)⁻¹]_jj``."""
    n = d.size
    return {"wc": np.full(n, w), "wo_ratio": np.full(n, DEFAULT_WO_RATIO),
            "b0_scale": np.asarray(b0_ratio, dtype=float)}


def _wo_ratio_of(table: dict, n: int) -> list[float]:
    """A table's ``ω_o/ω_c`` per joint (``wo / wc`` when it gives ``wo``, else its ``wo_ratio`` or the default)."""
    if "wo" in table:
        return [w / c for w, c in zip(table["wo"], table["wc"])]
    return list(table.get("wo_ratio", [DEFAULT_WO_RATIO] * n))


def _sweep_nominal_wo_ratio(table: dict, n: int) -> list[float] | None:
    return None if "wo_ratio" in table else _wo_ratio_of(table, n)


def _sweep_nominal_wo(table: dict, n: int) -> list[float] | None:
    return None if "wo" in table else [r * c for r, c in zip(_wo_ratio_of(table, n), table["wc"])]


def _sweep_prepare_wo_ratio(table: dict, nominal: dict, n: int) -> None:
    """Varying ``wo_ratio`` of a table that gives ``wo``: the ``wo_ratio`` it implies instead."""
    if "wo_ratio" not in table:
        table["wo_ratio"] = ([w / c for w, c in zip(table.pop("wo"), nominal["wc"])] if "wo" in table
                             else [DEFAULT_WO_RATIO] * n)


def _sweep_prepare_wo(table: dict, nominal: dict, n: int) -> None:
    """Varying ``wo`` of a table that gives ``wo_ratio`` (or neither): the ``wo`` it implies instead."""
    if "wo" not in table:
        ratio = table.pop("wo_ratio", [DEFAULT_WO_RATIO] * n)
        table["wo"] = [r * c for r, c in zip(ratio, nominal["wc"])]


def _tune_parameters(spec: LadrcSpec) -> tuple[str, ...]:
    """``wc``, ``wo_ratio`` and ``b0_scale`` (inverse dynamics has no b0: its observer's input is the
    commanded acceleration, with unit gain)."""
    return ("wc", "wo_ratio") if spec.model == "inverse-dynamics" else ("wc", "wo_ratio", "b0_scale")


def _tune_start(ctrl: LADRC) -> dict[str, np.ndarray]:
    out = {"wc": np.array(ctrl.wc), "wo_ratio": np.array(ctrl.wo) / np.array(ctrl.wc)}
    if ctrl.model != "inverse-dynamics":
        out["b0_scale"] = np.ones(ctrl.n)
    return out


def _tune_apply(spec: LadrcSpec, params: dict) -> tuple[dict, np.ndarray | None]:
    vec = lambda k: [float(x) for x in params[k]]  # noqa: E731
    factor = np.asarray(vec("b0_scale")) if "b0_scale" in params else None
    return {"wc": vec("wc"), "wo_ratio": vec("wo_ratio"), "wo": None}, factor


def _tune_seed(spec: LadrcSpec, d: np.ndarray, b0_ratio: np.ndarray | None, w: float) -> dict[str, np.ndarray]:
    """``wc = ω`` (``w``, rad/s), ``wo_ratio`` the default, ``b0`` the model's ``[D(q0)⁻¹]_jj``."""
    n = d.size
    out = {"wc": np.full(n, w), "wo_ratio": np.full(n, DEFAULT_WO_RATIO)}
    if spec.model != "inverse-dynamics":
        out["b0_scale"] = np.asarray(b0_ratio, dtype=float)  # b0 back to the model's [D(q0)^-1]_jj
    return out


def _tune_fallback(name: str, j: int, params: dict) -> float:
    return 1.0  # (LADRC's tuned parameters are > 0: never used)


def _model_terms(spec: LadrcSpec) -> str:
    return spec.model


def _needs_nominal(spec: LadrcSpec) -> bool:
    return spec.model != "none" or spec.b0 == "scheduled"


def _resolve(table: dict, ctrl: LADRC) -> None:
    table.pop("wo_ratio", None)  # resolved once, by the controller: the run used these wo
    table["wo"] = ctrl.wo.tolist()


def _leso_loop(ctrl: LADRC) -> tuple:
    return ctrl.wc, ctrl.wo, ctrl.xi, ctrl.b0, ctrl.pd_gains


#: The LADRC type (:mod:`.registry` lists it).
LADRC_TYPE = ControllerType(
    name="ladrc", label="LADRC", cls=LADRC, spec=LadrcSpec,
    param_rows=("L1", "L2", "L3", "KP", "KD", "B0", "G1", "G2", "FEEDFORWARD", "ANTI_WINDUP", "MODEL", "SCHEDULED"),
    state_rows=("Z1", "Z2", "Z3", "U_PREV"),
    sample=ladrc_sample, logs=("z", "f", "b0", "tau_model"), total_disturbance=ladrc_total_disturbance,
    z_rows=("Z1", "Z2", "Z3"),
    model_stages=ModelStages(observe=ladrc_observe, law=ladrc_law, schedule=ladrc_schedule_b0, velocity="Z2",
                             mode="MODEL", scheduled="SCHEDULED"),
    model_terms=_model_terms, needs_nominal=_needs_nominal, has_b0=True, resolve=_resolve,
    defaults=DEFAULTS, example={"wc": 10.0},
    tunables=(Tunable("wc", "rad/s", low=0.1, sampled=True),
              Tunable("wo_ratio", "", low=2.0, high=20.0, sampled=True),
              Tunable("b0_scale", "", span=16.0, around_seed=True)),
    tuning=TuneHooks(parameters=_tune_parameters, start=_tune_start, apply=_tune_apply, seed=_tune_seed,
                     fallback=_tune_fallback),
    sweep_keys={"wc": SweepKey("positive"),
                "wo_ratio": SweepKey("positive", _sweep_nominal_wo_ratio, _sweep_prepare_wo_ratio),
                "wo": SweepKey("positive", _sweep_nominal_wo, _sweep_prepare_wo),
                "xi": SweepKey("positive"),
                "b0_scale": SweepKey("positive", lambda table, n: [1.0] * n, resolved="b0")},
    leso_loop=_leso_loop,
)
