"""Linear analysis of the sampled LADRC loop, one joint at a time (``ladrc analyze``).

The model is the standard LADRC analysis model: joint ``j`` as the double integrator
``q̈ = b u`` with ``b = r·b0`` (``r`` the true-to-nominal gain ratio ``b/b0``), its input
held over each sample (zero-order hold, exact discretization at ``h``) and its angle
sampled without delay, in closed loop with the controller of
:meth:`ladrc.controllers.LADRC.update` written as a linear discrete system from the
measured angle ``y`` to the torque ``u`` (limits ignored; the reference does not change
the loop). With ``ẑ(k)`` the observer state after the update at sample ``k``,
``K = [K_p, K_d, 1]``, ``G = [h²/2, h, 0]ᵀ`` and ``Φ, L`` as in :mod:`ladrc.controllers.ladrc`:

    ẑ(k) = A_c ẑ(k-1) + L y(k),    A_c = (I - L C)(Φ - G K)
    u(k) = -(K / b0) ẑ(k)

so the controller's state is ``w(k) = ẑ(k-1)``, with ``C_c = -(K/b0) A_c`` and
``D_c = -(K/b0) L``. The closed loop has five states (plant ``q, q̇``; controller ``w``).

With ``b = b0`` the estimation error obeys ``e(k) = (I - L C) Φ e(k-1)`` and the loop is
block-triangular in ``(x, e)``: its poles are exactly the observer's triple
``β = exp(-ω_o h)`` and the *control pair*, the eigenvalues of ``A_p - G_p [K_p, K_d]``
(the sampled plant under the continuous PD gains). The pair has
``trace = 2 - 2ξω_c h - (ω_c h)²/2`` and ``det = 1 - 2ξω_c h + (ω_c h)²/2``: it matches the
mapped double pole ``exp(-ω_c h)`` only to first order in ``ω_c h`` and, the double root
being split by the second-order mismatch, lies at ``≈ -ω_c (1 ± 0.7 √(ω_c h))`` in ``s``.

The quantities reported per joint:

- ``observer_poles`` (3) and ``closed_loop_poles`` (5, at ``b = b0``), ``control_poles`` (2);
- ``b_ratio_range``: the connected range of ``r = b/b0`` containing 1 over which the sampled
  closed loop is stable (spectral radius < 1). Search: a log grid of
  ``points_per_decade`` points from 1 outwards to ``[1e-3, 1e3]`` brackets the first
  unstable ratio on each side, then bisection in ``log r`` to relative width ``1e-9``. A bound
  equal to a search limit means "stable at least that far". Scaling ``b`` scales the loop
  broken at the plant input, so the two bounds are that loop's lower and upper gain margins;
- ``gain_margin_db``: ``20 log10`` of the bound closest to 1 (python-control's convention:
  negative means the loop goes unstable when its gain *drops* by that much);
- ``phase_margin_deg`` and ``crossover_rad_s``: of the loop ``L(z) = -C(z) P(z)`` broken at the
  plant input, from its exact frequency response (gain crossover refined by Brent's method);
- ``noise_gain_nyquist``: ``|C(-1)|``, the controller's gain from measured angle to torque at
  ``z = -1`` (N·m/rad): a measurement ripple of amplitude ``δ`` at the Nyquist frequency
  gives torque ripple ``|C(-1)|·δ``.

Which controllers: those whose type declares its LESO loop
(:attr:`~ladrc.controllers.declaration.ControllerType.leso_loop`, :func:`leso_loop_names`: LADRC's, any
``model``; the model terms are not in ``q̈ = b u``). Every type has the coupled analysis
(:mod:`.coupled`), probed from its step.

Everything is computed with numpy and scipy on the exact matrices. The test suite checks the
margins, poles and Nyquist gain against python-control (``control.stability_margins``,
``control.ss``), which :func:`loop_transfer` feeds; python-control's own margin routine is not
used here because its polynomial method is ill-conditioned for poles clustered at ``z = 1`` (it
warns and falls back to interpolating a sampled response) and it costs about a second per joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..controllers import bandwidth_pd_gains, leso_gains, leso_matrices
from ..errors import InputError

#: Search limits and grid of :func:`stable_b_ratio_range`.
B_RATIO_SEARCH = (1e-3, 1e3)
POINTS_PER_DECADE = 100
B_RATIO_RTOL = 1e-9


@dataclass(frozen=True)
class JointLoopModel:
    """State-space matrices of one joint's sampled LADRC loop at ``b = b0``.

    Attributes
    ----------
    sample_time : float, s
    wc, wo, xi, b0 : float
        The joint's gains (rad/s, rad/s, 1, 1/(kg·m²)).
    A_p, B_p, C_p : ndarray, shapes (2, 2), (2, 1), (1, 2)
        ZOH plant ``q̈ = b0 u``, state ``[q, q̇]``, output ``q``.
    A_c, B_c, C_c, D_c : ndarray, shapes (3, 3), (3, 1), (1, 3), (1, 1)
        Controller from ``y`` (rad) to ``u`` (N·m), state ``ẑ(k-1)``.
    observer_matrix : ndarray, shape (3, 3)
        ``(I - L C) Φ``, the estimation error's transition matrix.
    control_matrix : ndarray, shape (2, 2)
        ``A_p - G_p [K_p, K_d]``: the plant under the PD law with exact estimates.
    K : ndarray, shape (3,)
        ``[K_p, K_d, 1]``: the commanded acceleration is ``u0 − ẑ3 = −K ẑ`` (constant reference).
    """

    sample_time: float
    wc: float
    wo: float
    xi: float
    b0: float
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray
    observer_matrix: np.ndarray
    control_matrix: np.ndarray
    K: np.ndarray


def joint_loop_model(wc: float, wo: float, xi: float, b0: float, sample_time: float,
                     pd_gains: str = "paper") -> JointLoopModel:
    """The linear sampled loop of one LADRC joint (see the module docstring).

    Parameters
    ----------
    wc, wo : float, rad/s
        Closed-loop and observer bandwidths.
    xi : float
        Damping ratio.
    b0 : float, 1/(kg·m²)
        Nominal input gain (the plant model uses ``b = b0``; scale with ``ratio`` below).
    sample_time : float, s
    pd_gains : {"paper", "exact"}
        How the PD gains follow from ``wc, xi`` (:func:`ladrc.controllers.bandwidth_pd_gains`).
    """
    h = float(sample_time)
    if not (h > 0 and math.isfinite(h)):
        raise InputError(f"sample_time: must be > 0, got {sample_time!r}")
    for name, value in (("wc", wc), ("wo", wo), ("xi", xi), ("b0", b0)):
        if not (value > 0 and math.isfinite(value)):
            raise InputError(f"{name}: must be > 0, got {value!r}")
    L = leso_gains(np.array([wo], dtype=float), h)[:, 0]
    Phi, G = leso_matrices(1.0, h)  # the LESO's own (Φ, Γ); Γ at unit gain: G, the input of a = b0 u
    kp, kd = bandwidth_pd_gains(np.array([wc], dtype=float), np.array([xi], dtype=float), h, pd_gains)
    K = np.array([kp[0], kd[0], 1.0])
    C = np.array([1.0, 0.0, 0.0])
    F = np.eye(3) - np.outer(L, C)
    A_c = F @ (Phi - np.outer(G, K))
    A_p = Phi[:2, :2].copy()
    G_p = G[:2]
    return JointLoopModel(
        sample_time=h, wc=float(wc), wo=float(wo), xi=float(xi), b0=float(b0),
        A_p=A_p, B_p=(b0 * G_p)[:, None], C_p=np.array([[1.0, 0.0]]),
        A_c=A_c, B_c=L[:, None], C_c=(-(K / b0) @ A_c)[None, :], D_c=np.array([[-(K / b0) @ L]]),
        observer_matrix=F @ Phi, control_matrix=A_p - np.outer(G_p, K[:2]), K=K)


def closed_loop_matrix(model: JointLoopModel, ratio: float = 1.0) -> np.ndarray:
    """Transition matrix of the closed loop with ``b = ratio·b0``, shape (5, 5), state ``[q, q̇, ẑ(k-1)]``."""
    B = ratio * model.B_p
    return np.block([[model.A_p + B @ model.D_c @ model.C_p, B @ model.C_c],
                     [model.B_c @ model.C_p, model.A_c]])


def spectral_radius(model: JointLoopModel, ratio: float = 1.0) -> float:
    """Largest closed-loop pole magnitude at ``b = ratio·b0`` (< 1: stable)."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(model, ratio)))))


