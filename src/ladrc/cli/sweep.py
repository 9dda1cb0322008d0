"""``ladrc sweep`` and ``ladrc sweep-report`` (``ladrc tune`` is in :mod:`.tune`).

Wired into the ``ladrc`` command by :func:`add_parsers`; :func:`main` runs the
three commands on their own (``python -m ladrc.cli.sweep sweep STUDY --out DIR``).

Exit status: 0 success (diverged samples are results, not failures), 2 invalid
input or an unusable output folder (one line on stderr; ``--restart`` sets a
damaged or foreign ``results.sqlite`` aside), 1 an incomplete sweep (a chunk was
lost with its worker, samples failed, or the disk filled up while it recorded;
running the same command again runs what is missing and retries the failed ones).
"""

from __future__ import annotations

import errno
import sys
from pathlib import Path

EXIT_OK, EXIT_INCOMPLETE, EXIT_INPUT = 0, 1, 2


def _note(msg: str) -> None:
    print(f"ladrc: {msg}", file=sys.stderr, flush=True)


def report_files(plots: bool, table_format: str | None) -> list[str]:
    """The names :func:`_write_report` may write in its folder."""
    from ..report.sweep import FIGURE_NAMES

    return ["summary.md", *([f"results.{table_format}"] if table_format else []), *(FIGURE_NAMES if plots else ())]


#: errno values of a full disk or a file size limit: a sweep that meets one is incomplete (exit 1), not refused.
_FULL = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}


class _SweepBar:
    """A tqdm bar in samples, with rate and time remaining, and the divergence/error counts."""

    def __init__(self, label: str) -> None:
        self.label = label
        self._bar = None

    def __call__(self, done: int, total: int, diverged: int, errors: int) -> None:
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self.label, unit="sample", file=sys.stderr, disable=None,
                             dynamic_ncols=True, smoothing=0.05)
        self._bar.set_postfix(diverged=diverged, errors=errors, refresh=False)
        self._bar.update(done - self._bar.n)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _names(text: str | None) -> list[str] | None:
    if text is None:
        return None
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        from ..errors import InputError

        raise InputError(f"--controllers: expected names separated by commas, got {text!r}")
    return names


def _floats(text: str, option: str) -> list[float]:
    from ..errors import InputError

    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"{option}: expected numbers separated by commas, got {text!r}") from None
    if not values:
        raise InputError(f"{option}: expected numbers separated by commas, got {text!r}")
    return values


def _write_report(results_dir: Path, out_dir: Path, plots: bool, table_format: str | None) -> list[str]:
    from ..report.sweep import summary_markdown, summary_text, sweep_figures
    from ..studies.store import export_results, load_results

    from ..files import write_output

    results = load_results(results_dir)
    print(summary_text(results))
    write_output(out_dir / "summary.md", summary_markdown(results))
    names = ["summary.md"]
    if table_format is not None:
        names.append(export_results(results_dir, table_format, out_dir).name)
    if plots:
        from ..report.paper import save_figures

        figures = sweep_figures(results)
        save_figures(figures, out_dir)
        names += list(figures)
    return names


def cmd_sweep(args) -> int:
    from ..files import check_not_input, prepare_output_dir, same_file
    from ..studies.runner import STUDY_COPY, run_sweep, scheduler_address, summary_line
    from ..studies.store import DATABASE_FILES, RecordError, ResultStore
    from ..studies.sweep import load_study

    study = load_study(args.study, controllers=_names(args.controllers), samples=args.samples, engine=args.engine)
    if args.workers != 0:
        scheduler_address(args.scheduler)  # a malformed address fails before anything is written
    # every file it writes checked first; the study run from its own copy (DIR/study.toml) leaves it alone
    own_copy = not study.source.startswith("builtin:") and same_file(study.source, args.out / STUDY_COPY)
    protect = [p for p in study.inputs if not (own_copy and p == study.source)]
    prepare_output_dir(args.out, protect=protect,
                       writes=[*([] if own_copy else [STUDY_COPY]), *report_files(not args.no_plots, args.format)])
    for name in DATABASE_FILES:  # what is there is checked by the store (--restart sets it aside)
        check_not_input(args.out / name, protect)
    if not args.restart:
        ResultStore.open(args.out, study).close()  # so does a damaged or foreign results file
    grid = f" × {study.grid_points} grid points" if study.grid_points > 1 else ""
    print(f"{study.name}: {study.total} samples ({study.samples} draws{grid}) × {len(study.controllers)} "
          f"controller(s) ({', '.join(study.controllers)}), {study.nominal['duration']:g} s each -> {args.out}/",
          flush=True)
    bar = _SweepBar(study.name)
    try:
        run = run_sweep(study, args.out, workers=args.workers, scheduler=args.scheduler, chunk_size=args.chunk_size,
                        progress=bar, restart=args.restart, notify=_note)
        names = _write_report(args.out, args.out, not args.no_plots, args.format)
    except (RecordError, OSError) as exc:  # a full disk: what is recorded stays, the same command resumes
        if isinstance(exc, OSError) and exc.errno not in _FULL:
            raise
        bar.close()
        what = str(exc) if isinstance(exc, RecordError) else f"cannot write {exc.filename!r} ({exc.strerror})"
        _note(f"sweep incomplete: {what}; the samples recorded so far are kept: free some space and run the same "
              f"command again (it resumes)")
        return EXIT_INCOMPLETE
    finally:
        bar.close()
    print(f"\nwrote {', '.join(['results.sqlite', *names])} in {args.out}/")
    print(summary_line(run))
    if run.lost:
        _note(f"sweep incomplete: {run.lost} samples lost ({run.lost_reason}); run the same command again")
    if run.errors:
        _note(f"sweep incomplete: {run.errors} samples failed (first: {run.first_error}); they are recorded "
              "as errors and the same command runs them again")
    return EXIT_OK if run.complete else EXIT_INCOMPLETE


