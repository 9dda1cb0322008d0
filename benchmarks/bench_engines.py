"""Closed-loop speed of the engines, side by side in one process.

    python benchmarks/bench_engines.py [--repeat N] [--quick] [--json FILE]

Runs, on the same scenarios:

* ``compiled``  — this project's compiled engine (one Numba kernel per run; the
  ahead-of-time module when it is built, else the JIT);
* ``pinocchio`` — this project's Pinocchio path (``ladrc.simulation.simulate_reference``:
  a Python loop, Pinocchio's ABA for the dynamics);
* ``mujoco``    — when ``mujoco`` is installed: the same URDF loaded into MuJoCo,
  ``mj_step`` with its RK4 integrator, driven by this project's NumPy controllers
  (``LADRC.update`` / ``PID.update``) and logging ``q, v, tau`` each step.

and prints each one's median (and min) of ``N`` timed runs after one warm-up, and
the ratios. Loop time only: the scenario is built and the compiled engine's tables
are prepared before the clock starts. Sections:

1. ``paper-tracking`` (20 s at 1 kHz, LADRC, LADRC-FF and PID): all three engines.
2. scaling with the number of joints: a sine-tracking LADRC on the UR5-like (6),
   arm7 (7) and chain12 (12) arms (``tests/data``), 20 s at 1 kHz.
3. scaling with the sample rate: ``paper-tracking``'s LADRC at 1, 4 and 10 kHz.
4. batch: 8 variants of ``paper-tracking``'s LADRC (different ``wc``) on 1 thread
   and on every core (``simulate_batch``), throughput ratio.

The slow Pinocchio path is timed on a shorter run where it would take minutes, and
its time is scaled to 20 s (marked ``*``); the loop is linear in the number of steps.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent / "tests" / "data"


CPU_TIMES: list[float] = []


def timed(fn, repeat: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn()`` over ``repeat`` runs after one warm-up.

    The median process CPU time is appended to ``CPU_TIMES`` (on a shared machine the
    wall time includes waiting for a core; for one thread the CPU time does not).
    """
    fn()
    times, cpu = [], []
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    CPU_TIMES.append(statistics.median(cpu))
    return statistics.median(times), min(times)


def machine() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform()}
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            key, _, value = line.partition(":")
            if key.strip() in ("Model name", "CPU(s)", "Thread(s) per core", "Core(s) per socket", "CPU max MHz"):
                info[key.strip()] = value.strip()
    except (OSError, subprocess.CalledProcessError):
        info["cpu"] = platform.processor()
    import numba
    import pinocchio

    info["numba"] = numba.__version__
    info["pinocchio"] = pinocchio.__version__
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:
        info["mujoco"] = None
    info["load_average_at_start"] = os.getloadavg()
    return info


# --------------------------------------------------------------------------------------------- engines


def compiled_runner(setup, names, duration=None):
    from ladrc.compiled.batch import setup_cases
    from ladrc.compiled.engine import kernels
    from ladrc.compiled.simulate import prepare

    loop = kernels().closed_loop
    prepared = []
    for c in setup_cases(setup, names):
        if duration is not None:
            c = replace(c, duration=duration)
        prepared.append(prepare(c.plant, c.controller, c.reference, c.disturbance, c.q0, c.v0, c.duration,
                                c.sample_time, name=c.name, reference_kind=c.reference_kind, sensor=c.sensor,
                                substeps=c.substeps, max_speed=c.max_speed)[0])

    def run():
        for args in prepared:
            loop(*args)

    return run


def pinocchio_runner(setup, names, duration=None):
    from ladrc.simulation import simulate_reference as simulate  # the reference engine (Python loop, Pinocchio)

    sc = setup.scenario
    ctrls = [(n, setup.make_controller(n)) for n in names]

    def run():
        for n, c in ctrls:
            simulate(setup.plant, c, setup.reference, setup.disturbance, setup.q0, setup.v0,
                     sc.duration if duration is None else duration, sc.sample_time, name=n,
                     reference_kind=sc.reference.kind, sensor=setup.sensor, substeps=sc.simulation.substeps,
                     on_divergence="return")

    return run