def stable_b_ratio_range(model: JointLoopModel, limits: tuple[float, float] = B_RATIO_SEARCH,
                         points_per_decade: int = POINTS_PER_DECADE,
                         rtol: float = B_RATIO_RTOL) -> tuple[float, float] | None:
    """The connected range of ``b/b0`` containing 1 over which the sampled loop is stable.

    Parameters
    ----------
    model : JointLoopModel
    limits : (float, float)
        Search range; a bound equal to a limit means "stable at least that far".
    points_per_decade : int
        Density of the bracketing grid (an unstable window narrower than one grid step,
        a factor ``10**(1/points_per_decade)``, could be stepped over).
    rtol : float
        Relative width of the final bisection bracket.

    Returns
    -------
    (low, high) or None
        ``None`` when the loop is unstable at ``b = b0``.
    """
    if spectral_radius(model, 1.0) >= 1.0:
        return None

    def bound(direction: int, limit: float) -> float:
        step = 10.0 ** (direction / points_per_decade)
        good = 1.0
        while True:
            trial = good * step
            if (trial - limit) * direction >= 0:
                trial = limit
            if spectral_radius(model, trial) >= 1.0:
                bad = trial
                break
            if trial == limit:
                return limit
            good = trial
        while abs(math.log(bad / good)) > rtol:
            mid = math.sqrt(good * bad)
            if spectral_radius(model, mid) < 1.0:
                good = mid
            else:
                bad = mid
        return good

    return bound(-1, limits[0]), bound(+1, limits[1])


