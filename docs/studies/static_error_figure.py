"""The link error of paper-experiment with the motor encoder alone and with dual feedback, on a log
scale (``docs/figures/experiment_static_error.png``, shown in the README and docs/paper-arm.md). Usage:

    python docs/studies/static_error_figure.py [OUT.png]
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ladrc.scenario import build, builtin_text, load_scenario_text, run_setup  # noqa: E402

BASE = builtin_text("paper-experiment")
MOTOR = re.sub(r"^wf = .*\n", "", BASE, flags=re.M).replace('measure = "motor+link"', 'measure = "motor"')


def main(out: Path) -> None:
    runs = {'measure = "motor" (motor encoder alone)': MOTOR,
            'measure = "motor+link", wf = 5 rad/s (built in)': BASE}
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.2), sharex=True, sharey=True, layout="constrained")
    for (label, text), color in zip(runs.items(), ("tab:orange", "tab:blue")):
        r = run_setup(build(load_scenario_text(text, "experiment", Path.cwd())))["LADRC"]
        e = np.abs(r.q - r.q_ref[-1])
        for j, ax in enumerate(axes.flat):
            ax.semilogy(r.t, np.maximum(e[:, j], 1e-9), color=color, lw=1.0, label=label)
    for j, ax in enumerate(axes.flat):
        ax.axhline(1e-4, color="k", ls=":", lw=1.0, label="1e-4 rad")
        ax.set_title(f"joint {j + 1}", fontsize=10)
        ax.set_ylim(1e-7, 3.0)
        ax.grid(True, which="major", alpha=0.3)
        if j >= 3:
            ax.set_xlabel("time t (s)")
        if j % 3 == 0:
            ax.set_ylabel("|q − q_target| (rad)")
    h, lab = axes.flat[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncol=3, fontsize=9)
    fig.suptitle("paper-experiment: link error to the final target (the 5 s move, then the hold)")
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/figures/experiment_static_error.png"))
