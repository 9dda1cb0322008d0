"""Which assumptions the paper-experiment scenario's results depend on.

Runs the built-in ``paper-experiment`` (flexible joints, friction, torque limits, the motor encoder
blended with the link encoder, a 5 s minimum-jerk move) and variants that undo one assumption at a time, and prints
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


def _measure(text: str, sensors: str) -> str:
    """``text`` with its ``measure`` line (and the blend's keys) replaced by ``sensors``."""
    text = re.sub(r"^(wf|torque_resolution|torque_noise_std) = .*\n", "", text, flags=re.M)
    return re.sub(r"^measure = .*$", lambda _: sensors, text, flags=re.M)


def _variant(edit: str) -> str:
    text = BASE
    if edit == "motor":
        text = _measure(text, 'measure = "motor"')
    elif edit == "torque":
        text = _measure(text, 'measure = "motor+torque"\nwf = 5.0\ntorque_resolution = 0.01\ntorque_noise_std = 0.05')
    elif edit == "wf20":
        text = text.replace("wf = 5.0", "wf = 20.0")
    elif edit == "wf50":
        text = text.replace("wf = 5.0", "wf = 50.0")
    elif edit == "link":
        text = _measure(text, 'measure = "link"')
    elif edit == "step":
        text = re.sub(r"^ramp_time = .*$", "", text, flags=re.M)
    elif edit == "rigid":
        text = _measure(re.sub(r"^(stiffness|damping) = .*$", "", text, flags=re.M), 'measure = "link"')
    return text


VARIANTS = {
    "as built in (flexible, motor + link encoder, wf = 5 rad/s, 5 s move)": "",
    "motor encoder alone (the built-in before dual feedback)": "motor",
    "motor encoder + joint torque sensor, wf = 5 rad/s": "torque",
    "motor + link encoder, wf = 20 rad/s": "wf20",
    "motor + link encoder, wf = 50 rad/s": "wf50",
    "link encoder alone": "link",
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
