"""The batch kernel against the single-run kernel, same process, same samples: CPU time per run.

    python benchmarks/bench_lanes.py [--study paper-tracking-robustness] [--repeat 5]

Builds one block of ``LANES`` samples of the study (each controller), runs them one by one on the
single-run kernel (JIT) and together on the batch kernel, ``--repeat`` times alternately, and prints
one JSON object: the minimum thread CPU time per run of each, their ratio, and whether every lane's
rows equal its single run's (they must); ``lanes_sums_cpu_s``: the batch kernel as a study calls it
(no rows logged, the metrics' sums accumulated in the kernel).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="paper-tracking-robustness")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    from ladrc.compiled.engine import jit_kernels
    from ladrc.analysis.metrics import steady_state_rows
    from ladrc.compiled.lanes_kernel import STATUS_COLS, SUMS_ROWS, closed_loop_lanes
    from ladrc.compiled.lanes_pack import pack, unpack
    from ladrc.compiled.layout import LANES
    from ladrc.studies import batch
    from ladrc.studies.sweep import load_study, sample_table

    study = load_study(args.study, samples=LANES)
    tmpl = batch.template(study)
    values = sample_table(study, list(range(LANES)))
    setups = [batch.sample_setup(study, v, tmpl) for v in values]
    loop = jit_kernels().closed_loop
    out = {}
    for c in study.controllers:
        runs = [batch._prepare_one(s, c, tmpl, [])[0] for s in setups]
        status = np.zeros((LANES, STATUS_COLS))
        lanes = pack(runs)
        summed = pack(runs, ())  # a study's call: no rows logged, the metrics' sums accumulated
        width = lanes[4].x0.shape[1]
        rows = runs[0][5].q.shape[0]
        none, sums = np.zeros((0, width)), np.zeros((SUMS_ROWS, width))
        loop(*runs[0])
        closed_loop_lanes(*lanes, status, none, 0)  # compiled (or loaded) before timing
        single, together, with_sums = [], [], []
        for _ in range(args.repeat):
            t0 = time.thread_time()
            for r in runs:
                loop(*r)
            single.append((time.thread_time() - t0) / LANES)
            t0 = time.thread_time()
            closed_loop_lanes(*lanes, status, none, 0)
            together.append((time.thread_time() - t0) / LANES)
            t0 = time.thread_time()
            closed_loop_lanes(*summed, np.zeros((LANES, STATUS_COLS)), sums, rows - steady_state_rows(rows))
            with_sums.append((time.thread_time() - t0) / LANES)
        want = [tuple(np.array(a, copy=True) for a in r[5]) for r in runs]
        unpack(lanes, runs)
        ok = status[:, 0] == 0
        same = all(np.array_equal(a, b) for lane in np.flatnonzero(ok) for a, b in zip(want[lane], runs[lane][5]))
        out[c] = {"single_cpu_s": min(single), "lanes_cpu_s": min(together), "speedup": min(single) / min(together),
                  "lanes_sums_cpu_s": min(with_sums), "identical": bool(same), "diverged_lanes": int((~ok).sum())}
    print(json.dumps({"study": args.study, "lanes": LANES, "load": os.getloadavg(), "controllers": out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
