"""Figure and report text for a robustness study (:mod:`ladrc.studies.robustness`)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from ..studies.robustness import RobustnessStudy

#: Axis label and x scale of each varied parameter.
PARAMETER_LABELS = {
    "payload_mass": ("payload at the tool point (kg)", "linear"),
    "friction_scale": ("friction (× nominal)", "linear"),
    "stiffness": ("joint stiffness (N·m/rad)", "log"),
}

FIGURE_NAME = "robustness.png"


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
        One panel per parameter, log y with plain-number ticks. An infinite stiffness (the
        rigid nominal plant) has no place on a stiffness axis: it is drawn as a dotted
        horizontal line per controller, labelled "rigid". Diverged runs are red crosses on the
        top edge of their panel.
    """
    params = study.parameters
    if axes is None:
        fig = Figure(figsize=(4.4 * len(params), 4.0), layout="constrained")
        axes = fig.subplots(1, len(params), squeeze=False, sharey=True)[0]
    else:
        fig = axes[0].figure
    for ax, param in zip(axes, params):
        label, scale = PARAMETER_LABELS.get(param, (param, "linear"))
        diverged_x = []
        for c, marker in zip(study.controllers, "osd^v"):
            values, errs = study.series(param, c)
            finite = np.isfinite(values)
            ok = np.isfinite(errs) & finite
            line, = ax.plot(values[ok], errs[ok], marker=marker, label=c)
            for e in errs[~finite & np.isfinite(errs)]:
                ax.axhline(e, color=line.get_color(), linestyle=":", linewidth=1.2)
                ax.annotate(f"{c}, rigid", xy=(1.0, e), xycoords=("axes fraction", "data"), xytext=(-3, 3),
                            textcoords="offset points", ha="right", va="bottom", fontsize=7.5,
                            color=line.get_color())
            diverged_x += [(float(xx), c) for xx in values[finite & ~np.isfinite(errs)]]
        ax.set_xscale(scale)
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis)
        if scale == "log":
            ax.xaxis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 3.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.0e}".replace("e+0", "e")))
            ax.xaxis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)))
            ax.xaxis.set_minor_formatter(NullFormatter())
        top = ax.get_ylim()[1]
        for xx, c in diverged_x:
            ax.plot([xx], [top], marker="x", color="red", markersize=10, clip_on=False)
        if diverged_x:
            ax.text(0.02, 0.97, "× diverged: " + ", ".join(sorted({c for _, c in diverged_x})),
                    transform=ax.transAxes, va="top", fontsize=8, color="red")
        ax.set_xlabel(label)
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
    axes[0].set_ylabel("Σ rms_error over joints (rad, log)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), fontsize="small")
    fig.suptitle(f"Robustness at the paper's gains: {study.scenario}, {study.duration:g} s runs"
                 + (", drives with effort and rate limits" if study.limits else ""))
    return fig


def _plain_log_ticks(axis) -> None:
    """Ticks of a log axis at 1, 2, 5 × 10^k, written as plain numbers (0.2, 0.5, 1, 2, 5)."""
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_locator(LogLocator(base=10.0, subs=(3.0, 4.0, 6.0, 7.0, 8.0, 9.0)))
    axis.set_minor_formatter(NullFormatter())


def relative_sensitivity(study: RobustnessStudy, parameter: str, controller: str) -> float | None:
    """Summed rms_error at the last value of ``parameter`` over the one at its first value.

    ``None`` when either run diverged. For the default study's payload, the error with 5 kg
    over the error without payload.
    """
    _, errs = study.series(parameter, controller)
    if errs.size < 2 or not (np.isfinite(errs[0]) and np.isfinite(errs[-1])) or errs[0] <= 0:
        return None
    return float(errs[-1] / errs[0])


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
        label, _ = PARAMETER_LABELS.get(param, (param, "linear"))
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
    lines += _sensitivity_paragraph(study)
    return lines


def _sensitivity_paragraph(study: RobustnessStudy) -> list[str]:
    """Relative sensitivity of each controller to the payload, and the b/b0 mismatch the payload causes."""
    from ..robot.dynamics import inverse_inertia_diagonal
    from ..scenario import build, load_scenario
    from .paper import fmt

    if "payload_mass" not in study.parameters:
        return []
    values, _ = study.series("payload_mass", study.controllers[0])
    ratios = {c: relative_sensitivity(study, "payload_mass", c) for c in study.controllers}
    known = {c: r for c, r in ratios.items() if r is not None}
    if len(known) < 1:
        return []
    parts = []
    for c, r in known.items():
        _, errs = study.series("payload_mass", c)
        parts.append(f"{c}'s summed rms_error grows ×{r:.2f} ({fmt(float(errs[0]))} → {fmt(float(errs[-1]))} rad)")
    lines = ["### Relative sensitivity to the payload", "",
             f"From {fmt(float(values[0]))} to {fmt(float(values[-1]))} kg at the tool point, " + "; ".join(parts) + "."]
    if len(known) >= 2:
        most = max(known, key=known.get)
        least = min(known, key=known.get)
        e_most = study.series("payload_mass", most)[1][-1]
        e_least = study.series("payload_mass", least)[1][0]
        lines[-1] += (f" Relative to its own nominal error, {most} is the more sensitive; in absolute terms "
                      f"{most} with {fmt(float(values[-1]))} kg ({fmt(float(e_most))} rad) is "
                      + (f"still {fmt(float(e_least / e_most))} times below {least} without payload."
                         if e_most < e_least else f"above {least} without payload ({fmt(float(e_least))} rad)."))
    try:
        setup = build(load_scenario(study.scenario))
    except Exception:  # a study of a scenario file that moved: the paragraph goes without the b/b0 numbers
        setup = None
    ladrcs = [c for c in study.controllers if setup is not None and c in setup.b0]
    if ladrcs:
        b0 = setup.b0[ladrcs[0]]
        heavy = setup.robot.replace(payload_mass=float(values[-1]))
        ratio = inverse_inertia_diagonal(heavy, setup.q0) / b0
        lines[-1] += (f" The payload changes what LADRC's fixed `b0` assumes: at the initial configuration "
                      f"the true input gain `b = [D(q)⁻¹]_jj` with {fmt(float(values[-1]))} kg is "
                      f"[{', '.join(f'{x:.3f}' for x in ratio)}] × `b0`. The LESO absorbs `(b − b0)·u` into its "
                      "estimate of the total disturbance, but the loop's effective gain changes with `b/b0`, and "
                      "the paper's law, whose error is mostly lag behind the moving reference (see the tracking "
                      "comparison: the feed-forward law removes most of it), feels that. PID's error is large "
                      "already at these gains (see its gravity note), so the same payload adds less to it in "
                      "relative terms.")
    return lines + [""]
