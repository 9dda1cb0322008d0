"""LADRC with a cascade of two LESOs (Łakomy and Madonski's cascade ESO): ``type = "ladrc-cascade"``.

For noisy encoders. Per joint, with ``q̈ = f + b0 τ`` as in :mod:`.ladrc`:

* the **first LESO** (bandwidth ``ω_o1 = ω_o / cascade_ratio``, low) observes the measurement ``y``
  with the input ``b0 τ``: ``ŵ = [ŵ1, ŵ2, ŵ3]``. Its position estimate ``ŵ1`` is ``y`` low-passed
  (the noise the second LESO sees), its ``ŵ3`` the slow part of the total disturbance;
* the **second LESO** (bandwidth ``ω_o``, the one the law reads) observes ``ŵ1`` with the input
  ``b0 τ + ŵ3``: its own extended state estimates what the first leaves, ``f − ŵ3``.

Both are the zero-order-hold current observers of :mod:`.ladrc` (gains :func:`~.ladrc.leso_gains`,
poles ``exp(−ω h)``). The state row :data:`Z3` holds the *total* estimate ``ẑ3 = ŵ3 + (the second's
extended state)``, so ``Z1, Z2, Z3`` are the position, velocity and total-disturbance estimates the law
cancels, exactly as LADRC's. One sample, with ``u`` the input of the last sample (:data:`U_PREV`),
``G = [h² b0 / 2, h b0, 0]`` and ``Φ`` the double integrator with extended state:

    first:   w̄ = Φ ŵ(k−1) + G u;          ŵ(k) = w̄ + L_f (y(k) − w̄1)
    second:  z̄ = Φ ẑ(k−1) + G u;          ẑ(k) = z̄ + L (ŵ1(k) − z̄1) + [0, 0, ŵ3(k) − ŵ3(k−1)]

(the second's prediction uses ``ẑ3(k−1)``, which is ``ŵ3(k−1)`` plus its own estimate: the known part
of the acceleration over the interval is held, as the input is). The law is LADRC's ``model = "none"``
law (:func:`~.ladrc.ladrc_law`) on ``ẑ``: ``τ = (K_p (q_ref − ẑ1) − K_d ẑ2 − ẑ3) / b0`` (with
``feedforward``: ``+ K_d v_ref + a_ref``), the same output stage and anti-windup.

Why it is quieter: a single LESO passes the measurement to the torque at once through its gains
``L ≈ [3ω_o h, 3ω_o² h, ω_o³ h]``; here ``y`` reaches ``ẑ1, ẑ2`` and the second's extended state only
through ``ŵ1``, i.e. times ``L_f1 ≈ 3ω_o1 h``, and ``ŵ3`` with ``ω_o1³ h``: the torque's direct
feed-through from ``y`` falls to about ``3ω_o1 h`` of LADRC's while the disturbance is still estimated
at ``ω_o`` (``docs/controllers.md`` measures the noise).

Arrays: the parameter and state arrays are LADRC's (rows :data:`~.ladrc.L1` .. :data:`~.ladrc.SCHEDULED`,
:data:`Z1` .. :data:`U_PREV`, the second LESO in LADRC's rows) followed by the first LESO's rows
(:data:`F1` .. :data:`F3`, :data:`W1` .. :data:`W3`).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from .._fields import Vec, _values
from .._subset import numba_subset
from ..errors import InputError
from ._arrays import joint_vector, named_vector, sample_inputs
from .declaration import ControllerType, SweepKey, Tunable, TuneHooks
from .ladrc import (ANTI_WINDUP, B0, FEEDFORWARD, G1, G2, KD, KP, L1, L2, L3, LADRC, LADRC_PARAMS,  # noqa: F401
                    LADRC_STATE, LADRC_TYPE, MODEL, PLAIN_DEFAULTS, SCHEDULED, U_PREV, Z1, Z2, Z3, PdGains,
                    PlainLadrcSpec, ladrc_law, ladrc_total_disturbance, leso_gains, leso_predict, plain_ladrc_arguments,
                    plain_tune_apply, plain_tune_seed, plain_tune_start)  # (LADRC's rows: the declaration names them)

#: Rows of the parameter array (shape (CASCADE_PARAMS, n)): LADRC's, then the first LESO's gains.
F1, F2, F3, CASCADE_PARAMS = LADRC_PARAMS, LADRC_PARAMS + 1, LADRC_PARAMS + 2, LADRC_PARAMS + 3
#: Rows of the state array (shape (CASCADE_STATE, n)): LADRC's (``Z3`` the total estimate), then the
#: first LESO's ``ŵ1`` (rad), ``ŵ2`` (rad/s), ``ŵ3`` (rad/s²).
W1, W2, W3, CASCADE_STATE = LADRC_STATE, LADRC_STATE + 1, LADRC_STATE + 2, LADRC_STATE + 3

#: Every optional key of a ``type = "ladrc-cascade"`` table (``wo_ratio`` when ``wo`` is not given).
DEFAULTS = {**PLAIN_DEFAULTS, "cascade_ratio": 10.0}


@numba_subset
def cascade_observe(par, h, state, started, y):
    """Both LESOs' sample on every joint (module doc): predict from the last input
    (:func:`~.ladrc.leso_predict`, unless ``started`` is False), correct the first with ``y`` (shape (n,),
    rad), the second with the first's ``ŵ1``. ``state`` (CASCADE_STATE, n) in place."""
    for j in range(y.shape[0]):
        if started:  # both from the same input (LADRC's rows G1, G2, U_PREV)
            leso_predict(par, h, state, j, W1, W2, W3)
            leso_predict(par, h, state, j, Z1, Z2, Z3)
        innov = y[j] - state[W1, j]
        state[W1, j] = state[W1, j] + par[F1, j] * innov
        state[W2, j] = state[W2, j] + par[F2, j] * innov
        step = par[F3, j] * innov  # ŵ3(k) − ŵ3(k−1): the first's part of the total estimate
        state[W3, j] = state[W3, j] + step
        innov2 = state[W1, j] - state[Z1, j]
        state[Z1, j] = state[Z1, j] + par[L1, j] * innov2
        state[Z2, j] = state[Z2, j] + par[L2, j] * innov2
        state[Z3, j] = (state[Z3, j] + par[L3, j] * innov2) + step


