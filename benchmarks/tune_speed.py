"""``ladrc tune`` before and after (issue 14): wall and CPU time of the whole command, and whether the
tuned scenario it writes is the same file.

    python benchmarks/tune_speed.py [--scenario paper-tracking tests/data/scenarios/ur10_sine.toml]
                                    [--repeat 3] [--baseline c95f885] [--out DIR]

"Before" is ``src/`` of the commit ``--baseline`` (exported once with ``git archive`` into
``--baseline-dir``, default a folder under the temporary directory named after the commit), "after"
is this tree's ``src/``. Each repetition runs ``python -m ladrc tune SCENARIO --out FILE`` once with
each, alternately, in fresh processes (the same ``LADRC_CACHE_DIR``, so the compiled kernels are
loaded, not built; one untimed run of each first builds them if needed). CPU time is the child's
user + system time (every thread), from ``getrusage``. The written files, summary head included,
are compared byte for byte.

Also printed per scenario: ``kernel_cpu_s``, the kernel's thread CPU time for the runs the tuning
makes (its run count × one search run's kernel time, + the two whole-scenario runs), measured in
this process on the ahead-of-time kernel: what no evaluation order that makes the same runs can
save.

Prints one JSON object per scenario (every run; median and minimum of each; the speed-ups of both),
then a summary object. On a shared host the wall times move with the other load (the load average is
recorded at each run), and so, less, does the CPU time: the minimum is the steadier figure.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RUNS = re.compile(r"^# ladrc tune: .*?, (\d+) runs of ([0-9.]+) s", re.M)


def export_baseline(commit: str, folder: Path) -> Path:
    """``src/`` of ``commit`` under ``folder`` (exported once; kept so that its JIT cache stays valid)."""
    src = folder / "src"
    if not (src / "ladrc" / "__init__.py").is_file():
        folder.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src"], capture_output=True,
                                 check=True)
        subprocess.run(["tar", "-x", "-C", str(folder)], input=archive.stdout, check=True)
    return src


def timed_tune(src: Path, scenario: str, out: Path, extra: list[str]) -> dict:
    """One ``ladrc tune`` with ``src`` first on the path: wall (s), CPU (s, user + system), load average."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "ladrc", "tune", scenario, "--out", str(out), *extra],
                          capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"ladrc tune {scenario} with {src} failed:\n{proc.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3), "load": round(load, 2)}


def kernel_cpu(scenario: str, runs: int, search_s: float) -> float:
    """The kernel's thread CPU time (s) for ``runs`` search runs of ``search_s`` and two whole-scenario
    runs of ``scenario``'s tuned controller (the least of 5 timings of each length, AOT kernel)."""
    from dataclasses import replace

    from ladrc.compiled.batch import setup_cases
    from ladrc.compiled.engine import ensure_aot
    from ladrc.compiled.simulate import prepare
    from ladrc.scenario import build, load_scenario
    from ladrc.studies.tune import tuning_sensor

    setup = build(load_scenario(scenario))
    ladrcs = [c for c, s in setup.scenario.controllers.items() if s.type == "ladrc"]
    case = setup_cases(setup, ladrcs[:1] or None)[0]
    case = replace(case, sensor=tuning_sensor(setup)[0])
    loop = ensure_aot().closed_loop

    def one(duration: float) -> float:
        times = []
        for _ in range(5):
            c = replace(case, duration=duration)
            args, _ = prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration,
                              c.sample_time, name=c.name, reference_kind=c.reference_kind, sensor=c.sensor,
                              substeps=c.substeps, max_speed=c.max_speed)
            t0 = time.thread_time()
            loop(*args)
            times.append(time.thread_time() - t0)
        return min(times)

    return runs * one(search_s) + 2 * one(setup.scenario.duration)


def measure(scenario: str, repeat: int, old_src: Path, new_src: Path, out: Path, extra: list[str]) -> dict:
    """``repeat`` alternations of before and after on ``scenario``; medians, speed-ups, identity."""
    files = {"before": out / "before.toml", "after": out / "after.toml"}
    srcs = {"before": old_src, "after": new_src}
    for k in ("before", "after"):  # untimed: builds the kernels into the cache if they are not there
        timed_tune(srcs[k], scenario, files[k], extra)
    rows: dict[str, list[dict]] = {"before": [], "after": []}
    identical = True
    for _ in range(repeat):
        for k in ("before", "after"):
            rows[k].append(timed_tune(srcs[k], scenario, files[k], extra))
        identical = identical and files["before"].read_bytes() == files["after"].read_bytes()
    stats = {f: {k: {m: f_(r[m] for r in rows[k]) for m in ("wall_s", "cpu_s")} for k in rows}
             for f, f_ in (("median", statistics.median), ("min", min))}
    found = RUNS.search(files["after"].read_text())
    runs, search_s = (int(found.group(1)), float(found.group(2))) if found else (0, 0.0)
    speedup = {f"{f}_{m[:-2]}": round(stats[f]["before"][m] / stats[f]["after"][m], 2)
               for f in stats for m in ("wall_s", "cpu_s")}
    return {"scenario": scenario, "runs": rows, **stats, "identical": identical, "speedup": speedup,
            "tune_runs": runs, "kernel_cpu_s": round(kernel_cpu(scenario, runs, search_s), 3) if runs else None}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", nargs="+",
                   default=["paper-tracking", str(ROOT / "tests/data/scenarios/ur10_sine.toml")])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--baseline", default="c95f885", help="the commit before (default: before issue 14's tune work)")
    p.add_argument("--baseline-dir", type=Path, default=None)
    p.add_argument("--out", type=Path, default=None, help="where the tuned files go (default: a temporary folder)")
    p.add_argument("tune_args", nargs=argparse.REMAINDER, help="after --: more `ladrc tune` options")
    args = p.parse_args(argv)
    extra = [a for a in args.tune_args if a != "--"]
    folder = args.baseline_dir or Path(tempfile.gettempdir()) / f"ladrc-{args.baseline}"
    old_src = export_baseline(args.baseline, folder)
    sys.path.insert(0, str(ROOT / "src"))  # kernel_cpu: this tree's engine
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, scenario in enumerate(args.scenario):
            out = (args.out or Path(tmp)) / f"scenario{i}"
            out.mkdir(parents=True, exist_ok=True)
            r = measure(scenario, args.repeat, old_src, ROOT / "src", out, extra)
            print(json.dumps(r), flush=True)
            results.append(r)
    keys = ("scenario", "speedup", "identical", "median", "min", "kernel_cpu_s")
    print(json.dumps({"summary": [{k: r[k] for k in keys} for r in results], "cpus": os.cpu_count()}))
    return 0 if all(r["identical"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
