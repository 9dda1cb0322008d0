"""``ladrc export-c`` and ``ladrc analyze``: from a tuned scenario to a controller on the target.

``add_parsers(subparsers)`` adds both commands to the ``ladrc`` parser of :mod:`.main`;
:func:`main` runs them on their own (same exit statuses: 0 success, 2 invalid input).
This is the only place these commands touch the disk.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


EXIT_OK, EXIT_INPUT = 0, 2


def cmd_export_c(args) -> int:
    """Write ``<prefix>.h`` and ``<prefix>.c`` for one controller of a scenario."""
    from ..export import c_module_for
    from ..scenario import build, load_scenario

    from ..files import prepare_output_dir, write_output
    from ..scenario.load import input_files

    loaded = load_scenario(args.scenario)
    setup = build(loaded)
    precision = "float" if args.single else "double"
    module = c_module_for(setup, args.controller, precision=precision)
    out: Path = args.out if args.out is not None else Path("results") / setup.scenario.name / "c" / args.controller
    prepare_output_dir(out, protect=input_files(loaded), writes=list(module.files))
    for fname, text in module.files.items():
        write_output(out / fname, text)
    p = module.header_name.removesuffix(".h")  # the type's name as a C identifier
    print(f"{setup.scenario.name}: controller {args.controller!r} ({module.kind}, {setup.n} joints, "
          f"h = {setup.sampling.sample_time:g} s, {precision}) -> {out / module.header_name}, "
          f"{out / module.source_name}")
    print(f"  API: {p}_reset(&s, q0, v0) once, then {p}_step(&s, q, q_ref, v_ref, a_ref, tau) every "
          f"{p.upper()}_SAMPLE_TIME s; compile with e.g. cc -std=c99 -O2 -c {module.source_name}")
    return EXIT_OK


def _analyzed_controller(setup, name: str | None) -> str:
    """``--controller``, else the scenario's first controller with an observer, else its first controller
    (:func:`ladrc.controllers.registry.default_controller`)."""
    from ..errors import InputError

    sc = setup.scenario
    if name is None:
        from ..controllers.registry import default_controller

        return default_controller(sc.controllers)
    if name not in sc.controllers:
        raise InputError(f"--controller: no controller named {name!r} in scenario {sc.name!r} "
                         f"(available: {', '.join(sc.controllers)})")
    return name


def cmd_analyze(args) -> int:
    """Print the linear read-out of a controller (the single-joint loops for a type that declares its LESO
    loop, LADRC's; the coupled loop for every controller), write its plots, optionally its JSON."""
    from ..analysis.coupled import analyze_coupled, measurement_std
    from ..analysis.linear import analyze_setup, leso_loop_names, plot_bode, plot_stability_range
    from ..errors import InputError
    from ..scenario import build, load_scenario

    import numpy as np

    from ..files import prepare_output_dir, write_output
    from ..scenario.load import input_files

    loaded = load_scenario(args.scenario)
    setup = build(loaded)
    name = _analyzed_controller(setup, args.controller)
    out: Path = args.out if args.out is not None else Path("results") / setup.scenario.name / "analysis"
    if not args.no_plots:
        prepare_output_dir(out, protect=input_files(loaded), writes=["bode.png", "stability_range.png",
                                                                     "analysis.json"])
    single_joint = name in leso_loop_names(setup)  # its type declares the LESO loop's closed forms
    try:
        with np.errstate(all="ignore"):  # extreme gains: one clear line, not numpy's warnings
            analysis = analyze_setup(setup, name) if single_joint else None
            coupled = analyze_coupled(setup, name, args.poses)
    except (np.linalg.LinAlgError, FloatingPointError, OverflowError, ZeroDivisionError) as exc:
        raise InputError(f"analyze: the linear analysis of {name!r} failed ({exc}): its gains are out of a "
                         f"numerically usable range") from None
    if analysis is not None:
        print(analysis.table())
    s = setup.sensor
    print(coupled.text(setup.sampling.delay_samples, measurement_std(s.encoder_counts, s.noise_std)))
    data = analysis.to_dict() if analysis is not None else {"joints": []}
    data.update(coupled.to_dict())
    if not args.no_plots:
        written = []
        if analysis is not None:
            for fname, fig in (("bode.png", plot_bode(analysis)),
                               ("stability_range.png", plot_stability_range(analysis))):
                write_output(out / fname, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110))
                written.append(fname)
        write_output(out / "analysis.json", json.dumps(data, indent=2) + "\n")
        print(f"wrote {', '.join(written + ['analysis.json'])} in {out}/")
    if args.json:
        print(json.dumps(data))
    return EXIT_OK


def add_parsers(subparsers) -> None:
    """Add ``export-c`` and ``analyze`` to the ``ladrc`` command's subparsers."""
    from ..files import output_path
    from ..limits import MAX_POSES
    from .options import count

    e = subparsers.add_parser("export-c", help="write a controller as a C99 module (one header, one source)",
                              description="Write the scenario's controller NAME (of any registered type) as C99 generated "
                              "from its Python step, its gains, sample time and actuator limits baked in: <prefix>.h "
                              "and <prefix>.c with <prefix>_reset and <prefix>_step (prefix: the type, e.g. ladrc or "
                              "pid).")
    e.add_argument("scenario", metavar="SCENARIO", help="a .toml path or a built-in name")
    e.add_argument("--controller", required=True, metavar="NAME", help="the controller's table name")
    e.add_argument("--out", type=output_path, default=None, metavar="DIR",
                   help="output folder (default results/<name>/c/<controller>/)")
    e.add_argument("--float", dest="single", action="store_true",
                   help="single precision (float) instead of double")
    e.set_defaults(func=cmd_export_c)
    a = subparsers.add_parser("analyze", help="linear analysis of a controller: the coupled loop along the "
                              "reference, poles, b/b0 range, margins",
                              description="The whole sampled closed loop (coupled arm, every joint's controller, "
                              "zero-order hold, sensor delay) linearized at the start pose and at poses along the "
                              "reference: stable or not, and which joint's mode is the worst; per joint the margins "
                              "with the delay and the torque noise from the encoder. For LADRC also the single-joint "
                              "loops q'' = b u: observer and closed-loop poles, the stable range of b/b0.")
    a.add_argument("scenario", metavar="SCENARIO", help="a .toml path or a built-in name")
    a.add_argument("--controller", default=None, metavar="NAME",
                   help="a controller of the scenario, of any registered type (default: the first with an observer, "
                   "e.g. LADRC)")
    a.add_argument("--poses", type=count(0, MAX_POSES), default=8, metavar="N",
                   help=f"poses along the reference for the coupled analysis, besides the start pose (default 8, "
                   f"at most {MAX_POSES})")
    a.add_argument("--out", type=output_path, default=None, metavar="DIR",
                   help="folder for bode.png, stability_range.png, analysis.json (default results/<name>/analysis/)")
    a.add_argument("--no-plots", action="store_true", help="print only, write nothing")
    a.add_argument("--json", action="store_true", help="print the analysis as one JSON object on the last line")
    a.set_defaults(func=cmd_analyze)


def main(argv: list[str] | None = None) -> int:
    """Run ``export-c`` or ``analyze`` (the same as ``ladrc ...``)."""
    from .main import main as ladrc_main

    return ladrc_main(argv)



if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