@numba_subset
def cascade_sample(par, limits, limited, h, state, started, y, q_ref, v_ref, a_ref, tau, tau_cmd):
    """One sample of the cascade LADRC on every joint: :func:`cascade_observe`, then LADRC's law
    (:func:`~.ladrc.ladrc_law`, ``model = "none"``). The registered sample function.

    Arguments as :func:`~.ladrc.ladrc_sample`'s, but ``par``, shape (CASCADE_PARAMS, n): rows
    :data:`~.ladrc.L1` .. :data:`~.ladrc.SCHEDULED` (LADRC's, the second LESO's gains), :data:`F1` ..
    :data:`F3` (the first's); ``state``, shape (CASCADE_STATE, n), updated in place: rows :data:`Z1` ..
    :data:`U_PREV`, :data:`W1` .. :data:`W3`.
    """
    cascade_observe(par, h, state, started, y)
    ladrc_law(par, limits, limited, h, state, q_ref, v_ref, a_ref, y, limits, tau, tau_cmd)


class LadrcCascade(LADRC):
    """Per-joint LADRC (``model = "none"``, constant ``b0``) with a cascade of two LESOs (module doc).

    Parameters
    ----------
    sample_time, wc, b0, wo, wo_ratio, xi, feedforward, torque_limit, torque_rate_limit, anti_windup, pd_gains
        As :class:`~.ladrc.LADRC`'s; ``wo`` (rad/s, shape (n,)) is the second LESO's bandwidth ``ω_o``.
    cascade_ratio : float or array_like, shape (n,)
        The second LESO's bandwidth over the first's, ``ω_o1 = ω_o / cascade_ratio``, at least 1
        (default :data:`DEFAULTS`; Łakomy and Madonski's ``α``).

    Notes
    -----
    ``z`` (shape (3, n)): the second LESO's ``ẑ1`` (rad), ``ẑ2`` (rad/s) and the total ``ẑ3`` (rad/s²);
    ``w`` (shape (3, n)): the first LESO's state.
    """

    def __init__(self, sample_time: float, wc, b0, wo=None, wo_ratio=None, cascade_ratio=DEFAULTS["cascade_ratio"],
                 xi=1.0, feedforward: bool = False, torque_limit=None, torque_rate_limit=None,
                 anti_windup: bool = True, pd_gains: PdGains = "paper") -> None:
        super().__init__(sample_time, wc, b0, wo=wo, wo_ratio=wo_ratio, xi=xi, feedforward=feedforward,
                         torque_limit=torque_limit, torque_rate_limit=torque_rate_limit, anti_windup=anti_windup,
                         pd_gains=pd_gains)
        n = self.n
        ratio = joint_vector(cascade_ratio, n, "cascade_ratio", positive=True)
        if np.any(ratio < 1.0):
            raise InputError(f"cascade_ratio: values must be >= 1 (the first LESO is the slower), got {ratio.tolist()}")
        #: ``ω_o / ω_o1``, shape (n,).
        self.cascade_ratio = ratio
        #: The first LESO's bandwidth ``ω_o1``, shape (n,), rad/s.
        self.wo1 = joint_vector(self.wo / ratio, n, "wo1", positive=True)
        #: The first LESO's corrector gains, shape (3, n).
        self.L_filter = leso_gains(self.wo1, self.sample_time)
        par = np.zeros((CASCADE_PARAMS, n))
        par[:LADRC_PARAMS] = self.params
        par[F1:F3 + 1] = self.L_filter
        par.setflags(write=False)
        self.params = par
        self._par = par.copy()
        self._state = np.zeros((CASCADE_STATE, n))

    @classmethod
    def from_spec(cls, spec, n: int, sample_time: float, *, b0: np.ndarray, torque_limit=None,
                  torque_rate_limit=None, where: str = "controllers.LADRC-CASCADE", nominal=None) -> "LadrcCascade":
        """The controller of a ``[controllers.NAME] type = "ladrc-cascade"`` table, ``b0`` resolved by the
        caller; errors name ``where.field``."""
        return cls(sample_time, b0=b0, torque_limit=torque_limit, torque_rate_limit=torque_rate_limit,
                   cascade_ratio=named_vector(spec.cascade_ratio, n, f"{where}.cascade_ratio", positive=True),
                   **plain_ladrc_arguments(spec, n, where))

    @property
    def w(self) -> np.ndarray:
        """The first LESO's state after the last update, shape (3, n) (a copy)."""
        return self._state[W1:W3 + 1].copy()

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start both LESOs at the measured state: ``ŵ = ẑ = [q0, v0, 0]``.

        Parameters
        ----------
        q0 : ndarray, shape (n,), rad
        v0 : ndarray, shape (n,), rad/s, optional (default zero)
        """
        super().reset(q0, v0)
        self._state[W1] = self._state[Z1]
        self._state[W2] = self._state[Z2]
        self._state[W3] = 0.0

    def update(self, t: float, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray | None = None,
               a_ref: np.ndarray | None = None) -> np.ndarray:
        """One controller sample (:func:`cascade_sample`); arguments, result and errors as
        :meth:`LADRC.update <ladrc.controllers.ladrc.LADRC.update>`'s."""
        y, q_ref, v_ref, a_ref = sample_inputs(q, q_ref, v_ref, a_ref, self.n)
        cascade_sample(self.params, self.limits_array, self.limits is not None, self.sample_time, self._state,
                       self._started, y, q_ref, v_ref, a_ref, self._tau, self._tau_cmd)
        self._started = True
        return self._tau.copy()