def mujoco_runner(setup, names, duration=None):
    """MuJoCo's RK4 ``mj_step`` on the scenario's URDF, driven by the NumPy controllers; None if unavailable."""
    try:
        import mujoco
    except ImportError:
        return None
    from ladrc.robot import builtin_urdf_text

    src = setup.robot.source
    text = builtin_urdf_text(src.split(":", 1)[1]) if src.startswith("builtin:") else Path(src).read_text()
    try:
        m = mujoco.MjModel.from_xml_string(text)
    except Exception as exc:  # noqa: BLE001 - report and skip
        print(f"  mujoco: cannot load {src}: {exc}")
        return None
    sc = setup.scenario
    h = sc.sample_time
    m.opt.timestep = h
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    m.dof_armature[:] = setup.plant.drives.rotor_inertia
    m.dof_damping[:] = setup.plant.drives.viscous
    rows = int(round((sc.duration if duration is None else duration) / h)) + 1
    ctrls = [setup.make_controller(n) for n in names]
    ref = setup.reference
    n = setup.n

    def run():
        for ctrl in ctrls:
            d = mujoco.MjData(m)
            d.qpos[:] = setup.q0
            d.qvel[:] = setup.v0
            ctrl.reset(setup.q0.copy(), setup.v0.copy())
            log_q, log_v, log_tau = np.empty((rows, n)), np.empty((rows, n)), np.empty((rows, n))
            for k in range(rows):
                t = k * h
                q_ref, v_ref, a_ref = ref.evaluate(t)
                tau = ctrl.update(t, d.qpos.copy(), q_ref, v_ref, a_ref)
                log_q[k] = d.qpos
                log_v[k] = d.qvel
                log_tau[k] = tau
                d.qfrc_applied[:] = tau
                mujoco.mj_step(m, d)

    return run


CPP_SOURCE = HERE / "cpp" / "pinocchio_loop.cpp"


def build_cpp() -> Path | None:
    """Compile ``cpp/pinocchio_loop.cpp`` against the Pinocchio of the ``pin`` wheel (headers under
    ``cmeel.prefix``) and Eigen (``$EIGEN_INCLUDE``, default ``/usr/include/eigen3``, e.g. Debian's
    ``libeigen3-dev``; the ``cmeel-eigen`` wheel's ``cmeel.prefix/include/eigen3`` works too), with
    ``-O3 -march=native``; cached next to the ahead-of-time kernels. ``None`` when it cannot."""
    import shutil

    import pinocchio

    from ladrc.compiled.engine import cache_root

    here = Path(pinocchio.__file__).resolve()
    prefix = next((p for p in here.parents if p.name == "cmeel.prefix"), here.parents[1] / "cmeel.prefix")
    eigen = Path(os.environ.get("EIGEN_INCLUDE", "/usr/include/eigen3"))  # or the cmeel-eigen wheel's
    cxx = shutil.which("g++") or shutil.which("c++")
    if cxx is None or not (prefix / "include" / "pinocchio").is_dir() or not eigen.is_dir():
        print("  C++ Pinocchio loop: skipped (needs g++, the pin wheel's headers and Eigen headers)")
        return None
    import hashlib

    key = hashlib.sha256(CPP_SOURCE.read_bytes() + pinocchio.__version__.encode()).hexdigest()[:12]
    exe = cache_root() / f"pinocchio_loop-{key}"
    if exe.exists():
        return exe
    exe.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cxx, "-O3", "-march=native", "-DNDEBUG", "-std=c++17", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
           "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", f"-I{prefix / 'include'}",
           f"-I{eigen}", str(CPP_SOURCE), "-o", str(exe), f"-L{prefix / 'lib'}", "-lpinocchio_default",
           f"-Wl,-rpath,{prefix / 'lib'}"]
    print("  building the C++ Pinocchio loop (about 2 minutes, once)...", flush=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        print("  C++ Pinocchio loop: build failed:\n" + done.stderr[-2000:])
        return None
    return exe


def cpp_params(setup, names, repeat: int) -> str:
    """The input of the C++ loop for a rigid, sine-reference, ideal-sensor scenario."""
    from ladrc.controllers import LADRC
    from ladrc.signals import SineReference

    sc = setup.scenario
    plant = setup.plant
    assert isinstance(setup.reference, SineReference) and not plant.any_flexible
    m = plant.robot.model
    n = setup.n
    fmt = lambda a: " ".join(repr(float(x)) for x in np.asarray(a, dtype=float).reshape(-1))  # noqa: E731
    lines = [f"{n} {int(round(sc.duration / sc.sample_time))} {sc.sample_time!r} {repeat} {len(names)}"]
    codes = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}
    for i in range(1, n + 1):
        j = m.joints[i]
        code = codes.get(j.shortname(), 3)
        axis = j.extract().axis if code == 3 else np.eye(3)[min(code, 2)]
        M, I = m.jointPlacements[i], m.inertias[i]
        lines.append(f"{code} {fmt(axis)} {fmt(M.rotation)} {fmt(M.translation)} {I.mass!r} {fmt(I.lever)} "
                     f"{fmt(I.inertia)}")
    ref = setup.reference
    for v in (m.armature, plant.drives.viscous, setup.q0, setup.v0, ref.offset, ref.amplitude, ref.omega, ref.phase):
        lines.append(fmt(np.broadcast_to(v, (n,))))
    for name in names:
        c = setup.make_controller(name)
        assert c.limits is None
        if isinstance(c, LADRC):
            from ladrc.controllers.ladrc import G1, G2

            lines.append(f"0 {int(c.feedforward)} {fmt(c.L[0])} {fmt(c.L[1])} {fmt(c.L[2])} {fmt(c.kp)} {fmt(c.kd)} "
                         f"{fmt(c.b0)} {fmt(c.params[G1])} {fmt(c.params[G2])} {fmt(np.zeros(n))}")
        else:
            assert c.derivative == "error" and c._i_max is None
            z = fmt(np.zeros(n))
            lines.append(f"1 0 {z} {z} {z} {fmt(c.kp)} {fmt(c.kd)} {fmt(np.ones(n))} {z} {z} {fmt(c.ki)}")
    return "\n".join(lines) + "\n"


