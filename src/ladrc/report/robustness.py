"""Figure and report text for a robustness study (:mod:`ladrc.studies.robustness`)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from ..studies.robustness import RobustnessStudy

_LABELS = {
    "payload_mass": ("payload at the tool point (kg)", "linear"),
    "friction_scale": ("friction (× nominal)", "linear"),
    "stiffness": ("joint stiffness (N·m/rad)", "log"),
}

FIGURE_NAME = "robustness.png"


def _plot_x(parameter: str, values: np.ndarray) -> tuple[np.ndarray, float | None]:
    """x positions; an infinite stiffness (rigid) is drawn one decade right of the stiffest finite one."""
    x = values.astype(float).copy()
    rigid_at = None
    if parameter == "stiffness" and np.isinf(x).any():
        finite = x[np.isfinite(x)]
        rigid_at = (finite.max() * 10.0) if finite.size else 1.0
        x[np.isinf(x)] = rigid_at
    return x, rigid_at


def plot_robustness(study: RobustnessStudy, axes=None) -> Figure:
    """Summed rms_error of each controller against each plant change.

    Parameters
    ----------
    study : RobustnessStudy
    axes : sequence of matplotlib Axes, optional
        One per varied parameter.

    Returns
    -------
    Figure
        Diverged runs are drawn as red crosses on the top edge of their panel.
    """
    params = study.parameters
    if axes is None:
        fig = Figure(figsize=(4.2 * len(params), 3.8), layout="constrained")
        axes = fig.subplots(1, len(params), squeeze=False)[0]
    else:
        fig = axes[0].figure
    for ax, param in zip(axes, params):
        label, scale = _LABELS.get(param, (param, "linear"))
        ymax = 0.0
        diverged_x = []
        for c, marker in zip(study.controllers, "osd^v"):
            values, errs = study.series(param, c)
            x, rigid_at = _plot_x(param, values)
            ok = np.isfinite(errs)
            ax.plot(x[ok], errs[ok], marker=marker, label=c)
            if ok.any():
                ymax = max(ymax, float(errs[ok].max()))
            diverged_x += [(float(xx), c) for xx in x[~ok]]
        ax.set_xscale(scale)
        ax.set_yscale("log")
        top = ax.get_ylim()[1]
        for xx, c in diverged_x:
            ax.plot([xx], [top], marker="x", color="red", markersize=10, clip_on=False)
        if diverged_x:
            ax.text(0.02, 0.97, "× diverged: " + ", ".join(sorted({c for _, c in diverged_x})),
                    transform=ax.transAxes, va="top", fontsize=8, color="red")
        if param == "stiffness":
            _, rigid_at = _plot_x(param, study.series(param, study.controllers[0])[0])
            if rigid_at is not None:
                ticks = [t for t in ax.get_xticks() if t < rigid_at / 3.0 and t > 0]
                ax.set_xticks(ticks + [rigid_at], [f"{t:.0e}" for t in ticks] + ["rigid"])
        ax.set_xlabel(label)
        ax.set_ylabel("Σ rms_error over joints (rad)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"Robustness at the paper's gains: {study.scenario}, {study.duration:g} s runs"
                 + (", drives with effort and rate limits" if study.limits else ""))
    return fig


def robustness_markdown(study: RobustnessStudy) -> list[str]:
    """A report section: one table per varied parameter (summed rms_error, or the divergence)."""
    from .paper import fmt

    lines = ["## Robustness to plant changes", "",
             f"The controllers of `{study.scenario}` keep their nominal design (gains and nominal `b0`) while the "
             f"simulated plant changes; each run lasts {study.duration:g} s"
             + (" and the drives have the URDF's effort limits and a torque-rate limit" if study.limits else "")
             + ". Values are the sum over the joints of rms_error (rad).", "",
             f"![{FIGURE_NAME}]({FIGURE_NAME})", ""]
    for param in study.parameters:
        label, _ = _LABELS.get(param, (param, "linear"))
        pts = [p for p in study.points if p.parameter == param]
        lines += [f"### {label}", "", "| value | " + " | ".join(study.controllers) + " |",
                  "|---|" + "---|" * len(study.controllers)]
        for p in pts:
            val = "rigid" if (param == "stiffness" and math.isinf(p.value)) else fmt(p.value)
            cells = [fmt(p.rms_error_sum[c]) if p.diverged[c] is None else f"diverged ({p.diverged[c].split(': ', 1)[-1]})"
                     for c in study.controllers]
            lines.append(f"| {val} | " + " | ".join(cells) + " |")
        lines.append("")
        for c in study.controllers:
            _, errs = study.series(param, c)
            ok = errs[np.isfinite(errs)]
            if ok.size >= 2:
                lines.append(f"- {c}: from {fmt(float(ok.min()))} to {fmt(float(ok.max()))} rad "
                             f"(worst/best {fmt(float(ok.max() / ok.min()))}) over the values that did not diverge.")
        lines.append("")
    return lines
