"""Study efficiency, measured in one run: ``E = (samples × controllers × t_run / cores) / wall``.

``t_run`` is ``ladrc bench paper-tracking``'s loop time per controller (one thread, the kernel
alone), the mean of one bench just before and one just after the sweep (it moves by ±20 % within
minutes on a shared host); ``wall`` is the wall time of ``ladrc sweep paper-tracking-robustness --samples N`` (its
closing note), cluster or thread start included. E = 1 is a study that costs what its runs cost
one after another on every core, nothing more.

    python benchmarks/study_efficiency.py [--samples 200 1000] [--workers default 0 2] [--out DIR] [--cold]

Prints one JSON object per measurement and, last, a summary object. Each sweep writes to a fresh
folder under ``--out`` (default: a temporary folder), so nothing is reused. With ``--cold`` each sweep
runs with an empty ``LADRC_CACHE_DIR`` (a fresh install's first study: no JIT cache, no ahead-of-time
module in the user cache; the one ``pip install .`` built into the package, if any, is used); the
benches keep the caller's. Each row says where the kernels came from (``kernels``: ``"package"``,
``"user cache"`` or ``"jit"``, as the sweep's process would find them) and, beside ``E``, ``E_command``:
the same ratio over the whole command's wall time (Python's start, the imports and the summary
included).

On a shared host the wall times move with the other load (``t_run`` by 3× within minutes here), so
each row also gives ``E_cpu = samples × controllers × t_run_cpu / study_cpu``: the kernel's CPU
time per run (``t_run_cpu``, this process's thread time over the same runs ``ladrc bench`` times)
over the CPU time the study used (``busy_cores × compute_s``). ``E_cpu = 1`` is a study whose
every CPU second went into the kernel; ``E = E_cpu × busy_cores / cores`` up to the start-up.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NOTE = re.compile(r"^(\d+) samples in ([0-9.]+) s \(([0-9.]+) samples/s; ([0-9.]+) s computing\).*?"
                  r"(?:busy ([0-9.]+) cores)?;", re.M)


def _ladrc(*args: str, env: dict | None = None) -> str:
    out = subprocess.run([sys.executable, "-m", "ladrc", *args], capture_output=True, text=True, check=True,
                         env=env)
    return out.stdout


WHERE = ("from ladrc.compiled import engine; k = engine.load_aot(); pkg = engine.aot_dirs()[0]; "
         "print('jit' if k is None else 'package' if engine._aot_file(pkg) is not None else 'user cache')")


def _kernels_source(env: dict | None) -> str:
    """Where a process with ``env`` gets its kernels: the package's module, the user cache's, or the JIT."""
    return subprocess.run([sys.executable, "-c", WHERE], capture_output=True, text=True, check=True,
                          env=env).stdout.strip()


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def kernel_cpu_per_run(scenario: str = "paper-tracking", repeat: int = 5) -> float:
    """The median thread CPU time (s) of one kernel run of ``scenario``'s controllers (``ladrc bench``'s
    loop, on the kernel ``ladrc bench`` uses)."""
    from ladrc.compiled.batch import setup_cases
    from ladrc.compiled.engine import ensure_aot
    from ladrc.compiled.simulate import prepare
    from ladrc.scenario import build, load_scenario

    setup = build(load_scenario(scenario))
    loop = ensure_aot().closed_loop
    cases = setup_cases(setup)
    args = [prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration, name=c.name,
                    reference_kind=c.reference_kind, sensor=c.sensor, substeps=c.substeps,
                    max_speed=c.max_speed)[0] for c in cases]
    for a in args:
        loop(*a)
    times = []
    for _ in range(repeat):
        t0 = time.thread_time()
        for a in args:
            loop(*a)
        times.append((time.thread_time() - t0) / len(args))
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[200, 1000])
    ap.add_argument("--workers", nargs="+", default=["default"], help="'default', or --workers values")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--cold", action="store_true", help="each sweep with an empty LADRC_CACHE_DIR")
    args = ap.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix="ladrc-eff-")) if args.out is None else args.out
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load0 = _load()
    bench = json.loads(_ladrc("bench", "paper-tracking").strip().splitlines()[-1])
    t_run = bench["loop_seconds_median"] / bench["controllers"]
    t_cpu = kernel_cpu_per_run()
    print(json.dumps({"bench": bench, "t_run": t_run, "t_run_cpu": t_cpu, "load": [load0, _load()]}), flush=True)
    rows = []
    for n in args.samples:
        for w in args.workers:
            folder = out / f"s{n}-w{w}"
            extra = [] if w == "default" else ["--workers", str(w)]
            env = dict(os.environ, LADRC_CACHE_DIR=tempfile.mkdtemp(prefix="ladrc-eff-cache-")) if args.cold else None
            source = _kernels_source(env)
            load_before = _load()
            t0 = time.perf_counter()
            text = _ladrc("sweep", "paper-tracking-robustness", "--samples", str(n), "--out", str(folder),
                          "--no-plots", "--restart", *extra, env=env)
            command_s = time.perf_counter() - t0
            after = json.loads(_ladrc("bench", "paper-tracking").strip().splitlines()[-1])
            t_run_around = 0.5 * (t_run + after["loop_seconds_median"] / after["controllers"])
            t_run = after["loop_seconds_median"] / after["controllers"]  # the next row's "before"
            m = NOTE.search(text)
            ran, wall, rate, compute = int(m.group(1)), float(m.group(2)), float(m.group(3)), float(m.group(4))
            busy = None if m.group(5) is None else float(m.group(5))
            controllers = 2
            e = ran * controllers * t_run_around / cores / wall
            e_command = ran * controllers * t_run_around / cores / command_s
            e_cpu = None if busy is None else ran * controllers * t_cpu / (busy * compute)
            row = {"samples": n, "workers": w, "cold": args.cold, "kernels": source, "wall_s": wall,
                   "compute_s": compute, "command_s": command_s, "samples_per_s": rate, "busy_cores": busy,
                   "t_run": t_run_around, "E": e, "E_command": e_command, "E_cpu": e_cpu,
                   "load": [load_before, _load()]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps({"t_run": t_run, "t_run_cpu": t_cpu, "cores": cores, "runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
