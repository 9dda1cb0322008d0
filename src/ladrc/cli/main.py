"""The ``ladrc`` command line.

Exit status: 0 success, 1 a sweep left samples unrun (run it again), 2 invalid
input (one line on stderr, no traceback), 3 a simulation diverged (the rows
before it are still written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import embedded

EXIT_OK, EXIT_INPUT, EXIT_DIVERGED = 0, 2, 3
PAPER_SCENARIOS = ("paper-tracking", "paper-disturbance", "paper-experiment")
ENGINES = ("compiled", "pinocchio")
ENGINE_HELP = ("compiled (default): the closed loop as one compiled kernel; pinocchio: the Python loop on "
               "Pinocchio (the reference)")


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
    print(f"ladrc: error: {msg}", file=sys.stderr)
    return EXIT_INPUT


def _note(msg: str) -> None:
    print(f"ladrc: {msg}", file=sys.stderr, flush=True)


def _run_one(spec: str, out: Path | None, plots: bool, label: str | None = None, engine: str = "compiled"):
    """Load, build, simulate and write one scenario. Returns (setup, results, metrics, out_dir)."""
    from ..scenario import build, load_scenario, run_setup
    from .outputs import metrics_of, write_run, write_run_figures

    setup = build(load_scenario(spec))
    from ..analysis.coupled import start_pose_warnings

    for msg in start_pose_warnings(setup):  # the linearized loop at q0: say so before a run goes wrong
        _note(msg)
    name = setup.scenario.name
    out_dir = out if out is not None else Path("results") / name
    if engine == "compiled":  # a run takes a fraction of a second: no progress bar (tqdm costs 70 ms to import)
        from ..compiled.engine import ensure_aot

        ensure_aot(_note)  # says so when it compiles (first run only)
        results = run_setup(setup, engine="compiled", notify=_note)
    else:
        progress = _Progress(len(setup.scenario.controllers), label or name)
        try:
            results = run_setup(setup, progress=progress)
        finally:
            progress.close()
    metrics = metrics_of(results)
    write_run(out_dir, setup, results, metrics)
    if plots:
        write_run_figures(out_dir, results)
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
    setup, results, metrics, out_dir = _run_one(args.scenario, args.out, not args.no_plots, engine=args.engine)
    print(f"{setup.scenario.name}: {len(results)} controller(s), {setup.scenario.duration:g} s simulated "
          f"in {time.perf_counter() - t0:.1f} s -> {out_dir}/")
    print(_summary(results, metrics))
    diverged = [r.diverged for r in results.values() if r.diverged]
    for msg in diverged:
        print(f"ladrc: {msg}", file=sys.stderr)
    return EXIT_DIVERGED if diverged else EXIT_OK


def cmd_paper(args) -> int:
    from ..report.paper import PaperRun, paper_figures, paper_report_markdown, save_figures

    t0 = time.perf_counter()
    out: Path = args.out
    runs = {}
    for name in PAPER_SCENARIOS:
        setup, results, metrics, _ = _run_one(name, out / name, plots=False, label=name, engine=args.engine)
        runs[name] = PaperRun(setup, results, {k: m for k, m in metrics.items()})
        print(f"{name}:\n{_summary(results, metrics)}")
    from ..report.robustness import FIGURE_NAME, plot_robustness
    from ..studies import run_robustness

    progress = _Progress(1, "robustness")
    try:
        study = run_robustness("paper-tracking", engine=args.engine,
                               progress=lambda label, frac: progress("paper-tracking variants", frac))
    finally:
        progress.close()
    figures = paper_figures(runs)
    figures[FIGURE_NAME] = plot_robustness(study)
    save_figures(figures, out)
    from ..report.pid_baseline import pid_baseline_markdown, tuned_pid_baseline

    track = runs["paper-tracking"]
    baseline = tuned_pid_baseline(track.setup)  # "PID (tuned)": the same task and limits (ladrc tune)
    (out / "report.md").write_text(paper_report_markdown(runs, list(figures), robustness=study) + "\n"
                                   + "\n".join(pid_baseline_markdown(baseline, track.results, track.metrics)) + "\n")
    print(f"paper: {len(figures)} figures and report.md in {out}/ ({time.perf_counter() - t0:.1f} s)")
    diverged = [r.diverged for run in runs.values() for r in run.results.values() if r.diverged]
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


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    p = argparse.ArgumentParser(prog="ladrc", description="LADRC and PID trajectory tracking for robot arms "
                                "(Qiao et al.), from URDF and TOML scenarios.")
    p.add_argument("--version", action="version", version=f"ladrc {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", help="simulate a scenario (a .toml path or a built-in name)")
    r.add_argument("scenario", metavar="SCENARIO")
    r.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder (default results/<name>/)")
    r.add_argument("--no-plots", action="store_true", help="write CSV and JSON only")
    r.add_argument("--engine", choices=ENGINES, default="compiled", help=ENGINE_HELP)
    r.set_defaults(func=cmd_run)
    pp = sub.add_parser("paper", help="reproduce the paper's simulations: figures and report.md")
    pp.add_argument("--out", type=Path, default=Path("results/paper"), metavar="DIR",
                    help="output folder (default results/paper/)")
    pp.add_argument("--engine", choices=ENGINES, default="compiled", help=ENGINE_HELP)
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
    args = parser.parse_args(argv)
    from ..errors import DivergenceError, InputError

    try:
        return args.func(args)
    except InputError as exc:
        return _error(str(exc))
    except DivergenceError as exc:  # pragma: no cover - run_setup returns partial results instead
        print(f"ladrc: {exc}", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt:
        print("ladrc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
