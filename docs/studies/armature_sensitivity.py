"""How the paper's LADRC gains fare on the paper arm as the reflected rotor inertia changes.

Runs the three paper scenarios with the drive's motor-side inertia scaled, and prints a
Markdown table (used in docs/paper-arm.md). Usage:

    python docs/studies/armature_sensitivity.py
"""

from __future__ import annotations

import numpy as np

from pathlib import Path

from ladrc.analysis import compute_metrics
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup

GEAR = 160.0
MOTOR_INERTIA = [0.0, 2e-5, 4e-5, 8e-5, 1.2e-4, 2e-4, 4e-4]


def main() -> None:
    print("| armature N²·J_m (kg·m²) | tracking: LADRC Σ rms_error (rad) | disturbance: max steady_state_error (rad) "
          "| experiment: max steady_state_error (rad) |")
    print("|---|---|---|---|")
    for jm in MOTOR_INERTIA:
        cells = []
        for name in ("paper-tracking", "paper-disturbance", "paper-experiment"):
            text = builtin_text(name).replace("motor_inertia = 2e-4", f"motor_inertia = {jm!r}")
            setup = build(load_scenario_text(text, name, Path.cwd()))
            res = run_setup(setup, controllers=["LADRC"])["LADRC"]
            if res.diverged:
                cells.append(f"diverged at t = {res.t[-1]:.2f} s")
                continue
            m = compute_metrics(res)
            cells.append(f"{m.rms_error.sum():.3f}" if name == "paper-tracking"
                         else f"{np.max(m.steady_state_error):.1e}")
        print(f"| {GEAR**2 * jm:.3g} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
