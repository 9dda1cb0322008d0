"""How closely the compiled engine reproduces the Pinocchio path, on whole runs.

    python benchmarks/equivalence.py

For each scenario and controller: the largest difference over the run of the joint
angles (rad) and of the torques (relative to the largest torque), compiled engine
against ``ladrc.simulation.simulate_reference``. The numbers quoted in ``docs/performance.md``.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_engines import DATA, arm_scenario  # noqa: E402


def compare(setup, duration=None):
    from ladrc.compiled import setup_cases, simulate_batch
    from ladrc.simulation import simulate_reference as simulate  # the reference engine (Python loop, Pinocchio)

    cases = setup_cases(setup)
    if duration is not None:
        cases = [replace(c, duration=duration) for c in cases]
    compiled = simulate_batch(cases)
    for c, rc in zip(cases, compiled):
        rp = simulate(c.plant, setup.make_controller(c.name), c.reference, c.disturbance, c.q0, c.v0, c.duration,
                      c.sample_time, name=c.name, reference_kind=c.reference_kind, sensor=c.sensor,
                      substeps=c.substeps, max_speed=c.max_speed, on_divergence="return", engine="pinocchio")
        assert rp.q.shape == rc.q.shape and rp.diverged == rc.diverged
        dq = float(np.abs(rp.q - rc.q).max())
        dtau = float(np.abs(rp.tau - rc.tau).max() / max(1.0, np.abs(rp.tau).max()))
        extra = ""
        if rp.theta is not None:
            extra = f"  |d theta| {np.abs(rp.theta - rc.theta).max():.1e} rad"
        print(f"  {setup.scenario.name:<22} {c.name:<12} {c.duration:5.1f} s  substeps {rp.substeps}  "
              f"max |dq| {dq:.1e} rad  max |dtau|/max|tau| {dtau:.1e}{extra}")


def main() -> int:
    from ladrc.scenario import build, load_scenario

    print("compiled engine vs Pinocchio path, whole runs")
    compare(build(load_scenario("paper-tracking")))
    compare(build(load_scenario("paper-disturbance")))
    compare(build(load_scenario("paper-experiment")), duration=5.0)
    for urdf in (DATA / "ur5_like.urdf", DATA / "arm7.urdf", DATA / "chain12.urdf"):
        compare(arm_scenario(urdf))
    return 0


if __name__ == "__main__":
    sys.exit(main())
