"""Tables and figures of a sweep (:mod:`ladrc.studies.sweep`): nothing is shown or saved here.

* :func:`summary_text` / :func:`summary_markdown`: per controller and joint, median and
  95th percentile of rms_error, settling time and overshoot, the share of samples
  that meet the tolerance and the share that diverged.
* :func:`plot_distributions`: per joint, the distribution (ECDF) of the first
  bounded metric of each controller against its bound, and the whole arm's margin.
* :func:`plot_pass_fail_map`: per controller, every sample placed by the two most
  influential varied quantities, coloured pass/fail, over the pass share of each cell.
* :func:`plot_pass_share`: the pass share of each controller along each varied quantity.

Definitions of pass, margin and influence: :mod:`ladrc.studies.summary`.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..escaping import markdown_text
from ..studies.store import SweepResults
from ..studies.summary import TABLE_METRICS, controller_samples, influence, quantity_bins, summarize

#: File names the command line writes the figures to.
FIGURE_NAMES = ("sweep_distributions.png", "sweep_pass_fail_map.png", "sweep_pass_share.png")

_UNITS = {"rms_error": "rad", "max_error": "rad", "iae": "rad·s", "steady_state_error": "rad", "settling_time": "s",
          "overshoot_pct": "%", "max_torque": "N·m", "rms_torque": "N·m"}
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive")


def _fmt(x: float) -> str:
    from .paper import fmt

    return fmt(x)


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _tolerance_text(info: dict) -> str:
    parts = []
    for name, bounds in info["tolerance"].items():
        b = np.asarray(bounds, dtype=float)
        val = _fmt(b[0]) if np.all(b == b[0]) else "[" + ", ".join(_fmt(x) for x in b) + "]"
        parts.append(f"{name} <= {val} {_UNITS.get(name, '')}".rstrip())
    return ", ".join(parts) + " on every joint"


def _header(results: SweepResults, name: str | None = None) -> str:
    """The summary's first line; ``name`` (default: the study's) as the target's escaping wrote it."""
    info = results.info
    n_samples = len(np.unique(results.sample))
    grid = f" × {info['grid_points']} grid points" if info.get("grid_points", 1) > 1 else ""
    name = info["name"] if name is None else name
    return (f"{name}: {n_samples} of {info['total']} samples recorded ({info['samples']} draws{grid}, "
            f"seed {info['seed']}); pass: {_tolerance_text(info)}")


def summary_text(results: SweepResults, tolerance: dict | None = None) -> str:
    """The summary table as fixed-width text (what ``ladrc sweep`` prints)."""
    rows = summarize(results, tolerance)
    head1 = f"{'controller':<12} {'joint':>5} {'samples':>7}"
    head2 = " " * len(head1)
    for m in TABLE_METRICS:
        label = f"{m} ({_UNITS[m]})"
        head1 += f"  {label:^21}"
        head2 += f"  {'median':>10} {'p95':>10}"
    head1 += f"  {'pass':>8} {'diverged':>8}"
    lines = [_header(results), "", head1, head2]
    for r in rows:
        line = f"{r.controller:<12} {('all' if r.joint is None else str(r.joint)):>5} {r.samples:>7}"
        for m in TABLE_METRICS:
            p50, p95 = r.percentiles[m]
            line += f"  {_fmt(p50):>10} {_fmt(p95):>10}"
        line += f"  {_pct(r.pass_share):>8} {_pct(r.diverged_share):>8}"
        if r.error_share:
            line += f"  ({_pct(r.error_share)} failed to run)"
        lines.append(line)
        if r.joint is None:
            lines.append("")
    lines.append("Percentiles over the runs that completed; 'all': rms_error summed, settling time and overshoot "
                 "the worst joint; pass: every joint within the tolerance.")
    return "\n".join(lines)