def _ss_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``C (zI - A)^{-1} B + D`` of a SISO system at each ``z`` (batched solves)."""
    z = np.asarray(z, dtype=complex)
    flat = z.reshape(-1)
    M = flat[:, None, None] * np.eye(A.shape[0]) - A
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (flat.size, *B.shape)))
    return ((C @ x)[:, 0, 0] + D[0, 0]).reshape(z.shape)


def controller_response(model: JointLoopModel, z: complex | np.ndarray) -> complex | np.ndarray:
    """The controller's transfer ``C(z)`` from measured angle to torque (N·m/rad) at ``z``."""
    out = _ss_response(model.A_c, model.B_c, model.C_c, model.D_c, np.asarray(z))
    return out[()] if out.ndim == 0 else out


def loop_frequency_response(model: JointLoopModel, omega: np.ndarray) -> np.ndarray:
    """``L(e^{jωh}) = -C(z) P(z)``, the loop broken at the plant input, for ``omega`` (rad/s).

    Returns
    -------
    ndarray, complex, shape like ``omega``
    """
    z = np.exp(1j * np.asarray(omega, dtype=float) * model.sample_time)
    P = _ss_response(model.A_p, model.B_p, model.C_p, np.zeros((1, 1)), z)
    return -controller_response(model, z) * P


def loop_transfer(model: JointLoopModel):
    """The same loop as a python-control discrete ``StateSpace`` ``K(z) P(z)`` with ``u = -K(z) y``
    (``dt = sample_time``), for use with python-control (which must be installed)."""
    import control

    h = model.sample_time
    P = control.ss(model.A_p, model.B_p, model.C_p, np.zeros((1, 1)), dt=h)
    K = control.ss(model.A_c, model.B_c, -model.C_c, -model.D_c, dt=h)
    return K * P


def frequency_grid(model: JointLoopModel, points: int = 2000) -> np.ndarray:
    """Log-spaced frequencies (rad/s) from ``wc/1000`` to just below Nyquist ``π/h``."""
    nyquist = math.pi / model.sample_time
    return np.logspace(math.log10(model.wc / 1000.0), math.log10(nyquist * (1 - 1e-9)), points)


