"""Which measurement keeps paper-experiment's flexible joints stable, and how fast the blend removes
the static error (used in docs/paper-arm.md and docs/scenarios.md).

Two estimates, printed as Markdown tables:

1. **Linearization, one joint at a time.** Joint ``j`` as the two-mass model of the plant
   (:mod:`ladrc.simulation.plant`) around a configuration ``q*``,

       J q̈ = k (θ − q) + d (θ̇ − q̇) − g (q − q*)
       B_m θ̈ = u − k (θ − q) − d (θ̇ − q̇) − F_v θ̇

   with ``J = D_jj(q*)`` of the bare links, ``g = ∂G_j/∂q_j`` (gravity's stiffness), ``B_m`` the
   reflected rotor inertia, ``F_v`` the viscous friction (motor side); Coulomb/Stribeck friction,
   the other joints (coupling), torque and rate limits, quantization and noise are left out. The
   input is held over each sample (exact ZOH at ``h``), each channel is read one sample late
   (``delay_samples = 1``), the sensor's low-pass is ``p(k) = p(k-1) + a (d(k) − p(k-1))`` and the
   controller is the linear LADRC of :mod:`ladrc.analysis.linear` (``ẑ(k) = A_c ẑ(k-1) + L y(k)``,
   ``u(k) = -(K/b0) ẑ(k)``) with the scenario's gains and ``b0``. Reported: the spectral radius ρ
   of the closed loop (stable iff ρ < 1), the largest ``wf`` that keeps it stable, and the time
   constant ``-h / ln|λ|`` of the slowest pole (how fast the static error goes).
   This is not ``ladrc analyze``: the coupled-loop linearization with flexible joints is being
   written in another branch; this script is the stand-in, and says so.
2. **Brute force.** The full simulation (coupled arm, friction, limits, encoders, noise) started
   at rest at the targets with relaxed transmissions, so gravity deflects each link by
   ``-G_j/k`` at once; the reference holds the targets. Reported: the final link error with each
   measure, and the decay rate of the error fitted to ``|q − q_ref|`` between 0.2 and 1.2 s.

Usage:

    python docs/studies/dual_feedback.py
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from ladrc.analysis.linear import joint_loop_model
from ladrc.robot import gravity_torque, mass_matrix
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup

BASE = builtin_text("paper-experiment")
MODES = ("motor", "link", "motor+link", "motor+torque")


def joint_model(setup, j: int, qstar: np.ndarray):
    """Continuous two-mass matrices (A, B) of joint ``j`` around ``qstar``, state [q, q̇, θ, θ̇]."""
    plant = setup.plant
    d = plant.drives
    J = mass_matrix(plant.robot, qstar)[j, j]
    e = np.zeros(plant.n)
    e[j] = 1e-6
    g = (gravity_torque(plant.robot, qstar + e)[j] - gravity_torque(plant.robot, qstar - e)[j]) / 2e-6
    k, dd, Bm, fv = d.stiffness[j], d.damping[j], d.rotor_inertia[j], d.viscous[j]
    A = np.array([[0, 1, 0, 0],
                  [-(k + g) / J, -dd / J, k / J, dd / J],
                  [0, 0, 0, 1],
                  [k / Bm, dd / Bm, -k / Bm, -(dd + fv) / Bm]], dtype=float)
    B = np.array([0, 0, 0, 1 / Bm], dtype=float)
    return A, B, k, dd


def closed_loop(setup, j: int, qstar: np.ndarray, mode: str, wf: float) -> np.ndarray:
    """The sampled closed loop's transition matrix: state [x (4), delayed readings (2), p (1), ẑ(k-1) (3)]."""
    sc = setup.scenario
    h = sc.sample_time
    spec = sc.controllers["LADRC"]
    ctrl = setup.make_controller("LADRC")
    wc, wo, b0 = float(ctrl.wc[j]), float(ctrl.wo[j]), float(ctrl.b0[j])
    lm = joint_loop_model(wc, wo, float(spec.xi), b0, h)
    A, B, k, dd = joint_model(setup, j, qstar)
    M = expm(np.block([[A, B[:, None]], [np.zeros((1, 5))]]) * h)
    Ad, Bd = M[:4, :4], M[:4, 4]
    # channels read from x: fast (θ, or q for "link"), second (q, or tau_J = k(θ−q) + d(θ̇−q̇))
    fast = np.array([1.0, 0, 0, 0]) if mode == "link" else np.array([0, 0, 1.0, 0])
    second = (np.array([1.0, 0, 0, 0]) if mode == "motor+link"
              else np.array([-k, -dd, k, dd]) if mode == "motor+torque" else np.zeros(4))
    a = -math.expm1(-wf * h) if "+" in mode else 0.0
    N = 10
    X, M0, M1, P, Z = slice(0, 4), 4, 5, 6, slice(7, 10)
    # this sample's readings are the stored ones (one sample of delay)
    m0 = np.zeros(N)
    m0[M0] = 1.0
    m1 = np.zeros(N)
    m1[M1] = 1.0
    if mode == "motor+link":
        dvec = m1 - m0
    elif mode == "motor+torque":
        dvec = -m1 / k
    else:
        dvec = np.zeros(N)
    pold = np.zeros(N)
    pold[P] = 1.0
    p = (1 - a) * pold + a * dvec  # the low-pass after this sample
    y = m0 + (p if "+" in mode else 0.0)
    u = np.zeros(N)
    u[Z] = lm.C_c[0]
    u = u + lm.D_c[0, 0] * y
    T = np.zeros((N, N))
    T[X, X] = Ad
    T[X] += np.outer(Bd, u)
    T[M0, X] = fast
    T[M1, X] = second
    if "+" in mode:  # (the one-channel modes have no low-pass: its row stays 0)
        T[P] = p
    T[Z, Z] = lm.A_c
    T[Z] += np.outer(lm.B_c[:, 0], y)
    return T


