"""A serial chain of revolute and prismatic joints as flat arrays, extracted from a Pinocchio model.

The compiled kernels do not call Pinocchio: they read the chain from a
:class:`ChainModel`, whose arrays are taken once from ``Plant.robot.model``
(the effective model, armature and payload included).

Frames. Pinocchio places joint ``i`` at ``jointPlacements[i]`` in its parent's
frame and rotates it by ``exp(q_i [a_i]×)`` about the joint axis ``a_i``
(``JointModelRX/RY/RZ``: a unit axis; ``JointModelRevoluteUnaligned``: any unit
vector), or translates it by ``q_i a_i`` along the axis (``JointModelPX/PY/PZ``,
``JointModelPrismaticUnaligned``; ``q_i`` in m). Each joint frame is re-expressed here in a constant frame ``i'`` whose
z axis is ``a_i`` (``x_i = Q_i x_i'``, ``Q_i e_z = a_i``), so every joint of the
chain turns about (or slides along) its own z axis; placements and link inertias are rotated
accordingly. For the axes x, ±y, z, ``Q_i`` is a signed permutation and the
re-expression is exact.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np

#: Pinocchio joint models the compiled path accepts (one degree of freedom, nq = nv = 1), revolute ...
REVOLUTE_JOINTS = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
#: ... and prismatic.
PRISMATIC_JOINTS = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")
SUPPORTED_JOINTS = REVOLUTE_JOINTS + PRISMATIC_JOINTS


@dataclass(frozen=True)
class ChainModel:
    """Constant arrays of an ``n``-joint serial chain (frames ``i'``, see the module doc).

    Attributes
    ----------
    rotation : ndarray, shape (n, 3, 3)
        Rotation of frame ``i'`` at ``q_i = 0`` relative to frame ``(i-1)'`` (the base for ``i = 0``).
    translation : ndarray, shape (n, 3), m
        Origin of joint ``i`` in frame ``(i-1)'``.
    mass : ndarray, shape (n,), kg
        Link masses (fixed children merged, payload included).
    com : ndarray, shape (n, 3), m
        Centre of mass of link ``i`` in frame ``i'``.
    inertia : ndarray, shape (n, 3, 3), kg·m²
        Rotational inertia of link ``i`` about its centre of mass, frame ``i'``.
    armature : ndarray, shape (n,), kg·m²
        Added to the diagonal of ``D(q)`` (reflected rotor inertia).
    gravity : ndarray, shape (3,), m/s²
        Gravity in the base frame.
    axis : ndarray, shape (n, 3)
        The joint axes in Pinocchio's joint frames (for reference; the kernels use ``e_z``).
    prismatic : ndarray, shape (n,)
        1.0 where joint ``i`` is prismatic (``q_i`` in m, ``tau_i`` in N), 0.0 where it is revolute.
    """

    rotation: np.ndarray
    translation: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    axis: np.ndarray
    prismatic: np.ndarray

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.mass.size)


def _axis_frame(a: np.ndarray) -> np.ndarray:
    """A rotation ``Q`` with ``Q e_z = a`` (columns ``u, v, a``, right-handed); exact for ±x, ±y, ±z.
    (Read only: one array per axis, made once; a study extracts the same chain for every sample.)"""
    return _axis_frame_of(tuple(float(x) for x in np.asarray(a, dtype=float).reshape(3)))


@functools.lru_cache(maxsize=256)
def _axis_frame_of(axis: tuple[float, float, float]) -> np.ndarray:
    a = np.array(axis)
    a = a / np.linalg.norm(a)
    k = int(np.argmin(np.abs(a)))
    e = np.zeros(3)
    e[k] = 1.0
    u = np.cross(e, a)
    u = u / np.linalg.norm(u)
    v = np.cross(a, u)
    # Exact signed permutations for the axis-aligned cases (avoid rounding in u, v).
    if np.count_nonzero(a) == 1:
        u = np.round(u)
        v = np.round(v)
        a = np.round(a)
    out = np.column_stack([u, v, a])
    out.setflags(write=False)
    return out


def joint_axis(joint) -> np.ndarray | None:
    """The unit axis of a Pinocchio revolute or prismatic joint model, or ``None`` when the joint type is
    not supported."""
    name = joint.shortname()
    if name not in SUPPORTED_JOINTS:
        return None
    if name.endswith("Unaligned"):
        return np.array(joint.extract().axis, dtype=float)
    return np.eye(3)["XYZ".index(name[-1])]


def unsupported_model_reason(model) -> str | None:
    """Why a Pinocchio model cannot be compiled (``None`` when it can)."""
    if model.nq != model.nv:
        return f"the model has nq = {model.nq} != nv = {model.nv}"
    for i in range(1, model.njoints):
        if model.parents[i] != i - 1:
            return "the joints do not form one serial chain"
        name = model.joints[i].shortname()
        if name not in SUPPORTED_JOINTS:
            return f"joint {model.names[i]!r} is a {name} (supported: {', '.join(SUPPORTED_JOINTS)})"
    return None


def chain_from_pinocchio(model) -> ChainModel:
    """Extract a :class:`ChainModel` from a Pinocchio model of a serial chain of revolute and prismatic joints.

    Parameters
    ----------
    model : pinocchio.Model
        E.g. ``Plant.robot.model`` (armature and payload included).

    Raises
    ------
    ValueError
        The model is not a serial chain of supported joints.
    """
    reason = unsupported_model_reason(model)
    if reason is not None:
        raise ValueError(f"compiled engine: {reason}")
    n = model.njoints - 1
    rot = np.empty((n, 3, 3))
    trans = np.empty((n, 3))
    mass = np.empty(n)
    com = np.empty((n, 3))
    inertia = np.empty((n, 3, 3))
    axes = np.empty((n, 3))
    prismatic = np.array([float(model.joints[i + 1].shortname() in PRISMATIC_JOINTS) for i in range(n)])
    q_prev = np.eye(3)
    for i in range(n):
        jid = i + 1
        a = joint_axis(model.joints[jid])
        axes[i] = a
        Q = _axis_frame(a)
        M = model.jointPlacements[jid]
        rot[i] = q_prev.T @ np.array(M.rotation) @ Q
        trans[i] = q_prev.T @ np.array(M.translation)
        I = model.inertias[jid]
        mass[i] = float(I.mass)
        com[i] = Q.T @ np.array(I.lever)
        Ic = Q.T @ np.array(I.inertia) @ Q
        inertia[i] = 0.5 * (Ic + Ic.T)
        q_prev = Q
    arm = np.array(model.armature, dtype=float).reshape(-1).copy()
    if arm.size != n:
        arm = np.zeros(n)
    grav = np.array(model.gravity.linear, dtype=float).copy()
    return ChainModel(np.ascontiguousarray(rot), np.ascontiguousarray(trans), mass, np.ascontiguousarray(com),
                      np.ascontiguousarray(inertia), arm, grav, axes, prismatic)


#: Columns of the packed chain array (one row per joint, then one row holding gravity).
ROT, TRANS, MASS, COM, INERTIA, ARMATURE, PRISMATIC, CHAIN_COLS = 0, 9, 12, 13, 16, 22, 23, 24
#: Columns of the gravity row (row ``n``) of the chain array.
GRAVITY = 0
#: Column blocks of the workspace array (one row per joint); WS_COS, WS_SIN hold cos q_i, sin q_i, WS_Q
#: holds q_i (a prismatic joint's displacement).
WS_S, WS_L, WS_C, WS_P, WS_U, WS_W, WS_COS, WS_SIN, WS_Q, WS_COLS = 0, 6, 16, 22, 28, 34, 36, 37, 38, 39


def chain_array(chain: ChainModel) -> np.ndarray:
    """The chain packed as the one array the compiled functions take, shape (n + 1, 24).

    Row ``i < n``: rotation (9, row-major), translation (3), mass, centre of mass (3),
    inertia ``xx, xy, xz, yy, yz, zz`` (6), armature, prismatic (1.0 or 0.0). Row ``n``: gravity (3), zeros.
    """
    n = chain.n
    out = np.zeros((n + 1, CHAIN_COLS))
    out[:n, ROT:ROT + 9] = chain.rotation.reshape(n, 9)
    out[:n, TRANS:TRANS + 3] = chain.translation
    out[:n, MASS] = chain.mass
    out[:n, COM:COM + 3] = chain.com
    I = chain.inertia
    out[:n, INERTIA:INERTIA + 6] = np.column_stack([I[:, 0, 0], I[:, 0, 1], I[:, 0, 2], I[:, 1, 1], I[:, 1, 2],
                                                    I[:, 2, 2]])
    out[:n, ARMATURE] = chain.armature
    out[:n, PRISMATIC] = chain.prismatic
    out[n, GRAVITY:GRAVITY + 3] = chain.gravity
    return out


def workspace(n: int) -> np.ndarray:
    """Scratch array for an ``n``-joint chain, shape (n, 39)."""
    return np.zeros((n, WS_COLS))