def run_cpp(exe: Path, setup, names, repeat: int) -> list[tuple[float, float, np.ndarray]]:
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        fh.write(cpp_params(setup, names, repeat))
    done = subprocess.run([str(exe), fh.name], capture_output=True, text=True, check=True)
    os.unlink(fh.name)
    out = []
    for line in done.stdout.splitlines():
        parts = line.split()
        out.append((float(parts[3]), float(parts[5]), np.array([float(x) for x in parts[7:]])))
    return out


# --------------------------------------------------------------------------------------------- scenarios


def paper_tracking(sample_time: float | None = None):
    from ladrc.scenario import build, load_scenario, load_scenario_text, builtin_text

    if sample_time is None:
        return build(load_scenario("paper-tracking"))
    text = builtin_text("paper-tracking").replace("sample_time = 0.001", f"sample_time = {sample_time!r}")
    return build(load_scenario_text(text, "paper-tracking", Path.cwd()))


def arm_scenario(urdf: Path):
    from ladrc.scenario import build, load_scenario_text

    text = textwrap.dedent(f"""
        name = "{urdf.stem}-sine"
        duration = 20.0
        sample_time = 0.001
        [robot]
        urdf = "{urdf}"
        [robot.joints]
        gear_ratio = 100
        motor_inertia = 1e-4
        [initial]
        q = 0.2
        [reference]
        kind = "sine"
        offset = 0.2
        amplitude = 0.3
        omega = 1.5
        [controllers.LADRC]
        type = "ladrc"
        wc = 10
        feedforward = true
    """)
    return build(load_scenario_text(text, urdf.stem, urdf.parent))


# --------------------------------------------------------------------------------------------- main


