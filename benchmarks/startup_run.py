"""`ladrc run SCENARIO --no-plots --out DIR` on the compiled engine, for start-up measurements.

This script does what ``ladrc run`` does with the compiled engine: load and build the scenario, run every
controller (``ladrc.compiled.run_setup_compiled``), compute the metrics and write
the run's files. Time it from the shell, cache warm:

    time python benchmarks/startup_run.py paper-tracking /tmp/out

``-X importtime`` shows the import chain. ``--phases`` prints each phase's wall time.
"""

from __future__ import annotations

import sys
import time

T0 = time.perf_counter()


def main(argv: list[str]) -> int:
    phases = "--phases" in argv
    argv = [a for a in argv if a != "--phases"]
    spec, out = argv[0], argv[1]
    from pathlib import Path

    marks = [("start", T0)]
    mark = lambda name: marks.append((name, time.perf_counter()))  # noqa: E731
    from ladrc.scenario import build, load_scenario

    mark("import ladrc.scenario (numpy, pinocchio, pydantic)")
    from ladrc.compiled import run_setup_compiled
    from ladrc.compiled.engine import ensure_aot

    mark("import ladrc.compiled")
    k = ensure_aot(lambda msg: print(f"ladrc: {msg}", file=sys.stderr))
    mark(f"load the compiled kernels ({k.source})")
    setup = build(load_scenario(spec))
    mark("load and build the scenario")
    results = run_setup_compiled(setup, notify=lambda msg: print(f"ladrc: {msg}", file=sys.stderr))
    mark("simulate (compiled, all controllers)")
    from ladrc.cli.outputs import metrics_of, write_run

    mark("import outputs")
    metrics = metrics_of(results)
    mark("metrics")
    write_run(Path(out), setup, results, metrics)
    mark("write scenario.toml, metrics.json and the CSVs")
    print(f"{setup.scenario.name}: {len(results)} controller(s), {setup.scenario.duration:g} s simulated "
          f"in {time.perf_counter() - T0:.2f} s -> {out}/")
    if phases:
        for (name, t), (_, t_prev) in zip(marks[1:], marks[:-1]):
            print(f"  {t - t_prev:7.3f} s  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
