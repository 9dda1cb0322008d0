"""The generated C99 dynamics (``ladrc.export.dynamics_c``) are the model's dynamics.

Compiled with the flags of ``tests/test_export_c.py`` (warnings are failures) and fed random
states on every test arm, the C functions give, per quantity, within ``RTOL`` of the largest
``|value|`` of that quantity over the states:

* Pinocchio: ``rnea`` (+ ``F_v v``), ``nonLinearEffects`` (+ ``F_v v``), ``computeGeneralizedGravity``
  and ``crba`` (upper triangle mirrored), the reference, 1e-12 in ``double``, 1e-5 in ``float``
  (measured: below 1.3e-15 and 5e-7; single precision rounds every constant and operation);
* the compiled engine's Numba ``rnea``/``crba``, whose operations the C code repeats in the same
  order: bit for bit in ``double`` on x86-64 (no FMA contraction), else 1e-14;
* the identity ``D(q) a + h(q, v) == rnea(q, v, a)`` between the C functions themselves.

Where a quantity is zero at every state (the rotor's gravity), its scale is the torque scale.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from test_export_c import BIT_EXACT, _compile, needs_cc

from ladrc.compiled import dynamics as cd
from ladrc.compiled.model import chain_from_pinocchio
from ladrc.errors import InputError
from ladrc.export import CModule, chain_dynamics_c, dynamics_c_module, nominal_chain
from ladrc.robot import load_builtin, load_urdf
from ladrc.scenario import build, load_scenario

DATA = Path(__file__).parent / "data"
STATES = 20
RTOL = {"double": 1e-12, "float": 1e-5}

#: name -> (Pinocchio model, viscous friction F_v), the model the C code is generated from.
ARMS = {
    "paper-arm": lambda: _robot(load_builtin("paper-arm").replace(armature=np.full(6, 5.12), payload_mass=1.5)),
    "ur5-like": lambda: _robot(load_urdf(DATA / "ur5_like.urdf")),
    "arm7": lambda: _robot(load_urdf(DATA / "arm7.urdf")),
    "chain12": lambda: _robot(load_urdf(DATA / "chain12.urdf")),
    "rotor": lambda: _robot(load_urdf(DATA / "rotor.urdf")),
    "ur10": lambda: _robot(load_urdf(DATA / "ur10.urdf")),
    "xarm7": lambda: _robot(load_urdf(DATA / "xarm7.urdf")),
    # prismatic joints (one on an unaligned axis) and a published arm with its fingers locked
    "slider": lambda: _robot(load_urdf(DATA / "slider.urdf")),
    "panda": lambda: _robot(load_urdf(DATA / "panda.urdf")),
    # the nominal model of a scenario: rotor inertia as armature (5.12 kg m^2), Table 1 friction
    "paper-tracking-nominal": lambda: _nominal("paper-tracking"),
}

DRIVER = r"""
/* Test driver: per row of (q, v, a), writes rnea, nonlinear effects, gravity and crba. */
#include <stdio.h>
#include "{p}_dynamics.h"

#define NJ {P}_NJ