def phase_margin(model: JointLoopModel) -> tuple[float, float]:
    """Phase margin (deg) and gain-crossover frequency (rad/s) of the loop broken at the plant input.

    Every crossing of ``|L| = 1`` on :func:`frequency_grid` is refined by Brent's method on the
    exact response; of several crossovers the one with the smallest ``|margin|`` is returned
    (python-control's convention). ``(inf, nan)`` when ``|L|`` never crosses 1 below Nyquist.
    """
    from scipy.optimize import brentq

    omega = frequency_grid(model)
    logmag = lambda w: float(np.log(np.abs(loop_frequency_response(model, np.array([w]))[0])))  # noqa: E731
    g = np.log(np.abs(loop_frequency_response(model, omega)))
    best = (math.inf, math.nan)
    for k in np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0):
        w = brentq(logmag, omega[k], omega[k + 1], xtol=1e-12, rtol=1e-13)
        pm = math.degrees(float(np.angle(loop_frequency_response(model, np.array([w]))[0]))) + 180.0
        pm = (pm + 180.0) % 360.0 - 180.0
        if abs(pm) < abs(best[0]):
            best = (pm, w)
    return best


def _sorted_poles(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real, -np.abs(p)))]


@dataclass(frozen=True)
class JointAnalysis:
    """The linear read-out of one LADRC joint (see the module docstring for each quantity).

    Attributes
    ----------
    joint : int
        1-based joint index.
    wc, wo, xi, b0, sample_time : float
    observer_poles : ndarray, shape (3,), complex
    closed_loop_poles : ndarray, shape (5,), complex
        At ``b = b0``: the observer's three and the control pair.
    control_poles : ndarray, shape (2,), complex
    b_ratio_range : (float, float) or None
    gain_margin_db, phase_margin_deg, crossover_rad_s : float
    noise_gain_nyquist : float, N·m/rad
    """

    joint: int
    wc: float
    wo: float
    xi: float
    b0: float
    sample_time: float
    observer_poles: np.ndarray
    closed_loop_poles: np.ndarray
    control_poles: np.ndarray
    b_ratio_range: tuple[float, float] | None
    gain_margin_db: float
    phase_margin_deg: float
    crossover_rad_s: float
    noise_gain_nyquist: float

    def to_dict(self) -> dict:
        """The JSON entry of this joint (``b_ratio_range`` ``[null, null]`` when unstable at ``b0``)."""
        pairs = lambda p: [[float(z.real), float(z.imag)] for z in p]  # noqa: E731
        num = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
        return {"observer_poles": pairs(self.observer_poles), "closed_loop_poles": pairs(self.closed_loop_poles),
                "b_ratio_range": [None, None] if self.b_ratio_range is None else list(self.b_ratio_range),
                "gain_margin_db": num(self.gain_margin_db), "phase_margin_deg": num(self.phase_margin_deg),
                "crossover_rad_s": num(self.crossover_rad_s), "noise_gain_nyquist": num(self.noise_gain_nyquist)}


def analyze_joint(wc: float, wo: float, xi: float, b0: float, sample_time: float, joint: int = 1,
                  pd_gains: str = "paper") -> JointAnalysis:
    """Poles, stable ``b/b0`` range, margins and Nyquist noise gain of one LADRC joint."""
    m = joint_loop_model(wc, wo, xi, b0, sample_time, pd_gains)
    rng = stable_b_ratio_range(m)
    if rng is None:
        gm_db = math.nan
    else:
        low, high = rng
        gm_db = 20 * math.log10(high if math.log(high) <= -math.log(low) else low)
    pm, wgc = phase_margin(m)
    return JointAnalysis(
        joint=joint, wc=m.wc, wo=m.wo, xi=m.xi, b0=m.b0, sample_time=m.sample_time,
        observer_poles=_sorted_poles(np.linalg.eigvals(m.observer_matrix)),
        closed_loop_poles=_sorted_poles(np.linalg.eigvals(closed_loop_matrix(m))),
        control_poles=_sorted_poles(np.linalg.eigvals(m.control_matrix)),
        b_ratio_range=rng, gain_margin_db=gm_db, phase_margin_deg=pm, crossover_rad_s=wgc,
        noise_gain_nyquist=float(abs(controller_response(m, -1.0))))


