"""The ``ladrc`` command line.

Exit status: 0 success, 1 a sweep left samples unrun or failed (run it again), 2 invalid
input (one line on stderr, no traceback), 3 a simulation diverged (the rows
before it are still written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import InputError, clip_message
from . import embedded

EXIT_OK, EXIT_INPUT, EXIT_DIVERGED = 0, 2, 3
PAPER_SCENARIOS = ("paper-tracking", "paper-disturbance", "paper-experiment", "paper-tracking-bare")
ENGINES = ("compiled", "pinocchio")
ENGINE_HELP = ("compiled (default): the closed loop as one compiled kernel; pinocchio: the Python loop on "
               "Pinocchio (the reference)")
TABLE_FORMATS = ("csv", "parquet")  # ladrc.simulation.csvio.TABLE_FORMATS (not imported: it loads numpy)
FORMAT_HELP = "the result tables' file format: csv (default) or parquet (typed, about 3x smaller)"


class _Progress:
    """A progress bar on stderr for runs that take more than a second."""

    def __init__(self, total_runs: int, label: str) -> None:
        self.total_runs = total_runs
        self.label = label
        self._bar = None
        self._done_runs = 0
        self._last: str | None = None

    def __call__(self, name: str, frac: float) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=100 * self.total_runs, desc=self.label, unit="%", delay=1.0, disable=None,
                             file=sys.stderr, leave=False, bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")
        prev_name = self._last
        if name != prev_name and prev_name is not None:
            self._done_runs += 1
        pos = 100 * self._done_runs + int(100 * frac)
        self._bar.update(max(0, pos - self._bar.n))
        self._bar.set_description(f"{self.label} [{name}]", refresh=False)
        self._last = name

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _error(msg: str) -> int:
    print(f"ladrc: error: {clip_message(msg)}", file=sys.stderr)
    return EXIT_INPUT


def _note(msg: str) -> None:
    print(f"ladrc: {msg}", file=sys.stderr, flush=True)


def input_files(loaded) -> list[Path]:
    """The user's files a scenario reads (the scenario itself, its URDF, CSV reference and
    disturbance): outputs must never overwrite them."""
    sc, base = loaded.scenario, loaded.base_dir
    files = [] if loaded.source.startswith("builtin:") else [Path(loaded.source)]
    if sc.robot.urdf is not None:
        files.append(base / sc.robot.urdf)
    for section in (sc.reference, sc.disturbance):
        if getattr(section, "file", None) is not None:
            files.append(base / section.file)
    return files


def run_files(controllers, table_format: str = "csv") -> list[str]:
    """The names ``ladrc run`` writes in its output folder."""
    names = ["scenario.toml", "metrics.json", "tracking.png", "torque.png", "report.md", "report.html"]
    for c in controllers:
        names += [f"{c}.{table_format}", f"{c}_leso.png"]
    return names


def _run_one(spec: str, out: Path | None, plots: bool, label: str | None = None, engine: str = "compiled",
             table_format: str = "csv", decimate: int = 1, protect: list[Path] | None = None):
    """Load, build, check, simulate and write one scenario. Returns (setup, results, metrics, out_dir).

    The output folder is created and tested writable, and the run's memory and work checked against
    :mod:`ladrc.scenario.budget`, before anything is simulated."""
    from ..files import prepare_output_dir
    from ..scenario import build, load_scenario, run_setup
    from ..scenario.budget import check_budget
    from .outputs import metrics_of, write_run, write_run_figures, write_run_report

    loaded = load_scenario(spec)
    setup = build(loaded)
    name = setup.scenario.name
    out_dir = out if out is not None else Path("results") / name
    prepare_output_dir(out_dir, protect=input_files(loaded) + list(protect or []),
                       writes=run_files(setup.scenario.controllers, table_format))
    check_budget(setup, decimate)
    from ..analysis.coupled import start_pose_warnings

    for msg in start_pose_warnings(setup):  # the linearized loop at q0: say so before a run goes wrong
        _note(f"warning: {name}: {msg}")
    if engine == "compiled":  # a run takes a fraction of a second: no progress bar (tqdm costs 70 ms to import)
        from ..compiled.engine import ensure_aot

        ensure_aot(_note)  # says so when it compiles (first run only)
        results = run_setup(setup, engine="compiled", notify=_note, decimate=decimate)
    else:
        progress = _Progress(len(setup.scenario.controllers), label or name)
        try:
            results = run_setup(setup, engine=engine, progress=progress, decimate=decimate)
        finally:
            progress.close()
    metrics = metrics_of(results)
    write_run(out_dir, setup, results, metrics, table_format)
    if plots:
        figures = write_run_figures(out_dir, results, torque_limit=setup.torque_limit)
        write_run_report(out_dir, setup, results, [p.name for p in figures])
    return setup, results, metrics, out_dir


def _summary(results, metrics) -> str:
    lines = []
    for name, r in results.items():
        m = metrics[name]
        if m is None:
            lines.append(f"  {name:<10} {r.diverged}")
        else:
            lines.append(f"  {name:<10} rms_error sum {m.rms_error.sum():.4g} rad, max |tau| {m.max_torque.max():.4g} N·m")
    return "\n".join(lines)


def cmd_run(args) -> int:
    t0 = time.perf_counter()
    setup, results, metrics, out_dir = _run_one(args.scenario, args.out, not args.no_plots, engine=args.engine,
                                                table_format=args.format, decimate=args.decimate)
    print(f"{setup.scenario.name}: {len(results)} controller(s), {setup.scenario.duration:g} s simulated "
          f"in {time.perf_counter() - t0:.1f} s -> {out_dir}/")
    print(_summary(results, metrics))
    diverged = [r.diverged for r in results.values() if r.diverged]
    for msg in diverged:
        print(f"ladrc: {msg}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


def cmd_paper(args) -> int:
    from ..report.html import HtmlScenario, report_html
    from ..report.paper import (PAPER_TITLE, PaperRun, paper_figures, paper_report_markdown, raw_step_setup,
                                save_figures)
    from ..files import prepare_output_dir
    from ..scenario import run_setup

    t0 = time.perf_counter()
    out: Path = args.out
    prepare_output_dir(out)
    runs = {}
    for name in PAPER_SCENARIOS:
        setup, results, metrics, _ = _run_one(name, out / name, plots=False, label=name, engine=args.engine,
                                              table_format=args.format, decimate=args.decimate)
        runs[name] = PaperRun(setup, results, {k: m for k, m in metrics.items()})
        print(f"{name}:\n{_summary(results, metrics)}")
    raw_step = None
    raw_setup = raw_step_setup(runs["paper-experiment"].setup)
    if raw_setup is not None:  # Table 2's raw-step variant: the same experiment, targets as steps at t = 0
        raw_step = PaperRun.from_setup(raw_setup, run_setup(raw_setup, engine=args.engine, notify=_note,
                                                                 decimate=args.decimate))
    from ..report.robustness import FIGURE_NAME, plot_robustness
    from ..studies import run_robustness

    progress = _Progress(1, "robustness")
    try:
        study = run_robustness("paper-tracking", engine=args.engine,
                               progress=lambda label, frac: progress("paper-tracking variants", frac))
    finally:
        progress.close()
    from ..report.model_need import FIGURE_NAME as MODEL_FIGURE, plot_model_need
    from ..studies.model_need import DECENTRALIZED, run_model_study

    progress = _Progress(1, "model study")
    try:  # beyond the paper: how much of the model the bare links need, and a wrong model
        model_study = run_model_study(engine=args.engine,
                                      progress=lambda label, frac: progress("paper-tracking-bare variants", frac))
    finally:
        progress.close()
    figures = paper_figures(runs)
    figures[FIGURE_NAME] = plot_robustness(study)
    figures[MODEL_FIGURE] = plot_model_need(model_study)
    save_figures(figures, out)
    from ..report.pid_baseline import pid_baseline_markdown, tuned_pid_baseline

    track = runs["paper-tracking"]
    baseline = tuned_pid_baseline(track.setup)  # "PID (tuned)": the same task and limits (ladrc tune)
    md = paper_report_markdown(runs, list(figures), robustness=study, raw_step=raw_step, model_study=model_study,
                               tracking_extra=pid_baseline_markdown(baseline, track.results, track.metrics))
    (out / "report.md").write_text(md)
    pages = [HtmlScenario(n, r.setup, r.results) for n, r in runs.items()]
    if raw_step is not None:
        pages.append(HtmlScenario("paper-experiment (raw step)", raw_step.setup, raw_step.results,
                                  note="Table 2's raw-step variant: the targets applied as steps at t = 0."))
    (out / "report.html").write_text(report_html(pages, md, title=PAPER_TITLE, robustness=study))
    print(f"paper: {len(figures)} figures, report.md and report.html in {out}/ ({time.perf_counter() - t0:.1f} s)")
    expected = {("paper-tracking-bare", c) for c in DECENTRALIZED}  # the bare links' point: reported, not a failure
    for name, run in runs.items():
        for c, r in run.results.items():
            if r.diverged and (name, c) in expected:
                print(f"{name}: {c} diverges, as the report shows: {r.diverged}")
    diverged = [r.diverged for name, run in runs.items() for c, r in run.results.items()
                if r.diverged and (name, c) not in expected]
    for msg in diverged:
        print(f"ladrc: {msg}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


def cmd_scenarios(args) -> int:
    from ..scenario import builtin_names, load_scenario

    for name in builtin_names():
        print(f"{name:<20} {load_scenario(name).scenario.description}")
    return EXIT_OK


def cmd_show(args) -> int:
    from ..scenario import builtin_text

    sys.stdout.write(builtin_text(args.name))
    return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (exit status 2, as for every invalid input)."""

    def error(self, message: str):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {clip_message(message)} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__
    from ..limits import MAX_DECIMATE
    from .options import count

    p = _Parser(prog="ladrc", description="LADRC and PID trajectory tracking for robot arms "
                                "(Qiao et al.), from URDF and TOML scenarios.")
    p.add_argument("--version", action="version", version=f"ladrc {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="simulate a scenario (a .toml path or a built-in name)")
    r.add_argument("scenario", metavar="SCENARIO")
    r.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default results/<name>/)")
    r.add_argument("--no-plots", action="store_true", help="write CSV and JSON only")
    r.add_argument("--engine", choices=ENGINES, default="compiled", help=ENGINE_HELP)
    r.add_argument("--format", choices=TABLE_FORMATS, default="csv", help=FORMAT_HELP)
    r.add_argument("--decimate", type=count(1, MAX_DECIMATE), default=1, metavar="N",
                   help=f"log every N-th sample (default 1: every sample, at most {MAX_DECIMATE:.0e}); for long runs")
    r.set_defaults(func=cmd_run)
    pp = sub.add_parser("paper", help="reproduce the paper's simulations: figures and report.md")
    pp.add_argument("--out", type=Path, default=Path("results/paper"), metavar="DIR",
                    help="output folder (default results/paper/)")
    pp.add_argument("--engine", choices=ENGINES, default="compiled", help=ENGINE_HELP)
    pp.add_argument("--format", choices=TABLE_FORMATS, default="csv", help=FORMAT_HELP)
    pp.add_argument("--decimate", type=count(1, MAX_DECIMATE), default=1, metavar="N",
                    help="log every N-th sample (default 1)")
    pp.set_defaults(func=cmd_paper)
    s = sub.add_parser("scenarios", help="list the built-in scenarios")
    s.set_defaults(func=cmd_scenarios)
    sh = sub.add_parser("show", help="print a built-in scenario (to copy and edit)")
    sh.add_argument("name", metavar="NAME")
    sh.set_defaults(func=cmd_show)
    from .bench import add_parser as add_bench_parser

    add_bench_parser(sub)
    embedded.add_parsers(sub)
    from .sweep import add_parsers as add_sweep_parsers

    add_sweep_parsers(sub)
    from .tune import add_parser as add_tune_parser

    add_tune_parser(sub)
    from .identify import add_parser as add_identify_parser

    add_identify_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``ladrc`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a refused option (one line printed), --help or --version: the status
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else EXIT_INPUT)
    from ..errors import DivergenceError

    import warnings

    try:
        with warnings.catch_warnings():
            # numpy's overflow/invalid warnings on extreme inputs: the outcome (an error naming the field,
            # or a divergence naming the time and joint) is reported on one line instead.
            warnings.simplefilter("ignore", RuntimeWarning)
            return args.func(args)
    except InputError as exc:
        return _error(" ".join(str(exc).split()))
    except OSError as exc:  # e.g. the disk filled up while writing: one line, no traceback
        where = f" {exc.filename!r}" if getattr(exc, "filename", None) else ""
        return _error(f"cannot write{where} ({exc.strerror or exc})")
    except DivergenceError as exc:  # pragma: no cover - run_setup returns partial results instead
        print(f"ladrc: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt:
        print("ladrc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
