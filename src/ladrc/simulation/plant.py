"""The plant: rigid multibody links, geared drives (rigid or flexible), friction.

Everything is in link-side units: ``tau`` is the joint torque (the motor torque
is ``tau / gear_ratio``), the rotor inertia is reflected as ``B_m = gear_ratio² ·
motor_inertia`` and the motor angle is reported as ``theta = motor angle /
gear_ratio``.

* **Rigid joint** (no stiffness): the rotor inertia is added to the link's
  (armature), ``theta = q``.
* **Flexible joint** (Spong's reduced model): the transmission is a spring
  ``k`` and damper ``d`` between motor and link,

      D(q) q̈ + B(q, q̇) q̇ + G(q) = tau_J + tau_d - F_link
      B_m θ̈ + tau_J = tau - F_motor,      tau_J = k (θ - q) + d (θ̇ - q̇)

  and ``tau_J`` is what a joint torque sensor reads.

Friction (on the side chosen by ``friction_side``; on a rigid joint both sides
move together) is

    F(w) = F_v w + (F_c + F_s exp(-(w / w_s)²)) · tanh(w / ε)

with viscous ``F_v``, Coulomb ``F_c``, Stribeck ``F_s`` (extra friction at rest),
Stribeck velocity ``w_s`` and regularization velocity ``ε`` (the smooth sign keeps
the right-hand side Lipschitz, so RK4 handles it; :func:`auto_substeps` accounts
for its slope ``(F_c + F_s)/ε``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .._subset import numba_subset
from ..robot import Robot
from ..robot.dynamics import forward_dynamics, mass_matrix
from .integrate import Q, THETA, V, W

FrictionSide = Literal["link", "motor"]

#: Rows of the drive array (shape (DRIVE_ROWS, n)) the per-sample functions take:
#: flexible (1.0 / 0.0), stiffness (0 on rigid joints), damping, rotor inertia, viscous,
#: Coulomb and Stribeck friction, Stribeck velocity.
FLEXIBLE, STIFFNESS, DAMPING, ROTOR_INERTIA, VISCOUS, COULOMB, STRIBECK, STRIBECK_VELOCITY, DRIVE_ROWS = range(9)


@numba_subset
def friction_torque(drives, j, w, eps, viscous_only):
    """``F(w)`` of joint ``j`` (N·m, positive along ``w``, rad/s); ``eps``: the smoothing velocity."""
    if viscous_only:
        return drives[VISCOUS, j] * w
    level = drives[COULOMB, j]
    if drives[STRIBECK, j] != 0.0:  # (without a Stribeck term its exponential is not evaluated)
        x = w / drives[STRIBECK_VELOCITY, j]
        level = level + drives[STRIBECK, j] * np.exp(-(x * x))
    return drives[VISCOUS, j] * w + level * np.tanh(w / eps)


@numba_subset
def transmission_torque_j(drives, j, q, v, th, w):
    """``tau_J = k (θ − q) + d (θ̇ − q̇)`` of flexible joint ``j`` (N·m)."""
    return drives[STIFFNESS, j] * (th[j] - q[j]) + drives[DAMPING, j] * (w[j] - v[j])


@numba_subset
def link_torque(drives, eps, viscous_only, motor_side, q, v, th, w, tau, tau_d, out):
    """The generalized force on the links (N·m, shape (n,)) into ``out``: ``tau + tau_d − F(v)`` on
    rigid joints, ``tau_J + tau_d − F_link`` on flexible ones (``F_link = 0`` with motor-side friction)."""
    for j in range(out.shape[0]):
        if drives[FLEXIBLE, j] != 0.0:
            f_link = 0.0 if motor_side else friction_torque(drives, j, v[j], eps, viscous_only)
            out[j] = (transmission_torque_j(drives, j, q, v, th, w) + tau_d[j]) - f_link
        else:
            out[j] = (tau[j] + tau_d[j]) - friction_torque(drives, j, v[j], eps, viscous_only)


@numba_subset
def motor_acceleration(drives, eps, viscous_only, motor_side, q, v, th, w, tau, a, alpha):
    """Motor accelerations (rad/s², link side, shape (n,)) into ``alpha``, given the link
    accelerations ``a``: ``(tau − tau_J − F_motor) / B_m`` on flexible joints, ``a`` on rigid ones."""
    for j in range(alpha.shape[0]):
        if drives[FLEXIBLE, j] != 0.0:
            f_motor = friction_torque(drives, j, w[j], eps, viscous_only) if motor_side else 0.0
            alpha[j] = ((tau[j] - transmission_torque_j(drives, j, q, v, th, w)) - f_motor) / drives[ROTOR_INERTIA, j]
        else:
            alpha[j] = a[j]


@numba_subset
def plant_derivative(forward, fctx, options, drives, tau, tau_d, q, v, th, w, lin, kq, kv, kth, kw):
    """The plant's right-hand side at the state ``(q, v, th, w)`` (shape (n,) each: rad, rad/s) with the
    joint torque ``tau`` held and the disturbance ``tau_d`` (N·m), into the derivative's rows: ``kq = v``,
    ``kv = q̈`` and, with flexible joints (``any_flex``), ``kth = w``, ``kw = θ̈`` (without them the motor
    rows are not written: they follow the link rows). ``lin``: scratch, shape (n,), the generalized force
    on the links. ``options``: the plant's ``(eps, viscous_only, motor_side, any_flex)``.

    The link torque (:func:`link_torque`), the forward dynamics ``forward(fctx, q, v, lin, kv)`` (the link
    accelerations under ``lin``: Pinocchio's ABA in the reference engine, :class:`Plant`; the serial-chain
    ABA in the kernels), then the motor acceleration (:func:`motor_acceleration`). Written for the joints
    of one run; every line but ``forward`` loops over every entry of the rows it is given, so the batch
    kernel runs it as it is on its lane rows with the lane version of the ABA.
    """
    eps, viscous_only, motor_side, any_flex = options
    link_torque(drives, eps, viscous_only, motor_side, q, v, th, w, tau, tau_d, lin)
    forward(fctx, q, v, lin, kv)
    for j in range(q.shape[0]):
        kq[j] = v[j]
    if any_flex:
        motor_acceleration(drives, eps, viscous_only, motor_side, q, v, th, w, tau, kv, kw)
        for j in range(q.shape[0]):
            kth[j] = w[j]


@numba_subset
def joint_sensor_torque(drives, eps, viscous_only, motor_side, q, v, th, w, tau, a, out):
    """What a joint torque sensor between drive and link reads (N·m, shape (n,)) into ``out``:
    ``tau_J`` on flexible joints; ``tau − B_m q̈`` less the motor-side friction on rigid ones."""
    for j in range(out.shape[0]):
        if drives[FLEXIBLE, j] != 0.0:
            out[j] = transmission_torque_j(drives, j, q, v, th, w)
        else:
            ro = tau[j] - drives[ROTOR_INERTIA, j] * a[j]
            if motor_side:
                ro = ro - friction_torque(drives, j, v[j], eps, viscous_only)
            out[j] = ro

#: Default regularization velocity ε of the smooth sign in Coulomb/Stribeck friction, rad/s.
DEFAULT_FRICTION_SMOOTHING = 1e-2


@dataclass(frozen=True)
class Drives:
    """Per-joint drive, transmission and friction parameters (link-side units).

    Attributes
    ----------
    rotor_inertia : ndarray, shape (n,), kg·m²
        ``gear_ratio² · motor_inertia``.
    stiffness : ndarray, shape (n,), N·m/rad
        Transmission stiffness; ``inf`` for a rigid joint.
    damping : ndarray, shape (n,), N·m·s/rad
        Transmission damping (flexible joints only).
    viscous, coulomb, stribeck : ndarray, shape (n,)
        Friction coefficients (N·m·s/rad, N·m, N·m).
    stribeck_velocity : ndarray, shape (n,), rad/s
    friction_smoothing : float, rad/s
    friction_side : {"link", "motor"}
    """

    rotor_inertia: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    stribeck: np.ndarray
    stribeck_velocity: np.ndarray
    friction_smoothing: float = DEFAULT_FRICTION_SMOOTHING
    friction_side: FrictionSide = "motor"

    def __post_init__(self) -> None:
        object.__setattr__(self, "_viscous_only", not (np.any(self.coulomb) or np.any(self.stribeck)))

    @classmethod
    def rigid(cls, robot: Robot) -> "Drives":
        """Drives of a rigid arm: the robot's armature and viscous friction, nothing else."""
        n = robot.n
        z = np.zeros(n)
        return cls(robot.armature.copy(), np.full(n, np.inf), z.copy(), robot.viscous_friction.copy(), z.copy(),
                   z.copy(),
                   np.ones(n), DEFAULT_FRICTION_SMOOTHING, "link")

    @property
    def flexible(self) -> np.ndarray:
        """Mask of flexible joints, shape (n,) bool."""
        return np.isfinite(self.stiffness)

    @property
    def viscous_only(self) -> bool:
        """True when there is no Coulomb or Stribeck friction."""
        return self._viscous_only

    def as_array(self) -> np.ndarray:
        """The drive array the per-sample functions take, shape (DRIVE_ROWS, n) (rows :data:`FLEXIBLE` ...)."""
        flex = self.flexible
        arr = np.empty((DRIVE_ROWS, flex.size))
        arr[FLEXIBLE] = flex.astype(float)
        arr[STIFFNESS] = np.where(flex, self.stiffness, 0.0)
        arr[DAMPING] = self.damping
        arr[ROTOR_INERTIA] = self.rotor_inertia
        arr[VISCOUS] = self.viscous
        arr[COULOMB] = self.coulomb
        arr[STRIBECK] = self.stribeck
        arr[STRIBECK_VELOCITY] = self.stribeck_velocity
        return arr

    def friction(self, w: np.ndarray) -> np.ndarray:
        """Friction torque opposing velocity ``w`` (rad/s), shape (n,), N·m (positive along ``w``)."""
        arr = self.as_array()
        w = np.asarray(w, dtype=float)
        return np.array([friction_torque(arr, j, float(w[j]), self.friction_smoothing, self._viscous_only)
                         for j in range(w.size)])