def analyze_joints(controller) -> tuple[JointAnalysis, ...]:
    """:func:`analyze_joint` for every joint of a controller whose type declares its LESO loop
    (:attr:`~ladrc.controllers.declaration.ControllerType.leso_loop`: the bandwidths, damping, ``b0`` and PD
    design it reads)."""
    from ..controllers.registry import controller_type

    entry = controller_type(controller)
    if entry is None or entry.leso_loop is None:
        raise InputError(f"analyze: a {type(controller).__name__} controller is not a single-joint LESO loop "
                         f"(its type declares no leso_loop)")
    wc, wo, xi, b0, pd_gains = entry.leso_loop(controller)
    return tuple(analyze_joint(wc[j], wo[j], xi[j], b0[j], controller.sample_time, joint=j + 1, pd_gains=pd_gains)
                 for j in range(controller.n))


@dataclass(frozen=True)
class LoopAnalysis:
    """The linear analysis of one LADRC controller of a scenario.

    Attributes
    ----------
    scenario : str
    controller : str
    sample_time : float, s
    joints : tuple of JointAnalysis
    arm_b_ratio : ndarray, shape (n, 2) or None
        Smallest and largest ``[D(q)^{-1}]_jj / b0_j`` of the rigid-equivalent arm over the
        scenario's reference trajectory (and ``q0``): how far the joint's own gain moves.
        Coupling between joints and flexible transmissions are not in it.
    limited : bool
        The controller has actuator limits (the linear analysis ignores them).
    """

    scenario: str
    controller: str
    sample_time: float
    joints: tuple[JointAnalysis, ...]
    arm_b_ratio: np.ndarray | None = None
    limited: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict:
        """``{"joints": [JointAnalysis.to_dict(), ...]}``, one entry per joint in order."""
        return {"joints": [j.to_dict() for j in self.joints]}

    def table(self) -> str:
        """The read-out as a fixed-width text table."""
        h = self.sample_time

        def poles(p: np.ndarray) -> str:
            if np.ptp(np.abs(p)) < 1e-4 * np.abs(p).max() and np.abs(p.imag).max() < 1e-4:
                return f"{np.abs(p).mean():.5f} x{p.size}"
            return ", ".join(f"{z.real:.5f}" if abs(z.imag) < 1e-12 else f"{z.real:.5f}{z.imag:+.5f}j" for z in p)

        def as_s(p: np.ndarray) -> str:
            s = np.log(p.astype(complex)) / h
            return ", ".join(f"{z.real:.1f}" if abs(z.imag) < 1e-9 else f"{z.real:.1f}{z.imag:+.1f}j" for z in s)

        def rng(r) -> str:
            if r is None:
                return "unstable"
            lo = f"<={r[0]:.3g}" if r[0] <= B_RATIO_SEARCH[0] else f"{r[0]:.3g}"
            hi = f">={r[1]:.3g}" if r[1] >= B_RATIO_SEARCH[1] else f"{r[1]:.3g}"
            return f"{lo} - {hi}"

        heads = ["joint", "wc", "wo", "b0", "observer poles", "control pair (z)", "pair as s [rad/s]",
                 "stable b/b0", "arm b/b0", "GM [dB]", "PM [deg]", "wgc [rad/s]", "|C(-1)| [N m/rad]"]
        rows = []
        for i, j in enumerate(self.joints):
            arm = "-" if self.arm_b_ratio is None else f"{self.arm_b_ratio[i, 0]:.3g} - {self.arm_b_ratio[i, 1]:.3g}"
            rows.append([str(j.joint), f"{j.wc:g}", f"{j.wo:g}", f"{j.b0:.4g}", poles(j.observer_poles),
                         poles(j.control_poles), as_s(j.control_poles), rng(j.b_ratio_range), arm,
                         f"{j.gain_margin_db:.2f}", f"{j.phase_margin_deg:.1f}", f"{j.crossover_rad_s:.1f}",
                         f"{j.noise_gain_nyquist:.4g}"])
        widths = [max(len(hd), *(len(r[c]) for r in rows)) for c, hd in enumerate(heads)]
        line = lambda cells: "  ".join(c.rjust(w) if k in (0, 1, 2) else c.ljust(w)  # noqa: E731
                                       for k, (c, w) in enumerate(zip(cells, widths))).rstrip()
        out = [f"{self.controller} of {self.scenario}: sampled single-joint loops q'' = b u "
               f"(ZOH, h = {h:g} s, b = (b/b0) b0, exact sampling, no delay"
               + (", limits ignored)" if self.limited else ")"),
               line(heads)]
        out += [line(r) for r in rows]
        out += list(self.notes)
        return "\n".join(out)


