"""How close a run came to the arm's limits: saturated torque and speed against the URDF's limits.

* ``saturated_share``: per joint, the share of the logged samples at which the applied torque is at
  the drive's torque limit (``|tau_j| >= (1 - 1e-9) tau_max,j``; 0 on a joint without a limit);
* ``speed_ratio``: per joint, ``max |v_j| / v_max,j`` over the run (the URDF ``<limit velocity>``;
  0 on a joint without one).

:func:`limit_warnings` turns them into the lines ``ladrc run`` prints on stderr: one per controller
whose torque saturates in more than :data:`SATURATION_WARN_SHARE` of the samples on some joint, or
whose speed exceeds a joint's velocity limit.
"""

from __future__ import annotations

import numpy as np

from ..robot import Robot
from ..simulation import SimulationResult

#: ``ladrc run`` warns when a joint's torque is at its limit in more than this share of the samples.
SATURATION_WARN_SHARE = 0.05
#: Relative tolerance of "at the limit" (the limit stage clips to the limit exactly).
_AT_LIMIT = 1e-9


def saturated_share(tau: np.ndarray, torque_limit: np.ndarray | None) -> np.ndarray:
    """Share of the samples (rows of ``tau``, shape (N, n), N·m) at the torque limit, per joint, shape (n,).

    ``torque_limit``: shape (n,), N·m (``inf`` or ``None``: no limit, share 0).
    """
    tau = np.asarray(tau, dtype=float)
    n = tau.shape[1]
    if torque_limit is None or tau.shape[0] == 0:
        return np.zeros(n)
    lim = np.asarray(torque_limit, dtype=float)
    at = np.isfinite(lim) & (np.abs(tau) >= (1.0 - _AT_LIMIT) * lim)
    return at.mean(axis=0)


def speed_ratio(v: np.ndarray, velocity_limit: np.ndarray) -> np.ndarray:
    """``max_t |v_j| / v_max,j`` per joint, shape (n,) (``v``: shape (N, n), rad/s or m/s; a joint with
    ``v_max = inf`` gives 0)."""
    v = np.asarray(v, dtype=float)
    lim = np.asarray(velocity_limit, dtype=float)
    peak = np.abs(v).max(axis=0) if v.shape[0] else np.zeros(v.shape[1])
    return np.where(np.isfinite(lim), peak / np.where(np.isfinite(lim), lim, 1.0), 0.0)


def _joints(idx: np.ndarray) -> str:
    return ", ".join(str(int(i) + 1) for i in idx)


def limit_warnings(robot: Robot, torque_limit: np.ndarray | None,
                   results: dict[str, SimulationResult]) -> list[str]:
    """One line per controller whose run saturated (more than :data:`SATURATION_WARN_SHARE` of the samples
    at the torque limit on some joint) or went faster than a joint's velocity limit; ``[]`` when none did."""
    out = []
    for name, r in results.items():
        parts = []
        share = saturated_share(r.tau, torque_limit)
        over = np.flatnonzero(share > SATURATION_WARN_SHARE)
        if over.size:
            j = int(over[np.argmax(share[over])])
            parts.append(f"the torque is at its limit in {100 * share[j]:.0f} % of the samples on joint {j + 1} "
                         f"({float(torque_limit[j]):.4g} {robot.units(j)[2]}; joints above "
                         f"{100 * SATURATION_WARN_SHARE:g} %: {_joints(over)})")
        ratio = speed_ratio(r.v, robot.velocity_limit)
        fast = np.flatnonzero(ratio > 1.0)
        if fast.size:
            j = int(fast[np.argmax(ratio[fast])])
            unit = robot.units(j)[1]
            parts.append(f"joint {j + 1} reaches {ratio[j] * robot.velocity_limit[j]:.4g} {unit}, {ratio[j]:.3g}× its "
                         f"velocity limit {robot.velocity_limit[j]:.4g} {unit} (joints over their limit: "
                         f"{_joints(fast)})")
        if parts:
            out.append(f"{name}: " + "; ".join(parts))
    return out