def summary_markdown(results: SweepResults, tolerance: dict | None = None) -> str:
    """The summary table as Markdown (``summary.md``)."""
    rows = summarize(results, tolerance)
    cols = ["controller", "joint", "samples"]
    for m in TABLE_METRICS:
        cols += [f"{m} median ({_UNITS[m]})", f"{m} p95"]
    cols += ["pass", "diverged", "failed to run"]
    name = markdown_text(results.info["name"])
    lines = [f"# Sweep: {name}", "", _header(results, name) + ".", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [markdown_text(r.controller), "all" if r.joint is None else str(r.joint), str(r.samples)]
        for m in TABLE_METRICS:
            cells += [_fmt(x) for x in r.percentiles[m]]
        cells += [_pct(r.pass_share), _pct(r.diverged_share), _pct(r.error_share)]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Percentiles are over the runs that completed; `all`: rms_error summed over the joints, settling "
              "time and overshoot of the worst joint; pass: every joint within the tolerance.", ""]
    lines += [f"![{name}]({name})" for name in FIGURE_NAMES] + [""]
    return "\n".join(lines)


def _ecdf(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted finite values and the share of *all* samples at or below each (non-finite ones never count)."""
    fin = np.sort(x[np.isfinite(x)])
    return fin, np.arange(1, fin.size + 1) / max(1, x.size)


def plot_distributions(results: SweepResults, tolerance: dict | None = None, axes=None) -> Figure:
    """ECDFs per joint of the first bounded metric (against its bound) and of the whole arm's margin.

    A curve that tops out below 1 leaves the share of samples that diverged or failed.

    Parameters
    ----------
    results : SweepResults
    tolerance : dict, optional
        Metric to per-joint bounds (default: the study's).
    axes : sequence of matplotlib Axes, optional
        ``n + 1`` axes: one per joint, then the margin.
    """
    tol = results.info["tolerance"] if tolerance is None else tolerance
    metric = next(iter(tol))
    n = int(results.info["n"])
    if axes is None:
        ncols = min(4, n + 1)
        nrows = int(np.ceil((n + 1) / ncols))
        fig = Figure(figsize=(3.6 * ncols, 2.9 * nrows), layout="constrained")
        grid = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for ax in grid[n + 1:]:
            ax.set_visible(False)
        axes = grid[:n + 1]
    else:
        fig = axes[0].figure
    samples = {c: controller_samples(results, c, tol) for c in results.controllers}
    bounds = np.asarray(tol[metric], dtype=float)
    for j in range(n):
        ax = axes[j]
        for c, color in zip(samples, _COLORS):
            cs = samples[c]
            x, y = _ecdf(np.where(cs.status == "ok", cs.metric(metric)[:, j], np.nan))
            if x.size:
                ax.step(x, y, where="post", color=color, label=c)
        if np.isfinite(bounds[j]):
            ax.axvline(bounds[j], color="k", ls="--", lw=1)
        _log_if_positive(ax)
        ax.set_ylim(0, 1.02)
        ax.set_title(f"joint {j + 1}", fontsize=9)
        ax.set_xlabel(f"{metric} ({_UNITS[metric]})", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        if j % (len(axes) if len(axes) < 4 else 4) == 0:
            ax.set_ylabel("share of samples ≤ x")
    ax = axes[n]
    for c, color in zip(samples, _COLORS):
        cs = samples[c]
        x, y = _ecdf(cs.margin)
        if x.size:
            ax.step(x, y, where="post", color=color,
                    label=f"{c}: {_pct(np.mean(cs.passed))} pass, {_pct(np.mean(cs.diverged))} diverged")
    ax.axvline(1.0, color="k", ls="--", lw=1)
    _log_if_positive(ax)
    ax.set_ylim(0, 1.02)
    ax.set_title("whole arm: margin (≤ 1 passes)", fontsize=9)
    ax.set_xlabel("max over joints of metric / bound", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{results.info['name']}: distribution over {len(np.unique(results.sample))} samples "
                 "(dashed: the tolerance; a curve ends below 1 by the share that diverged or failed)", fontsize=10)
    return fig


def _log_if_positive(ax) -> None:
    from matplotlib.ticker import NullFormatter

    lines = [np.asarray(ln.get_xdata(), dtype=float) for ln in ax.get_lines() if len(ln.get_xdata()) > 1]
    data = np.concatenate(lines) if lines else np.zeros(0)
    if data.size and np.all(data > 0) and data.max() / data.min() > 20:
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())


def _positions(values: np.ndarray, is_grid: bool, samples: np.ndarray):
    """x positions (grid quantities as jittered categories), bin edges, ticks and labels.

    Continuous quantities get ``clip(sqrt(S) / 3, 3, 10)`` equal bins (about ten samples
    a cell at 1000 samples)."""
    if is_grid:
        levels = np.unique(values)
        idx = np.searchsorted(levels, values).astype(float)
        jitter = ((samples * 0.6180339887498949) % 1.0 - 0.5) * 0.7
        return idx + jitter, np.arange(levels.size + 1) - 0.5, np.arange(levels.size), [f"{v:g}" for v in levels]
    lo, hi = float(np.min(values)), float(np.max(values))
    if hi <= lo:
        hi = lo + 1.0
    bins = int(np.clip(np.sqrt(values.size) / 3.0, 3, 10))
    return values, np.linspace(lo, hi, bins + 1), None, None


def _bin_share(x, y, ok, xe, ye) -> np.ndarray:
    total, _, _ = np.histogram2d(x, y, bins=[xe, ye])
    good, _, _ = np.histogram2d(x[ok], y[ok], bins=[xe, ye])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, good / total, np.nan)


def _is_grid(results: SweepResults, k: int) -> bool:
    return results.parameters[k] in results.info.get("grid", [])


def plot_pass_fail_map(results: SweepResults, tolerance: dict | None = None, axes=None) -> Figure:
    """Each controller's samples over its two most influential varied quantities, pass or fail.

    Background: the pass share of each cell (green 1 … red 0). Markers: pass (green
    dot), out of tolerance (orange cross), diverged (red triangle), failed to run
    (grey square). A grid quantity is drawn as categories, its samples spread
    within each. With one varied quantity the y axis is the margin (≤ 1 passes).

    Parameters
    ----------
    axes : sequence of matplotlib Axes, optional
        One per controller.
    """
    ctrls = results.controllers
    if axes is None:
        fig = Figure(figsize=(5.0 * len(ctrls) + 0.8, 4.4), layout="constrained")
        axes = fig.subplots(1, len(ctrls), squeeze=False)[0]
    else:
        fig = axes[0].figure
    P = len(results.parameters)
    mesh = None
    handles: dict = {}
    for ax, c in zip(axes, ctrls):
        cs = controller_samples(results, c, tolerance)
        inf = influence(cs)
        order = sorted(range(P), key=lambda k: (-inf[k], k))
        kx = order[0]
        x, xe, xt, xl = _positions(cs.values[:, kx], _is_grid(results, kx), cs.sample)
        if P >= 2:
            ky = order[1]
            y, ye, yt, yl = _positions(cs.values[:, ky], _is_grid(results, ky), cs.sample)
            share = _bin_share(x, y, cs.passed, xe, ye)
            mesh = ax.pcolormesh(xe, ye, share.T, cmap="RdYlGn", vmin=0, vmax=1, alpha=0.35, shading="flat")
            ax.set_ylabel(f"{results.parameters[ky]}  (η {inf[ky]:.2f})")
            if yt is not None:
                ax.set_yticks(yt, yl)
        else:
            y = np.where(np.isfinite(cs.margin), cs.margin, np.nan)
            ax.axhline(1.0, color="k", ls="--", lw=1)
            ax.set_yscale("log")
            ax.set_ylabel("margin: max metric / bound (≤ 1 passes)")
            top = np.nanmax(y) * 2 if np.isfinite(y).any() else 10.0
            y = np.where(np.isnan(y), top, y)
        groups = [(cs.passed, dict(marker="o", s=9, color="tab:green", label="pass")),
                  (~cs.passed & (cs.status == "ok"), dict(marker="x", s=16, color="tab:orange", label="out of tolerance")),
                  (cs.diverged, dict(marker="^", s=18, color="tab:red", label="diverged")),
                  (cs.failed, dict(marker="s", s=14, color="tab:gray", label="failed to run"))]
        for mask, style in groups:
            if mask.any():
                ax.scatter(x[mask], y[mask], linewidths=0.8, **style)
            handles.setdefault(style["label"], ax.scatter([], [], linewidths=0.8, **style))
        if xt is not None:
            ax.set_xticks(xt, xl)
        ax.set_xlabel(f"{results.parameters[kx]}  (η {inf[kx]:.2f})")
        ax.set_title(f"{c}: {_pct(np.mean(cs.passed))} pass, {_pct(np.mean(cs.diverged))} diverged", fontsize=10)
    if mesh is not None:
        fig.colorbar(mesh, ax=list(axes), label="pass share in cell", shrink=0.9)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=len(handles), fontsize=8)
    fig.suptitle(f"{results.info['name']}: pass/fail over the two most influential quantities "
                 f"({_tolerance_text(results.info)})", fontsize=10)
    return fig


def plot_pass_share(results: SweepResults, tolerance: dict | None = None, axes=None) -> Figure:
    """The pass share (solid) and diverged share (dotted) of each controller along each varied quantity.

    Continuous quantities are cut into 10 bins of equal counts, grid quantities per value
    (:func:`~ladrc.studies.summary.quantity_bins`, the bins of the influence).

    Parameters
    ----------
    axes : sequence of matplotlib Axes, optional
        One per varied quantity.
    """
    P = len(results.parameters)
    if axes is None:
        ncols = min(3, P)
        nrows = int(np.ceil(P / ncols))
        fig = Figure(figsize=(4.2 * ncols, 3.2 * nrows), layout="constrained")
        grid = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for ax in grid[P:]:
            ax.set_visible(False)
        axes = grid[:P]
    else:
        fig = axes[0].figure
    samples = [controller_samples(results, c, tolerance) for c in results.controllers]
    infl = [influence(cs) for cs in samples]
    for k, ax in enumerate(axes):
        for cs, inf, color in zip(samples, infl, _COLORS):
            v = cs.values[:, k]
            which = quantity_bins(v)
            groups = [which == b for b in range(int(which.max()) + 1)]
            xs = np.array([v[g].mean() if g.any() else np.nan for g in groups])
            ps = np.array([cs.passed[g].mean() if g.any() else np.nan for g in groups])
            ds = np.array([cs.diverged[g].mean() if g.any() else np.nan for g in groups])
            ax.plot(xs, ps, marker="o", color=color, label=f"{cs.controller} (η {inf[k]:.2f})")
            if np.nansum(ds) > 0:
                ax.plot(xs, ds, ls=":", marker=".", color=color)
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(results.parameters[k], fontsize=8)
        ax.set_ylabel("pass share")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{results.info['name']}: pass share (solid) and diverged share (dotted) along each varied "
                 "quantity; η: influence on failing", fontsize=10)
    return fig


def sweep_figures(results: SweepResults, tolerance: dict | None = None) -> dict[str, Figure]:
    """Every figure of a sweep, by file name (:data:`FIGURE_NAMES`); empty when nothing is recorded."""
    if results.sample.size == 0:
        return {}
    return dict(zip(FIGURE_NAMES, (plot_distributions(results, tolerance), plot_pass_fail_map(results, tolerance),
                                   plot_pass_share(results, tolerance))))
