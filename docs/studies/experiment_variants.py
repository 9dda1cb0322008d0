"""Which assumptions the paper-experiment scenario's results depend on.

Runs the built-in ``paper-experiment`` (flexible joints, friction, torque limits, motor-side
feedback, a 5 s minimum-jerk move) and variants that undo one assumption at a time, and prints
a Markdown table (used in docs/paper-arm.md). Usage:

    python docs/studies/experiment_variants.py
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ladrc.analysis import compute_metrics
from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup

BASE = builtin_text("paper-experiment")


def _variant(edit: str) -> str:
    text = BASE
    if edit == "link":
        text = text.replace('measure = "motor"', 'measure = "link"')
    elif edit == "step":
        text = re.sub(r"^ramp_time = .*$", "", text, flags=re.M)
    elif edit == "rigid":
        text = re.sub(r"^(stiffness|damping) = .*$", "", text, flags=re.M).replace('measure = "motor"',
                                                                                  'measure = "link"')
    return text


VARIANTS = {
    "as built in (flexible, motor encoder, 5 s move)": "",
    "link encoder instead of motor encoder": "link",
    "raw step instead of the 5 s move": "step",
    "rigid joints (link encoder)": "rigid",
}


def main() -> None:
    print("| variant | settling time (s) | overshoot (%) | static error (rad) | max \\|tau\\| (N·m) |")
    print("|---|---|---|---|---|")
    for label, edit in VARIANTS.items():
        setup = build(load_scenario_text(_variant(edit), label, Path.cwd()))
        r = run_setup(setup)["LADRC"]
        if r.diverged:
            print(f"| {label} | {r.diverged} | | | |", flush=True)
            continue
        m = compute_metrics(r)
        f = lambda a, p: "[" + ", ".join("—" if not np.isfinite(x) else f"{x:.{p}g}" for x in a) + "]"  # noqa: E731
        print(f"| {label} | {f(m.settling_time, 3)} | {f(m.overshoot_pct, 2)} | {f(m.steady_state_error, 2)} "
              f"| {f(m.max_torque, 3)} |", flush=True)


if __name__ == "__main__":
    main()
