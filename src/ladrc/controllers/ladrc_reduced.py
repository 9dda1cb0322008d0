"""LADRC with a reduced-order LESO: ``type = "ladrc-reduced"``.

The measured position is used as it is: the observer estimates only the velocity and the total
disturbance, ``ξ = [q̇, f]`` of ``q̈ = f + b0 τ`` (:mod:`.ladrc`), so the law's position estimate has no
lag and its velocity estimate less than a full LESO's at the same bandwidth.

Discretization. With the zero-order-hold plant over one sample, ``q(k) − q(k−1) − h² b0 u(k−1)/2 =
h q̇(k−1) + h² f(k−1)/2``: the sample's position increment measures ``C ξ(k−1)``, ``C = [h, h²/2]``.
The observer

    ξ̄ = Φ_r ξ̂(k−1) + [h b0, 0] u(k−1),          Φ_r = [[1, h], [0, 1]]
    ξ̂(k) = ξ̄ + K (q(k) − q(k−1) − h² b0 u(k−1)/2 − C ξ̂(k−1))

has the error dynamics ``e(k) = (Φ_r − K C) e(k−1)``, whose characteristic polynomial is
``z² − (2 − k1 h − k2 h²/2) z + (1 − k1 h + k2 h²/2)``; both poles at ``β = exp(−ω_o h)`` give

    k1 = (1 − β)(3 + β) / (2h),      k2 = (1 − β)² / h²

(``2ω_o`` and ``ω_o²`` as ``h → 0``: the continuous reduced-order ESO ``(s + ω_o)²``).

This is exactly LADRC's current LESO (:func:`~.ladrc.ladrc_observe`) with the gains ``L = [1, k1, k2]``
(:func:`reduced_leso_gains`): ``l1 = 1`` makes ``ẑ1 = y`` at every sample (to rounding), so its innovation is the
increment above, and its error dynamics have the poles ``{0, β, β}``. The type therefore runs LADRC's
own sample function (:func:`~.ladrc.ladrc_sample`, observe then the ``model = "none"`` law) on LADRC's
arrays; only the gains differ. ``z1..z3`` are ``y``, ``ξ̂``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .declaration import ControllerType, TuneHooks
from .ladrc import (ANTI_WINDUP, B0, FEEDFORWARD, G1, G2, KD, KP, L1, L2, L3, LADRC, LADRC_TYPE, MODEL,  # noqa: F401
                    PLAIN_DEFAULTS, SCHEDULED, U_PREV, Z1, Z2, Z3, PdGains, PlainLadrcSpec, ladrc_sample,
                    ladrc_total_disturbance, leso_pole, plain_ladrc_arguments, plain_tune_apply, plain_tune_seed,
                    plain_tune_start)  # (LADRC's rows: the declaration names them)

#: Every optional key of a ``type = "ladrc-reduced"`` table (``wo_ratio`` when ``wo`` is not given).
DEFAULTS = dict(PLAIN_DEFAULTS)


def reduced_leso_gains(wo: np.ndarray, sample_time: float) -> np.ndarray:
    """The reduced-order LESO's gains in LADRC's rows (module doc), for the bandwidths ``wo`` (rad/s, shape
    (n,)) at ``sample_time`` (s), as :func:`~.ladrc.leso_gains` gives the full LESO's: shape (3, n),
    ``[1, (1 − β)(3 + β)/(2h), (1 − β)²/h²]`` with ``β`` :func:`~.ladrc.leso_pole`, so that the velocity and
    disturbance estimates' error poles are both at ``β`` and the position's at 0."""
    h = float(sample_time)
    beta = leso_pole(wo, h)
    return np.array([np.ones_like(beta), (1.0 - beta) * (3.0 + beta) / (2.0 * h), (1.0 - beta) ** 2 / h**2])


class LadrcReduced(LADRC):
    """Per-joint LADRC (``model = "none"``, constant ``b0``) with a reduced-order LESO (module doc).

    Parameters
    ----------
    sample_time, wc, b0, wo, wo_ratio, xi, feedforward, torque_limit, torque_rate_limit, anti_windup, pd_gains
        As :class:`~.ladrc.LADRC`'s; ``wo`` (rad/s, shape (n,)) is the bandwidth of the velocity and
        disturbance estimates.

    Notes
    -----
    ``z`` (shape (3, n)): the measurement ``y`` (rad), ``ẑ2`` (rad/s), ``ẑ3`` (rad/s²).
    """

    def __init__(self, sample_time: float, wc, b0, wo=None, wo_ratio=None, xi=1.0, feedforward: bool = False,
                 torque_limit=None, torque_rate_limit=None, anti_windup: bool = True,
                 pd_gains: PdGains = "paper") -> None:
        super().__init__(sample_time, wc, b0, wo=wo, wo_ratio=wo_ratio, xi=xi, feedforward=feedforward,
                         torque_limit=torque_limit, torque_rate_limit=torque_rate_limit, anti_windup=anti_windup,
                         pd_gains=pd_gains)
        #: Corrector gains, shape (3, n) (:func:`reduced_leso_gains`).
        self.L = reduced_leso_gains(self.wo, self.sample_time)
        par = np.array(self.params)
        par[L1:L3 + 1] = self.L
        par.setflags(write=False)
        self.params = par
        self._par = par.copy()

    @classmethod
    def from_spec(cls, spec, n: int, sample_time: float, *, b0: np.ndarray, torque_limit=None,
                  torque_rate_limit=None, where: str = "controllers.LADRC-REDUCED", nominal=None) -> "LadrcReduced":
        """The controller of a ``[controllers.NAME] type = "ladrc-reduced"`` table, ``b0`` resolved by the
        caller; errors name ``where.field``."""
        return cls(sample_time, b0=b0, torque_limit=torque_limit, torque_rate_limit=torque_rate_limit,
                   **plain_ladrc_arguments(spec, n, where))


class LadrcReducedSpec(PlainLadrcSpec):
    """``[controllers.NAME]`` with ``type = "ladrc-reduced"`` (defaults: :data:`DEFAULTS`)."""

    type: Literal["ladrc-reduced"]


#: The reduced-order type (:mod:`.registry` lists it).
LADRC_REDUCED_TYPE = ControllerType(
    name="ladrc-reduced", label="LADRC (reduced-order ESO)", cls=LadrcReduced, spec=LadrcReducedSpec,
    param_rows=LADRC_TYPE.param_rows, state_rows=LADRC_TYPE.state_rows,
    sample=ladrc_sample, logs=("z", "f", "b0"), z_rows=("Z1", "Z2", "Z3"), total_disturbance=ladrc_total_disturbance,
    model_terms=lambda spec: "none", needs_nominal=lambda spec: False, has_b0=True, resolve=LADRC_TYPE.resolve,
    defaults=DEFAULTS, example={"wc": 10.0}, tunables=LADRC_TYPE.tunables,
    tuning=TuneHooks(parameters=lambda spec: ("wc", "wo_ratio", "b0_scale"), start=plain_tune_start,
                     apply=plain_tune_apply, seed=plain_tune_seed, fallback=LADRC_TYPE.tuning.fallback),
    sweep_keys=dict(LADRC_TYPE.sweep_keys),
)
