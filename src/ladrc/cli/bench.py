"""``ladrc bench SCENARIO [--engine compiled|pinocchio] [--repeat N]``: time a scenario's closed loop.

Runs every controller of the scenario once (warm-up, and compilation on a cold
cache), then ``N`` more times, writing no files, and prints as its last line one
JSON object::

    {"engine": "compiled", "simulated_seconds": 20.0, "controllers": 3,
     "loop_seconds_median": ..., "loop_seconds_min": ..., "repeat": N}

The loop time is the wall time of simulating all the scenario's controllers one
after the other, in one thread: sensing, control, plant dynamics, integration and
logging into memory. It leaves out loading and building the scenario and, for the
compiled engine, the tabulation of the reference and the disturbance and the
allocation of the result arrays, which happen once before the kernel runs (their
time is printed on the line before the JSON, as ``prepare``).

Imports only what it needs: the scenario loader, the chosen engine, no plotting.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

from ..errors import InputError
from ..limits import MAX_REPEAT

ENGINES = ("compiled", "pinocchio")


def add_parser(subparsers) -> None:
    """Add the ``bench`` sub-command to ``ladrc``'s sub-parsers."""
    from .options import count

    b = subparsers.add_parser("bench", help="time a scenario's closed loop (no files written), print JSON")
    b.add_argument("scenario", metavar="SCENARIO", help="a .toml path or a built-in name")
    b.add_argument("--engine", choices=ENGINES, default="compiled",
                   help="compiled (one Numba kernel, the default) or pinocchio (the Python loop on Pinocchio)")
    b.add_argument("--repeat", type=count(1, MAX_REPEAT), default=5, metavar="N",
                   help=f"timed runs after the warm-up (default 5, at most {MAX_REPEAT})")
    b.set_defaults(func=cmd_bench)


def _compiled_runner(setup):
    from ..compiled.batch import setup_cases
    from ..compiled.engine import ensure_aot
    from ..compiled.simulate import prepare, unsupported_reason

    cases = setup_cases(setup)
    for c in cases:
        reason = unsupported_reason(c.plant, c.controller, c.reference, c.disturbance)
        if reason is not None:
            raise InputError(f"bench --engine compiled: controllers.{c.name}: {reason}")
    closed_loop = ensure_aot(lambda msg: print(f"ladrc: {msg}", file=sys.stderr, flush=True)).closed_loop
    t0 = time.perf_counter()
    prepared = [prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration,
                        name=c.name, reference_kind=c.reference_kind, sensor=c.sensor, substeps=c.substeps,
                        max_speed=c.max_speed)[0] for c in cases]
    prepare_s = time.perf_counter() - t0

    def run() -> None:
        for args in prepared:
            closed_loop(*args)

    return run, prepare_s


def _pinocchio_runner(setup):
    from ..simulation import simulate_reference

    sc = setup.scenario
    controllers = [(name, setup.make_controller(name)) for name in sc.controllers]

    def run() -> None:
        for name, ctrl in controllers:  # simulate() resets each controller first
            simulate_reference(setup.plant, ctrl, setup.reference, setup.disturbance, setup.q0, setup.v0,
                               sc.duration, name=name, reference_kind=sc.reference.kind, sensor=setup.sensor,
                               timing=setup.timing, max_speed=sc.simulation.max_speed, on_divergence="return")

    return run, 0.0


def cmd_bench(args) -> int:
    """Run the benchmark; returns the exit status (0)."""
    from ..scenario import build, load_scenario

    from ..scenario.budget import check_budget

    setup = build(load_scenario(args.scenario))
    check_budget(setup)  # the memory and work limits of `ladrc run`
    sc = setup.scenario
    run, prepare_s = (_compiled_runner if args.engine == "compiled" else _pinocchio_runner)(setup)
    t0 = time.perf_counter()
    run()  # warm-up (loads or compiles the kernel)
    warm_s = time.perf_counter() - t0
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    n = len(sc.controllers)
    med = statistics.median(times)
    print(f"{sc.name}: {args.engine}, {n} controller(s) x {sc.duration:g} s simulated; warm-up {warm_s:.3f} s, "
          f"prepare {prepare_s:.3f} s; loop median {med:.4f} s ({med / n:.4f} s per controller, "
          f"{n * sc.duration / med:.0f}x real time)")
    print(json.dumps({"engine": args.engine, "simulated_seconds": float(sc.duration), "controllers": n,
                      "loop_seconds_median": med, "loop_seconds_min": min(times), "repeat": args.repeat}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m ladrc.cli.bench SCENARIO ...``: ``ladrc bench SCENARIO ...``."""
    from .main import main as ladrc_main

    return ladrc_main(["bench", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