def _pinocchio_forward(robot: Robot, q: np.ndarray, v: np.ndarray, lin: np.ndarray, out: np.ndarray) -> None:
    """The ``forward`` of :func:`plant_derivative` in the reference engine: Pinocchio's ABA
    (:func:`~ladrc.robot.dynamics.forward_dynamics`) of ``robot`` into ``out`` (rad/s², shape (n,))."""
    out[:] = forward_dynamics(robot, q, v, lin)


class Plant:
    """Links plus drives: the equations of motion the simulator integrates.

    Parameters
    ----------
    links : Robot
        The multibody arm *without* armature (it is added here on rigid joints).
    drives : Drives

    Notes
    -----
    The state is ``(q, v, theta, w)``: link angles and velocities, motor angles
    and velocities (link side). On rigid joints ``theta = q`` and ``w = v``.
    """

    def __init__(self, links: Robot, drives: Drives) -> None:
        self.drives = drives
        self.flexible = drives.flexible
        self.any_flexible = bool(self.flexible.any())
        rigid = ~self.flexible
        # The rigid-body model integrates the links; rigid joints carry their rotor inertia,
        # viscous friction is handled here (friction_side), so the model's own is zeroed.
        self.robot = links.replace(armature=np.where(rigid, drives.rotor_inertia, 0.0),
                                   viscous_friction=np.zeros(links.n))
        self.rigid_equivalent = links.replace(armature=drives.rotor_inertia)
        self.n = links.n
        self._motor_side = drives.friction_side == "motor"
        #: The drives as the per-sample functions take them, shape (DRIVE_ROWS, n).
        self.drive_array = drives.as_array()
        self._rhs = (self.drive_array, float(drives.friction_smoothing), bool(drives.viscous_only),
                     bool(self._motor_side))
        #: The plant's options as :func:`plant_derivative` takes them: ``(eps, viscous_only, motor_side, any_flex)``.
        self.options = self._rhs[1:] + (self.any_flexible,)

    def transmission_torque(self, q, v, theta, w) -> np.ndarray:
        """``tau_J = k (θ - q) + d (θ̇ - q̇)`` on flexible joints (0 elsewhere), shape (n,), N·m."""
        arr = self.drive_array
        return np.array([transmission_torque_j(arr, j, q, v, theta, w) if self.flexible[j] else 0.0
                         for j in range(self.n)])

    def derivative(self, x: np.ndarray, tau: np.ndarray, tau_d: np.ndarray, out: np.ndarray) -> None:
        """The derivative of the packed state ``x`` (shape (STATE_ROWS, n), rows ``q, v, theta, w``, as in
        :mod:`.integrate`) into ``out`` (same shape), with the torque ``tau`` held and the disturbance
        ``tau_d`` (N·m, shape (n,)): :func:`plant_derivative` on Pinocchio's forward dynamics. Without
        flexible joints the rows ``theta, w`` of ``out`` are not written."""
        plant_derivative(_pinocchio_forward, self.robot, self.options, self.drive_array, tau, tau_d, x[Q], x[V],
                         x[THETA], x[W], np.empty(self.n), out[Q], out[V], out[THETA], out[W])

    def accelerations(self, q: np.ndarray, v: np.ndarray, theta: np.ndarray, w: np.ndarray, tau: np.ndarray,
                      tau_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link and motor accelerations (:meth:`derivative`).

        Parameters
        ----------
        q, v : ndarray, shape (n,)
            Link angles (rad) and velocities (rad/s).
        theta, w : ndarray, shape (n,)
            Motor angles and velocities, link side (ignored on rigid joints).
        tau : ndarray, shape (n,), N·m
            Applied joint torque.
        tau_d : ndarray, shape (n,), N·m
            External disturbance torque on the links.

        Returns
        -------
        a : ndarray, shape (n,), rad/s²
        alpha : ndarray, shape (n,), rad/s² (equals ``a`` on rigid joints)
        """
        x = np.array([q, v, theta, w], dtype=float)
        k = np.empty_like(x)
        self.derivative(x, np.asarray(tau, dtype=float), np.asarray(tau_d, dtype=float), k)
        return (k[V], k[V]) if not self.any_flexible else (k[V], k[W])

    def sensor_torque(self, q, v, theta, w, tau, a) -> np.ndarray:
        """What a joint torque sensor between drive and link reads, shape (n,), N·m.

        Flexible joints: ``tau_J``. Rigid joints: the torque the drive passes to the
        link, ``tau - B_m q̈`` less the motor-side friction.
        """
        out = np.empty(self.n)
        joint_sensor_torque(*self._rhs, q, v, theta, w, tau, a, out)
        return out

    def fastest_rate(self, q: np.ndarray) -> float:
        """An estimate of the fastest local rate of the dynamics at ``q`` (1/s).

        Flexible joints: the largest root magnitude of ``M s² + d s + k`` with the
        reduced inertia ``M = B_m D_jj / (B_m + D_jj)``. Friction: the smooth sign's
        slope ``F_v + (F_c + F_s)/ε`` over the inertia it acts on.
        """
        d = self.drives
        Dd = np.diag(mass_matrix(self.robot, q))
        rate = 0.0
        for j in range(self.n):
            slope = d.viscous[j] + (d.coulomb[j] + d.stribeck[j]) / d.friction_smoothing
            if self.flexible[j]:
                bm = d.rotor_inertia[j]
                m = bm * Dd[j] / (bm + Dd[j])
                roots = np.roots([m, d.damping[j], d.stiffness[j]])
                rate = max(rate, float(np.max(np.abs(roots))))
                inertia = bm if self._motor_side else Dd[j]
            else:
                inertia = Dd[j]
            rate = max(rate, slope / inertia)
        return rate


#: RK4 steps are chosen so that ``fastest_rate · step <= AUTO_STEP_TARGET``.
AUTO_STEP_TARGET = 0.2
#: The most RK4 steps per controller sample, explicit (``[simulation] substeps``) or ``"auto"``.
MAX_SUBSTEPS = 1000
#: ``"auto"`` on a rigid arm keeps 1 s of free motion within this of the exact solution, rad.
AUTO_FREE_MOTION_TOLERANCE = 1e-6
#: The free-motion check runs only when the rate rule gives at most this many steps,
AUTO_PILOT_MAX_SUBSTEPS = 4
#: and over at most this many samples (1 s at 1 ms; shorter for finer sample times).
AUTO_PILOT_MAX_SAMPLES = 1000


def _free_motion_rate_bound(plant: Plant, q0: np.ndarray, v0: np.ndarray) -> float:
    """A generous bound on the local rate (1/s) of a rigid arm's free motion from ``(q0, v0)``.

    Energy bounds the speed: ``½ vᵀ D v <= E_k0 + 2 m g R`` (``m`` the total mass, ``R`` the largest
    distance of a centre of mass from joint 1: no centre of mass can drop more than ``2R``), so
    ``|v| <= sqrt(2 E / λ)`` with ``λ`` half the smallest eigenvalue of ``D(q0)``. The Coriolis
    rate is of the order of that speed, the gravity rate ``sqrt(m g R / λ)``, the viscous rate
    ``max F_v / λ``; the largest of the three is returned.
    """
    import pinocchio as pin

    model = plant.robot.model
    data = model.createData()
    lam = 0.5 * float(np.linalg.eigvalsh(mass_matrix(plant.robot, q0)).min())
    if not lam > 0:
        return math.inf
    pin.forwardKinematics(model, data, q0)
    base = data.oMi[1].translation
    mass = sum(model.inertias[i].mass for i in range(1, model.njoints))
    reach = max(float(np.linalg.norm(data.oMi[i].act(model.inertias[i].lever) - base))
                for i in range(1, model.njoints))
    g = float(np.linalg.norm(model.gravity.linear))
    kinetic = 0.5 * float(v0 @ mass_matrix(plant.robot, q0) @ v0)
    speed = math.sqrt(2.0 * (kinetic + 2.0 * mass * g * reach) / lam)
    return max(speed, math.sqrt(mass * g * reach / lam), float(np.max(plant.drives.viscous, initial=0.0)) / lam)


def _free_motion_substeps(plant: Plant, q0: np.ndarray, v0: np.ndarray, h: float, steps: int) -> int:
    """RK4 steps per sample that keep ``steps`` samples of free motion (no torque, no disturbance)
    within :data:`AUTO_FREE_MOTION_TOLERANCE`: the error of ``s`` steps is estimated from the run
    with ``2s`` (Richardson, RK4's error ``∝ step⁴``) and ``s`` raised to meet the tolerance with a
    factor 2 to spare. The pilot stops early where the free motion leaves 100 rad/s."""
    from ..signals import ConstantDisturbance
    from .simulate import rk4_interval

    n = plant.n
    zero = np.zeros(n)
    still = ConstantDisturbance(zero)
    s = 1
    for _ in range(3):
        runs = []
        for m in (s, 2 * s):
            q, v = np.array(q0, dtype=float), np.array(v0, dtype=float)
            qs = []
            for k in range(steps):
                q, v = rk4_interval(plant, q, v, zero, still, k * h, h, m)[:2]
                if not (np.all(np.isfinite(v)) and np.abs(v).max() <= 100.0):
                    break
                qs.append(q)
            runs.append(np.array(qs))
        rows = min(len(runs[0]), len(runs[1]))
        if rows == 0:
            return 2 * s
        err = 16.0 / 15.0 * float(np.abs(runs[0][:rows] - runs[1][:rows]).max())
        if err <= AUTO_FREE_MOTION_TOLERANCE / 2:
            return s
        need = int(math.ceil(s * (2 * err / AUTO_FREE_MOTION_TOLERANCE) ** 0.25))
        if need <= 2 * s:
            return need
        s = need
    return s


def auto_substeps(plant: Plant, q0: np.ndarray, sample_time: float, v0: np.ndarray | None = None,
                  duration: float = 1.0) -> int:
    """RK4 steps per controller sample for ``plant``: 1 for a rigid, heavy, lightly damped arm.

    Two rules, the larger wins:

    * stability: ``ceil(fastest_rate · h / AUTO_STEP_TARGET)``, the rate being
      :meth:`Plant.fastest_rate` at ``q0`` (transmissions, friction);
    * accuracy, on a rigid arm without Coulomb/Stribeck friction whose first rule gives at
      most :data:`AUTO_PILOT_MAX_SUBSTEPS`: enough steps that the first
      ``min(duration, 1 s, 1000 samples)`` of free motion from ``(q0, v0)`` stays within
      :data:`AUTO_FREE_MOTION_TOLERANCE` rad of the exact solution (a pilot integration with
      twice the steps measures the error; gravity, Coriolis forces, the coupled inertia and the
      viscous friction are all in it). The pilot is skipped where an energy bound on the motion's
      rate already keeps RK4's estimated error 4x below the tolerance (the paper arm).

    Parameters
    ----------
    plant : Plant
    q0 : ndarray, shape (n,), rad
    sample_time : float, s
    v0 : ndarray, shape (n,), rad/s, optional
        Initial velocity (default zero).
    duration : float, s
        The run's length (the pilot covers at most 1 s of it).

    Raises
    ------
    InputError
        The rule asks for more than :data:`MAX_SUBSTEPS` steps (the message names the rate and what to change).
    """
    from ..errors import InputError

    q0 = np.asarray(q0, dtype=float)
    h = float(sample_time)
    with np.errstate(all="ignore"):
        try:
            rate = plant.fastest_rate(q0)
        except np.linalg.LinAlgError:  # a transmission's s² + d s + k overflowed (e.g. k = d = 1e308)
            rate = math.inf
    need = rate * h / AUTO_STEP_TARGET
    if not need <= MAX_SUBSTEPS:  # also nan and inf (extreme friction or smoothing values)
        raise InputError(
            f"simulation.substeps: \"auto\" needs {need:.3g} RK4 steps per sample (the plant's fastest rate "
            f"{rate:.3g} 1/s from robot.joints stiffness, friction and friction_smoothing, at sample_time {h:g} s), "
            f"more than the limit {MAX_SUBSTEPS}: lower sample_time, or soften the stiffness or friction "
            f"(raise friction_smoothing)")
    substeps = max(1, int(math.ceil(need)))
    d = plant.drives
    if not plant.any_flexible and d._viscous_only and substeps <= AUTO_PILOT_MAX_SUBSTEPS:
        v = np.zeros(plant.n) if v0 is None else np.asarray(v0, dtype=float)
        steps = max(1, min(AUTO_PILOT_MAX_SAMPLES, int(round(min(duration, 1.0) / h))))
        # The plant is constant: its pilots are kept on it (every controller of a scenario shares one).
        # RK4's error over ``steps`` samples is about steps·(rate·h/s)⁵/120 of the motion (measured within
        # a factor 2.3 on the Z1 arm): where even the energy bound on the rate keeps that 4x below the
        # tolerance, the pilot integration is skipped (the paper arm, with its drives' inertia).
        bound = _free_motion_rate_bound(plant, q0, v)
        if not steps * (bound * h / substeps) ** 5 / 120.0 <= AUTO_FREE_MOTION_TOLERANCE / 4:
            # The plant is constant: its pilots are kept on it (every controller of a scenario shares one).
            cache = plant.__dict__.setdefault("_auto_substeps_pilots", {})
            key = (q0.tobytes(), v.tobytes(), h, steps)
            if key not in cache:
                cache[key] = _free_motion_substeps(plant, q0, v, h, steps)
            substeps = max(substeps, min(MAX_SUBSTEPS, cache[key]))
    return substeps