def cmd_sweep_report(args) -> int:
    from ..files import prepare_output_dir
    from ..studies.store import DATABASE_FILES, load_results

    load_results(args.dir)  # an unusable folder is refused before anything is written
    out = args.out if args.out is not None else args.dir
    prepare_output_dir(out, protect=[args.dir / f for f in DATABASE_FILES],
                       writes=report_files(not args.no_plots, args.format))
    names = _write_report(args.dir, out, not args.no_plots, args.format)
    print(f"\nwrote {', '.join(names)} in {out}/")
    return EXIT_OK


def add_parsers(sub) -> None:
    """Add ``sweep`` and ``sweep-report`` to the ``ladrc`` sub-command parsers."""
    from ..files import output_path

    from ..limits import MAX_STUDY_SAMPLES, MAX_WORKERS
    from .main import TABLE_FORMATS
    from .options import count
    s = sub.add_parser("sweep", help="run a Monte Carlo / gain sweep (a study file or a built-in study)",
                       description="Run every sample of a study (a scenario plus a [sweep] table, docs/sweeps.md) "
                       "and record each one as it finishes in DIR/results.sqlite. Run again after an interruption: "
                       "only the missing samples run.")
    s.add_argument("study", metavar="STUDY", help="a study .toml path or a built-in study name")
    s.add_argument("--out", type=output_path, required=True, metavar="DIR",
                   help="output folder (results, table, figures)")
    s.add_argument("--workers", type=count(0, MAX_WORKERS), default=None, metavar="N",
                   help="default: no Dask, this process on one thread per core; 0: this process, one thread; "
                   "N >= 1: a local Dask cluster of N worker processes (at most the cores available); with "
                   "--scheduler, the workers to wait for (default 1)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, [tcp://]host:port (default: $DASK_SCHEDULER_ADDRESS, "
                   "else none: this process, or --workers N's local cluster); it has 5 s to answer")
    s.add_argument("--controllers", default=None, metavar="A,B",
                   help="run only these controllers (default: sweep.controllers, else all)")
    s.add_argument("--samples", type=count(1, MAX_STUDY_SAMPLES), default=None, metavar="N",
                   help=f"random draws (overrides sweep.samples; the first draws stay the same; with the grid "
                   f"points at most {MAX_STUDY_SAMPLES} samples)")
    s.add_argument("--engine", choices=("auto", "compiled", "pinocchio"), default=None,
                   help="simulator path (default: sweep.engine, else auto, the same as compiled: the compiled "
                   "engine, the Pinocchio path for a controller it does not support)")
    s.add_argument("--chunk-size", type=count(1, MAX_STUDY_SAMPLES), default=None, metavar="N",
                   help="samples per recorded chunk (one SQLite transaction; a Dask task) (default: auto)")
    s.add_argument("--no-plots", action="store_true", help="table only, no figures")
    s.add_argument("--format", choices=TABLE_FORMATS, default=None,
                   help="also export the results table as DIR/results.csv or DIR/results.parquet")
    s.add_argument("--restart", action="store_true",
                   help="start over: set DIR/results.sqlite aside as results.sqlite.bak-<n> (needed when it is "
                   "damaged or holds another study)")
    s.set_defaults(func=cmd_sweep)
    r = sub.add_parser("sweep-report", help="redraw a sweep's table and figures from its saved results")
    r.add_argument("dir", type=output_path, metavar="DIR", help="the folder given to ladrc sweep --out")
    r.add_argument("--out", type=output_path, default=None, metavar="DIR2", help="write them here instead of DIR")
    r.add_argument("--no-plots", action="store_true", help="table only, no figures")
    r.add_argument("--format", choices=TABLE_FORMATS, default=None,
                   help="also export the results table as results.csv or results.parquet")
    r.set_defaults(func=cmd_sweep_report)


def main(argv: list[str] | None = None) -> int:
    """Run ``sweep`` or ``sweep-report`` (the same as ``ladrc ...``)."""
    from .main import main as ladrc_main

    return ladrc_main(argv)



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