int main(int argc, char **argv)
{{
    FILE *in, *out;
    double rows_d, buf[3 * NJ], res[3 * NJ + NJ * NJ];
    {real} x[3 * NJ], tau[NJ], h[NJ], g[NJ], M[NJ * NJ];
    long rows, k;
    int i;
    if (argc != 3 || (in = fopen(argv[1], "rb")) == NULL || (out = fopen(argv[2], "wb")) == NULL) {{
        return 2;
    }}
    if (fread(&rows_d, sizeof(double), 1, in) != 1) {{
        return 3;
    }}
    rows = (long)rows_d;
    for (k = 0; k < rows; ++k) {{
        if (fread(buf, sizeof(double), 3 * NJ, in) != (size_t)(3 * NJ)) {{
            return 4;
        }}
        for (i = 0; i < 3 * NJ; ++i) {{
            x[i] = ({real})buf[i];
        }}
        {p}_rnea(x, x + NJ, x + 2 * NJ, tau);
        {p}_nonlinear_effects(x, x + NJ, h);
        {p}_gravity(x, g);
        {p}_crba(x, M);
        for (i = 0; i < NJ; ++i) {{
            res[i] = (double)tau[i];
            res[NJ + i] = (double)h[i];
            res[2 * NJ + i] = (double)g[i];
        }}
        for (i = 0; i < NJ * NJ; ++i) {{
            res[3 * NJ + i] = (double)M[i];
        }}
        fwrite(res, sizeof(double), 3 * NJ + NJ * NJ, out);
    }}
    fclose(in);
    fclose(out);
    return 0;
}}
"""


def _robot(robot):
    return robot.model, robot.viscous_friction.copy()


def _nominal(scenario: str):
    plant = build(load_scenario(scenario)).plant
    chain, viscous = nominal_chain(plant)
    np.testing.assert_array_equal(chain.armature, plant.drives.rotor_inertia)
    return plant.rigid_equivalent.model, viscous


def _states(n: int, seed: int = 5) -> np.ndarray:
    """``STATES`` rows of (q, v, a), shape (STATES, 3, n)."""
    return np.random.default_rng(seed).uniform(-1.5, 1.5, (STATES, 3, n))


def _run(module: CModule, workdir: Path, tag: str, states: np.ndarray, precision: str):
    """The C module's (tau, h, g, M) for ``states``: shapes (k, n), (k, n), (k, n), (k, n, n)."""
    k, _, n = states.shape
    exe = _compile(module, workdir, tag, DRIVER.format(p="arm", P="ARM", real=precision))
    src, dst = exe.parent / "states.bin", exe.parent / "out.bin"
    np.concatenate([[float(k)], states.ravel()]).astype("<f8").tofile(src)
    proc = subprocess.run([str(exe), str(src), str(dst)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = np.fromfile(dst, dtype="<f8").reshape(k, 3 * n + n * n)
    return out[:, :n], out[:, n:2 * n], out[:, 2 * n:3 * n], out[:, 3 * n:].reshape(k, n, n)


def _pinocchio(model, viscous: np.ndarray, states: np.ndarray):
    data = model.createData()
    tau, h, g, M = [], [], [], []
    for q, v, a in states:
        tau.append(pin.rnea(model, data, q, v, a) + viscous * v)
        h.append(pin.nonLinearEffects(model, data, q, v) + viscous * v)
        g.append(pin.computeGeneralizedGravity(model, data, q).copy())
        Mq = pin.crba(model, data, q)
        M.append(np.triu(Mq) + np.triu(Mq, 1).T)
    return np.array(tau), np.array(h), np.array(g), np.array(M)


def _numba(model, viscous: np.ndarray, states: np.ndarray):
    """The compiled engine's rnea/crba, with ``F_v v`` added as the C code adds it."""
    chain = cd.chain_array(chain_from_pinocchio(model))
    n = states.shape[2]
    ws, zero = cd.workspace(n), np.zeros(n)
    tau, h, g, M = [], [], [], []
    for q, v, a in states:
        for out, (vv, aa) in ((tau, (v, a)), (h, (v, zero)), (g, (zero, zero))):
            t = np.empty(n)
            cd.rnea(chain, q, vv, aa, ws, t)
            out.append(t if out is g or not np.any(viscous) else t + viscous * vv)
        Mq = np.empty((n, n))
        cd.crba(chain, q, ws, Mq)
        M.append(Mq)
    return np.array(tau), np.array(h), np.array(g), np.array(M)


def _worst(c: np.ndarray, ref: np.ndarray, floor: float) -> float:
    """Largest ``|c - ref|`` over the largest ``|ref|`` (``floor`` where ``ref`` is all zero)."""
    scale = float(np.abs(ref).max()) or floor
    return float(np.abs(c - ref).max() / scale)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("export_dynamics_c")


@needs_cc
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("arm", [a if a in ("paper-arm", "slider") else pytest.param(a, marks=pytest.mark.slow)
                                 for a in ARMS])  # the quick run: the paper arm and a prismatic chain
def test_generated_dynamics_match_pinocchio_and_the_compiled_engine(arm, precision, workdir):
    model, viscous = ARMS[arm]()
    n = model.nv
    chain = chain_from_pinocchio(model)
    module = dynamics_c_module(chain, prefix="arm", precision=precision, viscous=viscous,
                               origin=[f"test arm {arm}"])
    states = _states(n)
    got = _run(module, workdir, f"{arm}-{precision}", states, precision)
    ref = _pinocchio(model, viscous, states)
    torque_scale = float(np.abs(ref[0]).max())
    names = ("rnea", "nonlinear_effects", "gravity", "crba")
    for name, c, r in zip(names, got, ref):
        worst = _worst(c, r, torque_scale)
        print(f"{arm}/{precision}: {name} vs Pinocchio {worst:.3g} of the largest value")
        assert worst <= RTOL[precision], f"{name}: {worst:.3g} of the largest |value| (allowed {RTOL[precision]})"
    M, h, tau = got[3], got[1], got[0]
    identity = _worst(np.einsum("kij,kj->ki", M, states[:, 2]) + h, tau, torque_scale)
    assert identity <= 10 * RTOL[precision], f"D a + h != rnea: {identity:.3g}"
    assert np.array_equal(M, np.transpose(M, (0, 2, 1)))
    if precision == "double":
        for name, c, r in zip(names, got, _numba(model, viscous, states)):
            if BIT_EXACT:  # the same operations in the same order
                np.testing.assert_array_equal(c, r, err_msg=f"{name}: C differs from the compiled engine")
            else:
                assert _worst(c, r, torque_scale) <= 1e-14, name


def test_generated_code_is_plain_c99():
    model, viscous = ARMS["xarm7"]()
    module = dynamics_c_module(chain_from_pinocchio(model), prefix="xarm", viscous=viscous)
    h, c = module.header, module.source
    assert module.files.keys() == {"xarm_dynamics.h", "xarm_dynamics.c"}
    assert "#ifndef XARM_DYNAMICS_H_INCLUDED" in h and "#define XARM_NJ 7" in h
    assert re.search(r"void xarm_rnea\(const double q\[XARM_NJ\], const double v\[XARM_NJ\], "
                     r"const double a\[XARM_NJ\], double tau\[XARM_NJ\]\);", h)
    assert "void xarm_crba(const double q[XARM_NJ], double M[XARM_NJ * XARM_NJ]);" in h
    assert "void xarm_gravity(const double q[XARM_NJ], double g[XARM_NJ]);" in h
    assert re.findall(r"#include <(\w+)\.h>", c) == ["math"]
    assert "malloc" not in c
    assert "static const double XARM_VISCOUS[XARM_NJ] = {10.0, 10.0, 5.0, 5.0, 5.0, 2.0, 2.0};" in c
    # every constant reads back as the same double: the packed chain of the compiled engine
    chain = chain_from_pinocchio(model)
    body = re.search(r"XARM_CHAIN\[XARM_NJ \+ 1\]\[XARM_CHAIN_COLS\] = \{(.*?)\n\};", c, re.S).group(1)
    rows = [[float(x.strip("() ")) for x in row.split(",")] for row in re.findall(r"\{([^{}]*)\}", body)]
    np.testing.assert_array_equal(rows, cd.chain_array(chain))
    # generated from the compiled engine's source, and says so
    assert "from the Python source of ladrc.compiled.dynamics.rnea and crba" in h
    for fn in ("ladrc.compiled.dynamics.rnea", "ladrc.compiled.dynamics.crba", "ladrc.compiled.dynamics.link_frames"):
        assert f"/* {fn} */" in c
    flt = dynamics_c_module(chain, prefix="xarm", precision="float", viscous=viscous)
    assert "double" not in flt.header + flt.source and "cosf(q[i])" in flt.source
    # no friction: no friction term at all
    assert "VISCOUS" not in dynamics_c_module(chain, prefix="xarm").source


@needs_cc
def test_chain_dynamics_c_embeds_in_another_module(workdir):
    """The (source, declarations) pair compiles inside a module that has its own joint-count macro."""
    model, viscous = ARMS["ur10"]()
    src, decl = chain_dynamics_c(chain_from_pinocchio(model), "ctl", "double", viscous=viscous, nj="CTL_NJ")
    assert "void ctl_rnea(const double q[CTL_NJ]" in decl
    header = f"#ifndef CTL_H\n#define CTL_H\n#define CTL_NJ 6\n{decl}#endif\n"
    source = '#include "ctl.h"\n#include <math.h>\n' + src
    module = CModule("ctl", "double", "ctl.h", "ctl.c", header, source)
    main = ('#include <stdio.h>\n#include "ctl.h"\nint main(void)\n{\n    const double q[CTL_NJ] = {0.1, 0.2, 0.3, '
            '0.4, 0.5, 0.6};\n    double g[CTL_NJ];\n    ctl_gravity(q, g);\n    printf("%.17g\\n", g[1]);\n'
            '    return 0;\n}\n')
    exe = _compile(module, workdir, "embedded", main)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    ref = pin.computeGeneralizedGravity(model, model.createData(), q)
    assert abs(float(out) - ref[1]) <= 1e-12 * np.abs(ref).max()


def test_bad_arguments_are_input_errors():
    chain = chain_from_pinocchio(load_urdf(DATA / "rotor.urdf").model)
    with pytest.raises(InputError, match="prefix"):
        chain_dynamics_c(chain, "Arm-1")
    with pytest.raises(InputError, match="precision"):
        chain_dynamics_c(chain, "arm", "half")
    with pytest.raises(InputError, match="viscous: expected 1 values, got 2"):
        chain_dynamics_c(chain, "arm", viscous=[1.0, 2.0])
