"""Rigid-body dynamics of a :class:`~ladrc.robot.model.Robot`, via Pinocchio.

The equation of motion is ``D(q) a + B(q, v) v + G(q) = tau + tau_ext - F_v v``
with ``F_v = diag(robot.viscous_friction)``. Every function computes what it
returns from its own arguments and returns a fresh array; nothing depends on a
previous call.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import Robot


def mass_matrix(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Joint-space inertia matrix ``D(q)``.

    Parameters
    ----------
    q : ndarray, shape (n,), rad

    Returns
    -------
    ndarray, shape (n, n), kg·m² (symmetric positive definite)
    """
    M = pin.crba(robot.model, robot._data, np.asarray(q, dtype=float))
    M = np.array(M)
    return np.triu(M) + np.triu(M, 1).T


def gravity_torque(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Gravity torque ``G(q)``, shape (n,), N·m."""
    return np.array(pin.computeGeneralizedGravity(robot.model, robot._data, np.asarray(q, dtype=float)))


def gravity_scale(robot: Robot, q: np.ndarray) -> float:
    """The size of the gravity computation at ``q``: the largest ``|G_j(q)|`` the arm's masses and levers
    give with gravity of the same magnitude along x, y or z, N·m (the scale that rounding in ``G(q)`` is
    relative to: a joint whose ``|G_j(q)|`` is many digits below it, a vertical axis, carries no gravity
    torque, whatever rounding leaves).

    Parameters
    ----------
    q : ndarray, shape (n,), rad

    Returns
    -------
    float, N·m (>= 0)
    """
    model = pin.Model(robot.model)  # a private copy: the robot's gravity stays as it is
    data = model.createData()
    g = float(np.linalg.norm(robot.model.gravity.linear))
    scale = 0.0
    for axis in np.eye(3):
        model.gravity = pin.Motion(g * axis, np.zeros(3))
        scale = max(scale, float(np.max(np.abs(pin.computeGeneralizedGravity(model, data, np.asarray(q, float))),
                                        initial=0.0)))
    return scale


def nonlinear_effects(robot: Robot, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``B(q, v) v + G(q)``, shape (n,), N·m (friction not included)."""
    return np.array(pin.nonLinearEffects(robot.model, robot._data, np.asarray(q, dtype=float),
                                         np.asarray(v, dtype=float)))


def inverse_dynamics(robot: Robot, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Torque that produces acceleration ``a``, friction included.

    Parameters
    ----------
    q : ndarray, shape (n,), rad
    v : ndarray, shape (n,), rad/s
    a : ndarray, shape (n,), rad/s²

    Returns
    -------
    tau : ndarray, shape (n,), N·m, ``D a + B v + G + F_v v``
    """
    q, v, a = (np.asarray(x, dtype=float) for x in (q, v, a))
    return np.array(pin.rnea(robot.model, robot._data, q, v, a)) + robot.viscous_friction * v


def forward_dynamics(robot: Robot, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Joint acceleration under joint torque ``tau`` (external torques included), friction applied.

    Parameters
    ----------
    q : ndarray, shape (n,), rad
    v : ndarray, shape (n,), rad/s
    tau : ndarray, shape (n,), N·m

    Returns
    -------
    a : ndarray, shape (n,), rad/s²
    """
    q, v, tau = (np.asarray(x, dtype=float) for x in (q, v, tau))
    return np.array(pin.aba(robot.model, robot._data, q, v, tau - robot.viscous_friction * v))


def inverse_inertia_diagonal(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Diagonal of ``D(q)^{-1}``, shape (n,), 1/(kg·m²): each joint's input gain ``b_jj``."""
    Minv = np.array(pin.computeMinverse(robot.model, robot._data, np.asarray(q, dtype=float)))
    return np.diag(np.triu(Minv) + np.triu(Minv, 1).T).copy()