def radius(T: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(T))))


def slowest_time_constant(T: np.ndarray, h: float) -> float:
    lam = np.abs(np.linalg.eigvals(T))
    return -h / math.log(float(np.max(lam)))


def largest_stable_wf(setup, j: int, qstar: np.ndarray, mode: str) -> float:
    """Bisection in log wf for the first unstable wf above 0.01 rad/s (inf if stable up to 1e4)."""
    lo, hi = 0.01, 1e4
    if radius(closed_loop(setup, j, qstar, mode, lo)) >= 1:
        return 0.0
    if radius(closed_loop(setup, j, qstar, mode, hi)) < 1:
        return math.inf
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if radius(closed_loop(setup, j, qstar, mode, mid)) < 1 else (lo, mid)
    return lo


def _brute_force(measure: str) -> tuple[np.ndarray, np.ndarray]:
    text = re.sub(r"^(wf|torque_resolution|torque_noise_std) = .*\n", "", BASE, flags=re.M)
    extra = {"motor+link": "\nwf = 5.0",
             "motor+torque": "\nwf = 5.0\ntorque_resolution = 0.01\ntorque_noise_std = 0.05"}
    text = re.sub(r"^measure = .*$", f'measure = "{measure}"' + extra.get(measure, ""), text, flags=re.M)
    text = re.sub(r"^ramp_time = .*\n", "", text, flags=re.M)
    text = re.sub(r"^duration = .*$", "duration = 3.0", text, flags=re.M)
    text = text.replace("[initial]\nq = 0.0", "[initial]\nq = [1.6, 0.9, -1.5, 1.0, 0.6, -1.2]")
    r = run_setup(build(load_scenario_text(text, "hold", Path.cwd())))["LADRC"]
    if r.diverged:
        return np.full(6, np.nan), np.full(6, np.nan)
    e = np.abs(r.q - r.q_ref)
    final = e[r.t > 2.7].mean(axis=0)
    win = (r.t >= 0.2) & (r.t <= 1.2)
    # fitted only where the sag is well above the noise (joints 1 and 5 turn about the vertical: no sag)
    rate = np.array([-np.polyfit(r.t[win], np.log(np.maximum(e[win, j], 1e-12)), 1)[0]
                     if e[win, j][0] > 1e-4 else np.nan for j in range(6)])
    return final, rate


def main() -> None:
    setup = build(load_scenario_text(BASE, "paper-experiment", Path.cwd()))
    h = setup.scenario.sample_time
    starts = {"q0 = 0": np.zeros(6), "q = targets": np.array([1.6, 0.9, -1.5, 1.0, 0.6, -1.2])}
    f = lambda a, p=3: "[" + ", ".join("inf" if np.isinf(x) else "—" if np.isnan(x) else f"{x:.{p}g}"  # noqa: E731
                                      for x in a) + "]"
    print("Linearization (per joint, see the docstring): spectral radius ρ of the sampled loop\n")
    print("| measure | wf (rad/s) | ρ at q = 0, joints 1-6 | ρ at the targets | slowest time constant at q = 0 (s) |")
    print("|---|---|---|---|---|")
    for mode, wf in (("motor", 0), ("link", 0), ("motor+link", 1.0), ("motor+link", 5.0), ("motor+link", 20.0),
                     ("motor+link", 50.0), ("motor+torque", 5.0)):
        rows = [[radius(closed_loop(setup, j, q, mode, wf)) for j in range(6)] for q in starts.values()]
        tcs = [slowest_time_constant(closed_loop(setup, j, starts["q0 = 0"], mode, wf), h)
               if rows[0][j] < 1 else math.inf for j in range(6)]
        print(f"| {mode} | {wf if wf else '—'} | {f(rows[0], 6)} | {f(rows[1], 6)} | {f(tcs)} |", flush=True)
    print("\nLargest stable wf (rad/s), per joint, at q = 0 and at the targets\n")
    print("| measure | at q = 0 | at the targets |")
    print("|---|---|---|")
    for mode in ("motor+link", "motor+torque"):
        print(f"| {mode} | {f([largest_stable_wf(setup, j, starts['q0 = 0'], mode) for j in range(6)])} | "
              f"{f([largest_stable_wf(setup, j, starts['q = targets'], mode) for j in range(6)])} |", flush=True)
    print("\nBrute force (full simulation, held at the targets from a relaxed start, wf = 5 rad/s)\n")
    print("| measure | final \\|q − q_ref\\| (rad) | fitted decay rate 0.2–1.2 s (1/s) |")
    print("|---|---|---|")
    for mode in MODES:
        final, rate = _brute_force(mode)
        print(f"| {mode} | {f(final, 2)} | {f(rate, 2) if '+' in mode else '—'} |", flush=True)


if __name__ == "__main__":
    main()
