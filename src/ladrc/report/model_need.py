"""Figure and report text of the bare-arm model study (:mod:`ladrc.studies.model_need`).

Every statement is computed from the study's runs.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..simulation.result import time_text
from ..studies.model_need import DECENTRALIZED, MODEL_AWARE, ModelCase, ModelStudy

FIGURE_NAME = "model_need.png"

#: What each controller of ``paper-tracking-bare`` knows of the arm, for the tables.
LAWS = {"LADRC": "none (the paper's law)", "LADRC-G": "gravity + viscous friction",
        "LADRC-ID": "inverse dynamics", "LADRC-ID-FF": "inverse dynamics, feed-forward",
        "PID": "none (PID, the scenario's hand-set gains)"}


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def _outcome(c: ModelCase) -> str:
    if c.diverged_time is not None:
        return f"diverges at t = {time_text(c.diverged_time)} s, joint {c.diverged_joint}"
    worst = int(np.argmax(c.rms_error))
    return f"Σ rms_error {_fmt(c.total)} rad (worst joint {worst + 1}: {_fmt(c.rms_error[worst])})"


def _payload_costs_ff_more(study: ModelStudy) -> bool:
    pay = [v for v in study.variants if v.startswith("payload")]
    if not pay or "LADRC-ID-FF" not in MODEL_AWARE or "LADRC-ID" not in MODEL_AWARE:
        return False
    return study.case("LADRC-ID-FF").total < study.case("LADRC-ID").total and (
        study.ratio("LADRC-ID-FF", pay[0]) > study.ratio("LADRC-ID", pay[0]))


def plot_model_need(study: ModelStudy, axes=None) -> Figure:
    """Two panels: the tracking error of each law on the nominal bare arm, and the model-aware laws'
    Σ rms_error under each model error.

    Parameters
    ----------
    study : ModelStudy
    axes : sequence of two matplotlib Axes, optional

    Returns
    -------
    Figure
        (a) ``max_j |q_ref,j − q_j|`` against time, log y, one line per nominal run (and the decentralized
        laws with ``b0 = "scheduled"``); a red cross where a run diverged. (b) Σ rms_error of each
        model-aware controller per variant (bars), its nominal value dotted.
    """
    if axes is None:
        fig = Figure(figsize=(11.0, 4.2), layout="constrained")
        axes = fig.subplots(1, 2)
    else:
        fig = axes[0].figure
    ax = axes[0]
    shown = [c for c in study.cases if c.variant == "nominal"] + [
        c for c in study.cases if c.variant == "b0 scheduled"]
    for c in shown:
        r = c.result
        if r.t.size == 0:
            continue
        err = np.max(np.abs(r.q_ref - r.q), axis=1)
        label = c.controller + (" (b0 scheduled)" if c.variant == "b0 scheduled" else "")
        line, = ax.plot(r.t, np.maximum(err, 1e-6), linewidth=1.0, label=label,
                        linestyle="--" if c.variant == "b0 scheduled" else "-")
        if c.diverged_time is not None:
            ax.plot([r.t[-1]], [max(err[-1], 1e-6)], marker="x", color="red", markersize=9)
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max over joints of |q_ref − q| (rad, log)")
    ax.set_title("(a) the three laws on the bare links (× diverged)", fontsize=10)
    ax.grid(True, which="major", alpha=0.35)
    ax.legend(fontsize=7.5, loc="center right", ncols=2)
    ax = axes[1]
    variants = [v for v in study.variants if v not in ("nominal", "b0 scheduled")]
    width = 0.8 / max(len(MODEL_AWARE), 1)
    x = np.arange(len(variants) + 1)
    for i, name in enumerate(MODEL_AWARE):
        totals = [study.case(name).total] + [study.case(name, v).total for v in variants]
        bars = ax.bar(x + (i - (len(MODEL_AWARE) - 1) / 2) * width, totals, width, label=name)
        ax.axhline(totals[0], color=bars.patches[0].get_facecolor(), linestyle=":", linewidth=1.0)
        for xx, t in zip(x, totals):
            ax.annotate(_fmt(t), (xx + (i - (len(MODEL_AWARE) - 1) / 2) * width, t), ha="center", va="bottom",
                        fontsize=7)
    ax.set_xticks(x, ["nominal", *(v.replace(" ", "\n", 1) for v in variants)], fontsize=8)
    ax.set_ylabel("Σ rms_error over joints (rad)")
    ax.set_title("(b) the model-aware laws with a wrong model", fontsize=10)
    ax.grid(True, axis="y", alpha=0.35)
    ax.set_ylim(0.0, 1.2 * ax.get_ylim()[1])
    ax.legend(fontsize=8, loc="upper left", ncols=len(MODEL_AWARE))
    fig.suptitle(f"Beyond the paper: {study.scenario}, {study.duration:g} s, the paper's gains", fontsize=11)
    return fig


def model_need_markdown(study: ModelStudy) -> list[str]:
    """The report section of the study (markdown lines), with its figure."""
    nom = {c.controller: c for c in study.cases if c.variant == "nominal"}
    sched = {c.controller: c for c in study.cases if c.variant == "b0 scheduled"}
    lines = ["## Beyond the paper: the bare Table-1 links", "",
             f"`{study.scenario}`: the paper's tracking case on the Table-1 links without drive inertia, "
             f"{study.duration:g} s, the paper's gains (`wc = [70, 15, 10, 10, 10, 10]`, `wo = 5 wc`) for every "
             "LADRC; only what the controller knows of the arm changes (`model`, `docs/controllers.md`). "
             "The controller's model is the rigid-body arm of `[robot]` with its viscous friction, without "
             "the payload.", ""]
    failed = [c for c in (*nom.values(), *sched.values()) if c.diverged_time is not None]
    tracked = [nom[n] for n in MODEL_AWARE if n in nom and nom[n].diverged_time is None]
    if failed:
        lines += ["**The decentralized law fails on the bare links:** " + "; ".join(
            f"{c.controller}{' with b0 = scheduled' if c.variant == 'b0 scheduled' else ''} "
            f"diverges at t = {time_text(c.diverged_time)} s on joint {c.diverged_joint}" for c in failed) + "."]
    if tracked:
        lines += ["", "**The model-aware law tracks:** " + "; ".join(
            f"{c.controller} Σ rms_error {_fmt(c.total)} rad" for c in tracked) + "."]
    lines += ["", "### How much of the model it needs", ""]
    rows = [(n, "nominal") for n in nom] + [(n, "b0 scheduled") for n in sched]
    order = {n: i for i, n in enumerate(("LADRC", "LADRC-G", "LADRC-ID", "LADRC-ID-FF", "PID"))}
    rows.sort(key=lambda r: (order.get(r[0], 99), r[1] != "nominal"))
    lines += ["| controller | what it knows of the arm | b0 | outcome |", "|---|---|---|---|"]
    for name, variant in rows:
        c = study.case(name, variant)
        b0 = ("—" if name == "PID" else "scheduled" if variant == "b0 scheduled" else
              "1 (unit)" if name in MODEL_AWARE else "model, at q0")
        lines.append(f"| {name} | {LAWS.get(name, name)} | {b0} | {_outcome(c)} |")
    lines += ["", "Gravity alone does not save the decentralized law, and scheduling b0 on the diagonal of "
              "D(q)⁻¹ only postpones the divergence: both leave out the coupling (the off-diagonal "
              "D(q) and the Coriolis terms). Only the law that inverts the whole D(q) tracks." if
              all(c.diverged_time is not None for c in (*sched.values(),
                                                        *(nom[n] for n in DECENTRALIZED if n in nom)))
              else "", ""]
    lines += ["### With a wrong model", "",
              "| variant | " + " | ".join(f"{n} Σ rms (rad) | × nominal" for n in MODEL_AWARE) + " |",
              "|---|" + "---|---|" * len(MODEL_AWARE)]
    for v in study.variants:
        if v == "b0 scheduled":
            continue
        cells = []
        for n in MODEL_AWARE:
            c = study.case(n, v)
            cells += [_outcome(c) if c.diverged_time is not None else _fmt(c.total),
                      "—" if v == "nominal" else _fmt(study.ratio(n, v))]
        label = {"nominal": "nominal (model exact, no payload)"}.get(v, v)
        if v.startswith("payload"):
            label += " at the tool, unknown to the controller"
        elif v.startswith("model_mass_scale"):
            label += " (the model's link masses and inertias)"
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    worst = max(((study.ratio(n, v), n, v) for n in MODEL_AWARE for v in study.variants
                 if v not in ("nominal", "b0 scheduled")), default=None)
    if worst is not None:
        diverged = [c for c in study.cases if c.controller in MODEL_AWARE and c.diverged_time is not None]
        lines += ["", (f"No model-aware run diverges; the largest degradation is {_fmt(worst[0])}× "
                       f"({worst[1]}, {worst[2]})." if not diverged else
                       f"{len(diverged)} model-aware runs diverge (above).")
                  + " The paper's law with inverse dynamics (LADRC-ID) changes by "
                  + ", ".join(f"{_fmt(study.ratio('LADRC-ID', v))}× ({v})" for v in study.variants
                              if v not in ("nominal", "b0 scheduled"))
                  + "." + (" With feed-forward (LADRC-ID-FF) the error is smaller and the unknown payload "
                           "costs relatively more: its feed-forward torque D̂(q) a_ref is computed without the "
                           "payload, and the observer has to supply the difference." if
                           _payload_costs_ff_more(study) else "")]
    lines += ["", f"![{FIGURE_NAME}]({FIGURE_NAME})", ""]
    return lines
