"""From identified parameters to the controller: the stable ``b/b0`` interval and a scenario fragment.

:func:`stable_ratio_interval` answers "how far may the true ``b`` be from the controller's ``b0``":
the sampled loop of one joint — its controller (:func:`ladrc.analysis.coupled.joint_ss`),
the plant ``q̈ = b (u − F_v q̇)`` held by a zero-order hold, and the identified delay — is stable
for ``b = r·b0`` with ``r`` in the returned interval (the connected one containing 1; a log grid of
100 points per decade brackets each end, then bisection to a relative 1e-9).
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.coupled import JointSS, closed_loop, zoh

RATIO_SEARCH = (1e-3, 1e3)


def _rho(css: JointSS, b: float, fv: float, delay: int, h: float) -> float:
    A = np.array([[0.0, 1.0], [0.0, -b * fv]])
    B = np.array([[0.0], [b]])
    Ad, Bd = zoh(A, B, h)
    return float(np.max(np.abs(closed_loop(Ad, Bd, np.array([[1.0, 0.0]]), [css], delay, h).eigenvalues())))


def stable_ratio_interval(css: JointSS, b0: float, viscous_friction: float, delay: int, h: float,
                          limits: tuple[float, float] = RATIO_SEARCH) -> tuple[float, float] | None:
    """The stable range of ``r = b/b0`` around 1 (see the module docstring); ``None`` if unstable at ``r = 1``.

    Parameters
    ----------
    css : JointSS
        The joint's controller.
    b0 : float, 1/(kg·m²)
        The gain ``r`` multiplies.
    viscous_friction : float, N·m·s/rad
    delay : int, samples
    h : float, s
    """
    if _rho(css, b0, viscous_friction, delay, h) >= 1.0:
        return None

    def bound(direction: int, limit: float) -> float:
        step = 10.0 ** (direction / 100.0)
        good = 1.0
        while True:
            trial = good * step
            if (trial - limit) * direction >= 0:
                trial = limit
            if _rho(css, trial * b0, viscous_friction, delay, h) >= 1.0:
                bad = trial
                break
            if trial == limit:
                return limit
            good = trial
        while abs(math.log(bad / good)) > 1e-9:
            mid = math.sqrt(good * bad)
            if _rho(css, mid * b0, viscous_friction, delay, h) < 1.0:
                good = mid
            else:
                bad = mid
        return good

    return bound(-1, limits[0]), bound(+1, limits[1])
