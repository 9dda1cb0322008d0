"""The C emitter (``ladrc.export.emit_c``) on the subset in general, beyond the functions the export uses:
math functions, loops with steps, ``break``/``continue``, local arrays, integer arithmetic (with
Python's ``%`` and ``//`` on negative numbers), Python's ``min``/``max``; the C result equals Python's (within 2 units in the last place where libm and numpy's
transcendental functions may differ, exactly for the rest), in double; float compiles warning-free;
constructs outside the subset are refused with the construct named.
"""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from ladrc.export.emit_c import INT, REAL, Arr, CEmitter, EmitError

CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-ffp-contract=off"]

ROW_A, ROW_B = 0, 1
SCALE = 0.5
N = 9


def _helper(x, y):
    if x > y:
        return np.tanh(x - y)
    elif x < -y:
        return -np.sqrt(abs(x))
    return np.exp(-x * x) * np.copysign(1.0, y)


def kitchen_sink(par, x, out):
    n = x.shape[0]
    acc = np.zeros(n)
    total = 0.0
    for i in range(n - 1, -1, -1):
        acc[i] = _helper(x[i], par[ROW_B, i]) + SCALE * par[ROW_A, i]
        if acc[i] > 1.5:
            continue
        total += acc[i] * acc[i]
    for i in range(0, n, 2):
        out[i] = min(acc[i], total) + max(np.fabs(x[i]), 0.25)
        if i > 5:
            break
    for i in range(1, n, 2):
        out[i] = np.fmin(acc[i], 1.0) / float(i) + np.cos(x[i]) * np.sin(x[i]) + np.log(1.0 + x[i] * x[i])
    k = 0
    for i in range(n):
        if i != 3:
            k = k + i * 2 + (i * 7 - 20) % 3 - (i - 4) // 3 + (20 - i * 7) % -3 + (i - 4) // -3
    out[n - 1] = out[n - 1] + k / 7 + (total if not (total > 2.0 and k < 100) else -total)
    return total


def _driver(name: str) -> str:
    return f"""#include <stdio.h>
int main(void)
{{
    double par[2][{N}], x[{N}], out[{N}], r;
    int i;
    for (i = 0; i < {N}; ++i) {{
        if (scanf("%lf %lf %lf", &par[0][i], &par[1][i], &x[i]) != 3) return 1;
        out[i] = 0.0;
    }}
    r = {name}((const double (*)[{N}])par, x, out);
    for (i = 0; i < {N}; ++i) printf("%.17g\\n", out[i]);
    printf("%.17g\\n", r);
    return 0;
}}
"""


@needs_cc
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_general_subset_function_is_translated_faithfully(seed, tmp_path):
    rng = np.random.default_rng(seed)
    par, x = rng.uniform(-2, 2, (2, N)), rng.uniform(-2, 2, N)
    out = np.zeros(N)
    total = kitchen_sink(par, x, out)
    em = CEmitter("t", "double")
    name = em.function(kitchen_sink, [Arr(("2", str(N)), const=True, origin="par"), Arr((str(N),), const=True),
                                      Arr((str(N),))])
    src = "#include <math.h>\n" + em.enum() + em.definitions().replace(f"static double {name}", f"double {name}")
    (tmp_path / "k.c").write_text(src + _driver(name))
    exe = tmp_path / "k"
    proc = subprocess.run([CC, *FLAGS, "-o", str(exe), str(tmp_path / "k.c"), "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    data = "\n".join(f"{float(par[0, i])!r} {float(par[1, i])!r} {float(x[i])!r}" for i in range(N))
    got = np.array(subprocess.run([str(exe)], input=data, capture_output=True, text=True, check=True).stdout.split(),
                   dtype=float)
    np.testing.assert_array_max_ulp(got, np.append(out, total), maxulp=2)
    assert "T_ROW_A" in em.enum() and "t_helper_(" in src and "/* test_emit_c._helper */" in src


@needs_cc
def test_float_precision_uses_float_functions_and_literals(tmp_path):
    em = CEmitter("t", "float")
    em.function(kitchen_sink, [Arr(("2", str(N)), const=True), Arr((str(N),), const=True), Arr((str(N),))])
    src = em.definitions()
    assert "double" not in src and "tanhf(" in src and "sqrtf(" in src and "0.5f" in src
    (tmp_path / "k.c").write_text("#include <math.h>\n" + em.enum() + src + "int main(void) { return 0; }\n")
    proc = subprocess.run([CC, *FLAGS, "-Wno-unused-function", "-fsyntax-only", str(tmp_path / "k.c")],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def _slice(x, out):
    out[0] = x[1:][0]


def _power(x, out):
    out[0] = x[0] ** 2


def _floordiv(x, out):
    out[0] = x[0] // 2.0


def _while(x, out):
    i = 0
    while i < 3:
        i = i + 1
    out[0] = x[i]


def _string(x, out):
    s = "abc"
    out[0] = x[0]


def _alloc_in_loop(x, out):
    for i in range(x.shape[0]):
        w = np.zeros(3)
        out[i] = w[0]


def _unknown_size(x, out):
    m = int(x[0])
    w = np.zeros(m)
    out[0] = w[0]


def _loop_variable_after(x, out):
    for i in range(x.shape[0]):
        out[i] = x[i]
    out[0] = out[0] + i


def _upper_size(x, out):
    N = x.shape[0] + int(x[0])
    w = np.zeros(N)
    out[0] = w[0]


@pytest.mark.parametrize("fn,what", [(_slice, "a slice"), (_loop_variable_after, "read after its loop"),
                                     (_upper_size, "an array whose size is not a constant"), (_power, "the operator Pow"),
                                     (_floordiv, "the operator FloorDiv on reals"), (_while, "unsupported statement (While)"),
                                     (_string, "a constant that is not a number"),
                                     (_alloc_in_loop, "an array allocated inside a loop"),
                                     (_unknown_size, "an array whose size is not a constant")])
def test_constructs_outside_the_subset_are_refused(fn, what):
    em = CEmitter("t")
    with pytest.raises(EmitError, match=fn.__name__) as info:
        em.function(fn, [Arr(("4",), const=True), Arr(("4",))])
    assert what in str(info.value)


def test_writing_a_read_only_argument_is_refused():
    def writes(x, out):
        x[0] = out[0]

    with pytest.raises(EmitError, match="writes its argument 'x'"):
        CEmitter("t").function(writes, [Arr(("2", "3"), const=True), Arr(("3",))])
    assert CEmitter("t").written(writes) == {"x"}
    assert INT != REAL
