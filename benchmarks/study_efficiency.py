"""Study efficiency, measured in one run: ``E = (samples × controllers × t_run / cores) / wall``.

``t_run`` is ``ladrc bench paper-tracking``'s loop time per controller (one thread, the kernel
alone); ``wall`` is the wall time of ``ladrc sweep paper-tracking-robustness --samples N`` (its
closing note), cluster or thread start included. E = 1 is a study that costs what its runs cost
one after another on every core, nothing more.

    python benchmarks/study_efficiency.py [--samples 200 1000] [--workers default 0 2] [--out DIR]

Prints one JSON object per measurement and, last, a summary object. Each sweep writes to a fresh
folder under ``--out`` (default: a temporary folder), so nothing is reused.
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


def _ladrc(*args: str) -> str:
    out = subprocess.run([sys.executable, "-m", "ladrc", *args], capture_output=True, text=True, check=True)
    return out.stdout


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[200, 1000])
    ap.add_argument("--workers", nargs="+", default=["default"], help="'default', or --workers values")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    out = Path(tempfile.mkdtemp(prefix="ladrc-eff-")) if args.out is None else args.out
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load0 = _load()
    bench = json.loads(_ladrc("bench", "paper-tracking").strip().splitlines()[-1])
    t_run = bench["loop_seconds_median"] / bench["controllers"]
    print(json.dumps({"bench": bench, "t_run": t_run, "load": [load0, _load()]}), flush=True)
    rows = []
    for n in args.samples:
        for w in args.workers:
            folder = out / f"s{n}-w{w}"
            extra = [] if w == "default" else ["--workers", str(w)]
            load_before = _load()
            t0 = time.perf_counter()
            text = _ladrc("sweep", "paper-tracking-robustness", "--samples", str(n), "--out", str(folder),
                          "--no-plots", "--restart", *extra)
            command_s = time.perf_counter() - t0
            m = NOTE.search(text)
            ran, wall, rate, compute = int(m.group(1)), float(m.group(2)), float(m.group(3)), float(m.group(4))
            busy = None if m.group(5) is None else float(m.group(5))
            controllers = 2
            e = ran * controllers * t_run / cores / wall
            row = {"samples": n, "workers": w, "wall_s": wall, "compute_s": compute, "command_s": command_s,
                   "samples_per_s": rate, "busy_cores": busy, "E": e, "load": [load_before, _load()]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(json.dumps({"t_run": t_run, "cores": cores, "runs": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