def _arm_b_ratio(setup, b0: np.ndarray, samples: int = 201) -> np.ndarray | None:
    from ..robot.dynamics import inverse_inertia_diagonal

    sc = setup.scenario
    try:
        qs = [setup.q0] + [setup.reference.evaluate(t)[0] for t in np.linspace(0.0, sc.duration, samples)]
        b = np.array([inverse_inertia_diagonal(setup.robot, q) for q in qs]) / b0
    except Exception:  # pragma: no cover - a reference the model cannot evaluate: leave the column out
        return None
    return np.column_stack([b.min(axis=0), b.max(axis=0)])


def leso_loop_names(setup) -> list[str]:
    """Names of the scenario's controllers whose type declares its single-joint LESO loop
    (:attr:`~ladrc.controllers.declaration.ControllerType.leso_loop`; LADRC's), in scenario order."""
    from ..controllers.registry import type_of_spec

    return [name for name, spec in setup.scenario.controllers.items() if type_of_spec(spec).leso_loop is not None]


def analyze_setup(setup, name: str | None = None) -> LoopAnalysis:
    """The single-joint analysis of controller ``name`` of a built scenario (a type that declares its
    LESO loop, :func:`leso_loop_names`).

    Parameters
    ----------
    setup : Setup
    name : str, optional
        Default: the first of :func:`leso_loop_names`.

    Raises
    ------
    InputError
        No such controller in the scenario, an unknown name, or one of another type (a PID).
    """
    from ..controllers.registry import controller_types, label

    sc = setup.scenario
    loops = leso_loop_names(setup)
    kinds = ", ".join(t.label for t in controller_types() if t.leso_loop is not None)
    if name is None:
        if not loops:
            raise InputError(f"analyze: scenario {sc.name!r} has no {kinds} controller "
                             f"(controllers: {', '.join(sc.controllers)})")
        name = loops[0]
    if name not in sc.controllers:
        raise InputError(f"--controller: no controller named {name!r} in scenario {sc.name!r} "
                         f"(available: {', '.join(sc.controllers)})")
    if name not in loops:
        raise InputError(f"--controller: {name!r} is a {label(sc.controllers[name].type)} controller; the "
                         f"single-joint analysis covers {kinds} controllers ({', '.join(loops) or 'none in this scenario'})")
    ctrl = setup.make_controller(name)
    joints = analyze_joints(ctrl)
    notes = []
    if ctrl.limits is not None:
        notes.append("Actuator limits are not in the linear model: the figures hold while no limit is active.")
    sampling = setup.sampling  # the run's h and delay
    sampling.check_controller(ctrl, f"controllers.{name}")
    delay, h = sampling.delay_samples, sampling.sample_time
    if delay:
        lost = ", ".join(f"{math.degrees(j.crossover_rad_s * delay * h):.1f}" for j in joints)
        notes.append(f"The scenario's sensor delay ({delay} sample{'s' if delay > 1 else ''}) is not in the model; "
                     f"at each joint's "
                     f"crossover it costs [{lost}] deg of phase margin.")
    return LoopAnalysis(sc.name, name, h, joints, _arm_b_ratio(setup, ctrl.b0),
                        ctrl.limits is not None, tuple(notes))