def row(label, med, mn, per, extra="", scale=1.0):
    cpu = CPU_TIMES[-1] * scale if CPU_TIMES else float("nan")
    print(f"  {label:<34} median {med:8.4f} s  min {mn:8.4f} s  cpu {cpu:8.4f} s  per controller {per:8.4f} s"
          f"{extra}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="fewer repeats and shorter Pinocchio runs")
    p.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    p.add_argument("--cpp", action="store_true", help="also build and time the C++ Pinocchio loop")
    args = p.parse_args(argv)
    rep = 2 if args.quick else args.repeat
    out: dict = {"machine": machine(), "repeat": rep}
    from ladrc.compiled.engine import ensure_aot

    k = ensure_aot(lambda msg: print(f"ladrc: {msg}", file=sys.stderr))
    out["compiled_kernels"] = k.source
    print(f"machine: {out['machine'].get('Model name', '?')}, {out['machine'].get('CPU(s)', '?')} CPUs; "
          f"compiled kernels: {k.source}; median of {rep} runs after a warm-up\n")

    # 1. paper-tracking, three engines
    setup = paper_tracking()
    names = list(setup.scenario.controllers)
    nc = len(names)
    print(f"1. paper-tracking: {nc} controllers x 20 s at 1 kHz")
    res = {}
    med, mn = timed(compiled_runner(setup, names), rep)
    res["compiled"] = (med, mn)
    row("compiled", med, mn, med / nc)
    out["paper_tracking_compiled_cpu_s"] = CPU_TIMES[-1]
    pin_dur = 4.0 if args.quick else 20.0
    med, mn = timed(pinocchio_runner(setup, names, pin_dur), max(1, rep // 2) if pin_dur == 20.0 else rep)
    scale = 20.0 / pin_dur
    res["pinocchio"] = (med * scale, mn * scale)
    row("pinocchio" + ("*" if scale != 1 else ""), med * scale, mn * scale, med * scale / nc, scale=scale)
    mj = mujoco_runner(setup, names, 4.0)
    if mj is not None:
        med, mn = timed(mj, rep)
        res["mujoco"] = (med * 5.0, mn * 5.0)
        row("mujoco (NumPy controllers)*", med * 5.0, mn * 5.0, med * 5.0 / nc, scale=5.0)
    if args.cpp:
        exe = build_cpp()
        if exe is not None:
            runs = run_cpp(exe, setup, names, rep)
            med, mn = sum(r[0] for r in runs), sum(r[1] for r in runs)
            CPU_TIMES.append(float("nan"))
            res["cpp_pinocchio"] = (med, mn)
            row("C++ Pinocchio loop (-O3 -march=native)", med, mn, med / nc)
            from ladrc.compiled import setup_cases, simulate_batch

            final = [r.q[-1] for r in simulate_batch(setup_cases(setup), workers=1)]
            err = max(float(np.abs(r[2] - f).max()) for r, f in zip(runs, final))
            print(f"  C++ loop vs compiled engine: final q agree to {err:.2g} rad")
            out["cpp_vs_compiled_final_q_rad"] = err
    base = res["compiled"][0]
    print("  ratios to compiled: " + ", ".join(f"{k} {v[0] / base:.1f}x" for k, v in res.items() if k != "compiled"))
    out["paper_tracking"] = {k: {"median_s": v[0], "min_s": v[1], "per_controller_s": v[0] / nc}
                             for k, v in res.items()}

    # 2. joints
    print("\n2. joints: sine-tracking LADRC, 20 s at 1 kHz (one controller)")
    out["joints"] = {}
    for urdf in (DATA / "ur5_like.urdf", DATA / "arm7.urdf", DATA / "chain12.urdf"):
        s = arm_scenario(urdf)
        c = timed(compiled_runner(s, ["LADRC"]), rep)
        row(f"{urdf.stem} (n={s.n}) compiled", c[0], c[1], c[0])
        pd = 2.0
        pm = timed(pinocchio_runner(s, ["LADRC"], pd), max(1, rep // 2))
        pm = (pm[0] * 20 / pd, pm[1] * 20 / pd)
        row(f"{urdf.stem} (n={s.n}) pinocchio*", pm[0], pm[1], pm[0], f"  ratio {pm[0] / c[0]:.0f}x", scale=20 / pd)
        out["joints"][urdf.stem] = {"n": s.n, "compiled_s": c[0], "pinocchio_s": pm[0],
                                    "compiled_us_per_step": c[0] / 20000 * 1e6}

    # 3. sample rate
    print("\n3. sample rate: paper-tracking's LADRC, 20 s")
    out["rate"] = {}
    for hz in (1000, 4000, 10000):
        s = paper_tracking(1.0 / hz)
        c = timed(compiled_runner(s, ["LADRC"]), rep)
        row(f"{hz / 1000:g} kHz compiled", c[0], c[1], c[0], f"  {c[0] / (20 * hz) * 1e6:.2f} us/step")
        pd = 1.0 if hz > 1000 else 2.0
        pm = timed(pinocchio_runner(s, ["LADRC"], pd), 1)
        pm = (pm[0] * 20 / pd, pm[1] * 20 / pd)
        row(f"{hz / 1000:g} kHz pinocchio*", pm[0], pm[1], pm[0], f"  ratio {pm[0] / c[0]:.0f}x", scale=20 / pd)
        out["rate"][hz] = {"compiled_s": c[0], "pinocchio_s": pm[0], "compiled_us_per_step": c[0] / (20 * hz) * 1e6}

    # 4. batch
    from ladrc.compiled import engine, setup_cases, simulate_batch
    from ladrc.controllers import LADRC

    print("\n4. batch: 8 variants of paper-tracking's LADRC (20 s each)")
    base_case = setup_cases(setup, ["LADRC"])[0]
    b0 = setup.b0["LADRC"]
    cases = [replace(base_case, name=f"v{i}", controller=LADRC(1e-3, np.array([70, 15, 10, 10, 10, 10]) * f, b0,
                                                               wo_ratio=5))
             for i, f in enumerate(np.linspace(0.8, 1.2, 8))]
    workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    engine._KERNELS = engine.jit_kernels()  # the same (JIT, GIL-free) kernel on 1 and on all threads
    one = timed(lambda: simulate_batch(cases, workers=1), max(1, rep // 2))
    allc = timed(lambda: simulate_batch(cases, workers=workers), max(1, rep // 2))
    row("1 thread", one[0], one[1], one[0] / len(cases))
    row(f"{workers} threads", allc[0], allc[1], allc[0] / len(cases), f"  throughput {one[0] / allc[0]:.2f}x")
    out["batch"] = {"cases": len(cases), "workers": workers, "one_thread_s": one[0], "all_threads_s": allc[0],
                    "speedup": one[0] / allc[0]}
    out["machine"]["load_average_at_end"] = os.getloadavg()
    print(f"\nload average at start {out['machine']['load_average_at_start']}, at end {os.getloadavg()}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
