"""Writing a run's files: the only place (with the CLI) that touches the disk, every file through
:func:`ladrc.files.write_output`."""

from __future__ import annotations

import json
from pathlib import Path

from ..analysis import METRIC_NAMES, Metrics, compute_metrics
from ..files import write_output
from ..escaping import toml_document
from ..scenario import Setup
from ..simulation import SimulationResult
from ..simulation.csvio import TableFormat, write_table


def metrics_of(results: dict[str, SimulationResult]) -> dict[str, Metrics | None]:
    """Metrics per controller; ``None`` for a controller whose run diverged."""
    return {name: (None if r.diverged else compute_metrics(r)) for name, r in results.items()}


def metrics_json(results: dict[str, SimulationResult], metrics: dict[str, Metrics | None]) -> dict:
    """The ``metrics.json`` object: ``{controller: {metric: [per joint, null where undefined]}}``.

    A diverged controller has every metric ``null``.
    """
    out = {}
    for name, r in results.items():
        m = metrics[name]
        out[name] = ({k: [None] * r.n for k in METRIC_NAMES} if m is None else m.to_dict())
    return out


def write_run(out_dir: Path, setup: Setup, results: dict[str, SimulationResult],
              metrics: dict[str, Metrics | None], table_format: TableFormat = "csv", table_every: int = 1) -> list[Path]:
    """Write ``scenario.toml`` (resolved), ``metrics.json`` and one ``<controller>.csv`` (or ``.parquet``,
    ``table_format``) each, with the columns of :meth:`SimulationResult.columns`.

    ``table_every``: the tables hold every ``table_every``-th row of the results (the rows at
    ``t = 0, k·Δt, 2k·Δt, …``; default 1, every row); ``metrics`` are whatever was passed in (the CLI
    computes them from every row)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    written.append(write_output(out_dir / "scenario.toml", "# Resolved scenario: defaults filled, one value per "
                                "joint, b0 evaluated.\n" + toml_document(setup.resolved())))
    written.append(write_output(out_dir / "metrics.json", json.dumps(metrics_json(results, metrics), indent=2) + "\n"))
    for name, r in results.items():
        p = out_dir / f"{name}.{table_format}"
        names, table = r.columns()
        write_table(p, names, table[::table_every], table_format)
        written.append(p)
    return written


def _joint_grid(n: int):
    """A Figure with one axes per joint on two columns (spare axes hidden)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 2.6 * ((n + 1) // 2)), layout="constrained")
    axes = fig.subplots((n + 1) // 2, 2, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def write_run_figures(out_dir: Path, results: dict[str, SimulationResult], dpi: int = 110,
                      torque_limit=None) -> list[Path]:
    """Figures of one run: every controller per joint (``tracking.png``), the torques applied and
    commanded with the drive limits (``torque.png``), and each LADRC's disturbance estimate."""
    from ..report.plots import plot_disturbance_estimate, plot_joint_comparison, plot_torque

    written = []
    n = next(iter(results.values())).n
    draws = [("tracking.png", lambda j, ax: plot_joint_comparison(results, j, ax=ax, legend=False)),
             ("torque.png", lambda j, ax: plot_torque(results, j, ax=ax, torque_limit=torque_limit))]
    draws += [(f"{name}_leso.png", lambda j, ax, r=r: plot_disturbance_estimate(r, j, ax=ax, legend=False))
              for name, r in results.items() if r.z is not None]
    for file_name, draw in draws:
        fig, axes = _joint_grid(n)
        for j, ax in enumerate(axes, start=1):
            draw(j, ax)
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5), fontsize="small")
        written.append(write_output(out_dir / file_name, lambda tmp, fig=fig: fig.savefig(tmp, dpi=dpi)))
    return written


def write_run_report(out_dir: Path, setup: Setup, results: dict[str, SimulationResult],
                     figure_names: list[str]) -> list[Path]:
    """Write ``report.md`` (metrics, assumptions) and ``report.html`` (interactive, self-contained) of one run."""
    from ..report.html import HtmlScenario, report_html
    from ..report.paper import PaperRun, paper_report_markdown

    name = setup.scenario.name
    title = f"ladrc run: {name}"
    from ..report.certificate import certificate_section

    md = paper_report_markdown({name: PaperRun.from_setup(setup, results)}, figure_names, title=title)
    md += certificate_section(out_dir)  # the certificate `ladrc certify --out` wrote here, if any
    return [write_output(out_dir / "report.md", md),
            write_output(out_dir / "report.html", report_html([HtmlScenario(name, setup, results)], md, title=title))]