# ----------------------------------------------------------------------------------------------
# The declaration: the scenario table, and what every tool reads (ladrc.controllers.declaration)
# ----------------------------------------------------------------------------------------------

class LadrcCascadeSpec(PlainLadrcSpec):
    """``[controllers.NAME]`` with ``type = "ladrc-cascade"`` (defaults: :data:`DEFAULTS`)."""

    type: Literal["ladrc-cascade"]
    cascade_ratio: Vec = DEFAULTS["cascade_ratio"]

    def check(self, where: str) -> None:
        """The gains stay finite; ``cascade_ratio >= 1``.

        Raises
        ------
        ValueError
        """
        super().check(where)
        for x in _values(self.cascade_ratio):
            if not (1.0 <= x and math.isfinite(x)):
                raise ValueError(f"{where}.cascade_ratio: expected a number >= 1 (ω_o1 = ω_o / cascade_ratio, the "
                                 f"first LESO the slower), got {x:g}")


def _tune_start(ctrl: LadrcCascade) -> dict[str, np.ndarray]:
    return {**plain_tune_start(ctrl), "cascade_ratio": np.array(ctrl.cascade_ratio)}


def _tune_seed(spec: LadrcCascadeSpec, d: np.ndarray, b0_ratio: np.ndarray | None, w: float) -> dict:
    return {**plain_tune_seed(spec, d, b0_ratio, w), "cascade_ratio": np.full(d.size, DEFAULTS["cascade_ratio"])}


#: The cascade type (:mod:`.registry` lists it).
LADRC_CASCADE_TYPE = ControllerType(
    name="ladrc-cascade", label="LADRC (cascade ESO)", cls=LadrcCascade, spec=LadrcCascadeSpec,
    param_rows=LADRC_TYPE.param_rows + ("F1", "F2", "F3"), state_rows=LADRC_TYPE.state_rows + ("W1", "W2", "W3"),
    sample=cascade_sample, logs=("z", "f", "b0"), z_rows=("Z1", "Z2", "Z3"), total_disturbance=ladrc_total_disturbance,
    model_terms=lambda spec: "none", needs_nominal=lambda spec: False, has_b0=True, resolve=LADRC_TYPE.resolve,
    defaults=DEFAULTS, example={"wc": 10.0},
    tunables=LADRC_TYPE.tunables + (Tunable("cascade_ratio", "", low=1.0, high=50.0),),
    tuning=TuneHooks(parameters=lambda spec: ("wc", "wo_ratio", "b0_scale", "cascade_ratio"), start=_tune_start,
                     apply=plain_tune_apply, seed=_tune_seed, fallback=LADRC_TYPE.tuning.fallback),
    sweep_keys={**LADRC_TYPE.sweep_keys, "cascade_ratio": SweepKey("positive")},
)
