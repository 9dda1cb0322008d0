"""The PID search behind the PIDs of issue 10's test-arm scenarios (docs/test-arms.md).

A two-parameter family of PIDs scaled by the nominal model, per joint ``j``::

    kp_j = D_jj(q0) w² + F_v,j w,   ki_j = r w kp_j,   kd_j = 2 D_jj(q0) w

(``D(q0)`` the rigid-equivalent arm's mass matrix at the initial configuration, ``F_v`` the
viscous friction; the ``F_v w`` term gives the bandwidth ``w`` to a joint whose friction
dominates its inertia, as the xArm7's last joint). Each ``(w, r)`` of the grid runs the
scenario's case on the compiled engine, optionally with the PID output clipped to the URDF
effort limits; the criterion is the sum over joints of ``rms_error``, diverged runs excluded.
Prints one line per run and the best. Usage:

    python docs/studies/test_arm_pid_search.py tests/data/scenarios/ur10_sine.toml [--limits]
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from ladrc.analysis import compute_metrics
from ladrc.compiled import BatchCase, simulate_batch
from ladrc.controllers import PID
from ladrc.scenario import build, load_scenario

W = (10, 20, 30, 50, 65, 80, 100, 110, 120, 150, 200, 300)  # rad/s
R = (0.0, 0.1, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--limits", action="store_true", help="clip the PID output to the URDF effort limits")
    args = ap.parse_args()
    setup = build(load_scenario(args.scenario))
    sc = setup.scenario
    model = setup.robot.model
    D = np.diag(pin.crba(model, model.createData(), setup.q0)).copy()
    F = setup.plant.drives.viscous.copy()
    limit = setup.robot.effort_limit if args.limits else None
    grid = [(w, r) for w in W for r in R]
    cases = []
    for w, r in grid:
        kp = D * w * w + F * w
        pid = PID(sc.sample_time, kp, r * w * kp, 2 * D * w, torque_limit=limit)
        cases.append(BatchCase(setup.plant, pid, setup.reference, setup.disturbance, setup.q0, setup.v0,
                               sc.duration, sc.sample_time, name=f"w{w}-r{r}", reference_kind=sc.reference.kind,
                               sensor=setup.sensor, substeps=sc.simulation.substeps))
    best = None
    for (w, r), res in zip(grid, simulate_batch(cases, workers=1)):
        if res.diverged is not None:
            print(f"w = {w:5} r = {r:4}: diverged at t = {res.diverged_time:.3f} s")
            continue
        e = np.asarray(compute_metrics(res).rms_error)
        peak = np.abs(res.tau).max(axis=0)
        print(f"w = {w:5} r = {r:4}: sum rms_error {e.sum():.5f} rad, per joint {np.round(e, 5).tolist()}, "
              f"max |tau| {np.round(peak, 1).tolist()} N·m")
        if best is None or e.sum() < best[0]:
            best = (e.sum(), w, r)
    print(f"D_jj(q0) = {D.tolist()}  F_v = {F.tolist()}")
    if best is not None:
        print(f"best: w = {best[1]}, r = {best[2]}: sum rms_error {best[0]:.5f} rad")


if __name__ == "__main__":
    main()