def plot_bode(analysis: LoopAnalysis, axes=None):
    """Bode plot of each joint's loop broken at the plant input, up to Nyquist.

    Parameters
    ----------
    analysis : LoopAnalysis
    axes : (Axes, Axes), optional
        Magnitude and phase axes; default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if axes is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, 6.5), layout="constrained")
        ax_mag, ax_ph = fig.subplots(2, 1, sharex=True)
    else:
        ax_mag, ax_ph = axes
        fig = ax_mag.figure
    for j in analysis.joints:
        m = joint_loop_model(j.wc, j.wo, j.xi, j.b0, j.sample_time)
        omega = frequency_grid(m, 800)
        resp = loop_frequency_response(m, omega)
        label = f"joint {j.joint} (wc {j.wc:g})"
        line, = ax_mag.semilogx(omega, 20 * np.log10(np.abs(resp)), label=label)
        phase = np.degrees(np.unwrap(np.angle(resp)))
        phase -= 360.0 * np.ceil(phase[0] / 360.0)  # low-frequency phase in (-360, 0]: -270 for 1/s^3
        ax_ph.semilogx(omega, phase, color=line.get_color())
        if math.isfinite(j.crossover_rad_s):
            ax_mag.plot([j.crossover_rad_s], [0.0], "o", color=line.get_color(), ms=4)
            ax_ph.plot([j.crossover_rad_s], [-180 + j.phase_margin_deg], "o", color=line.get_color(), ms=4)
    nyq = math.pi / analysis.sample_time
    for ax in (ax_mag, ax_ph):
        ax.axvline(nyq, color="0.5", lw=0.8, ls=":")
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.axhline(0.0, color="k", lw=0.8)
    ax_mag.set_ylim(bottom=max(ax_mag.get_ylim()[0], -150.0))
    ax_ph.axhline(-180.0, color="k", lw=0.8)
    ax_mag.set_ylabel("|L| [dB]")
    ax_ph.set_ylabel("phase of L [deg]")
    ax_ph.set_xlabel("frequency [rad/s]  (dotted: Nyquist)")
    ax_mag.set_title(f"{analysis.controller} of {analysis.scenario}: loop broken at the plant input "
                     f"(dots: gain crossover)")
    ax_mag.legend(fontsize=8, ncol=2)
    return fig


def plot_stability_range(analysis: LoopAnalysis, ax=None, ratios: np.ndarray | None = None):
    """Closed-loop spectral radius against ``b/b0`` for each joint, with the stable ranges.

    Parameters
    ----------
    analysis : LoopAnalysis
    ax : Axes, optional
    ratios : ndarray, optional
        ``b/b0`` values to draw (default 400 log-spaced from 0.01 to 100).

    Returns
    -------
    matplotlib.figure.Figure
    """
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, 4.5), layout="constrained")
        ax = fig.subplots()
    else:
        fig = ax.figure
    ratios = np.logspace(-2, 2, 400) if ratios is None else np.asarray(ratios, dtype=float)
    for i, j in enumerate(analysis.joints):
        m = joint_loop_model(j.wc, j.wo, j.xi, j.b0, j.sample_time)
        rho = np.array([spectral_radius(m, r) for r in ratios])
        line, = ax.semilogx(ratios, rho, label=f"joint {j.joint} (wc {j.wc:g})")
        if j.b_ratio_range is not None:
            ax.plot(j.b_ratio_range, [1.0, 1.0], "o", color=line.get_color(), ms=5)
        if analysis.arm_b_ratio is not None:
            lo, hi = analysis.arm_b_ratio[i]
            ax.plot([lo, hi], [0.9 - 0.01 * i] * 2, color=line.get_color(), lw=4, solid_capstyle="butt")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axvline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_ylim(0.8, 1.1)
    ax.set_xlabel("b / b0 (true over nominal input gain)")
    ax.set_ylabel("closed-loop spectral radius")
    ax.set_title(f"{analysis.controller} of {analysis.scenario}: stable below 1 (dots: the bounds); "
                 "bars: the arm's b/b0 along the reference", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    return fig
