"""Deriving the LADRC nominal input gain ``b0`` from the robot model."""

from __future__ import annotations

import numpy as np

from ..robot import Robot
from ..robot.dynamics import inverse_inertia_diagonal


def model_b0(robot: Robot, q: np.ndarray) -> np.ndarray:
    """The rule behind ``b0 = "model"``: ``b0_j = [D(q)^{-1}]_jj``.

    This is the gain ``b_jj`` with which joint ``j``'s own torque enters its
    acceleration in the paper's eq. 6 (``q̈ = ψ + D^{-1} tau``), evaluated at
    configuration ``q`` (the scenario's initial configuration). Reflected rotor
    inertia (armature) is part of ``D``.

    Parameters
    ----------
    robot : Robot
    q : ndarray, shape (n,), rad

    Returns
    -------
    b0 : ndarray, shape (n,), 1/(kg·m²)
    """
    return inverse_inertia_diagonal(robot, q)
