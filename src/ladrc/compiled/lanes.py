"""Lane versions of scalar compiled functions, generated from their source: one definition, two layouts.

The batch kernel (:mod:`.batch_kernel`) advances ``S`` samples of a study together, the samples as the
innermost, contiguous axis ("lanes"), so that the compiler can apply each arithmetic instruction to
several samples at once. The rigid-body dynamics it needs are the single-run functions of
:mod:`.dynamics` with every array given that trailing lane axis. They are not written again: this
module rewrites the scalar function's syntax tree mechanically and
:func:`write_module` stores the result as ``_lanes_generated.py`` (a plain module, so Numba can cache
and compile it ahead of time like any other). A test regenerates it and compares, so the file cannot
drift from its source.

The rewrite, for a function whose body is straight-line arithmetic on scalars and arrays inside
``for`` loops over joints:

* every subscript of an array argument ``a[i, c]`` becomes ``a[i, c, _l]`` (``_l`` the lane);
* the straight-line statements between loop heads (a *unit*) are wrapped in ``for _l in range(_nl):``
  (``_nl`` the length of the lane axis), innermost, so the lane loop is the one that vectorizes;
* a local that one unit reads before writing it (carried from the previous joint, or from another
  unit) lives in the register array ``regs[k, _l]``: loaded at the start of each unit that reads it,
  stored at the end of each unit that writes it; every other local stays a scalar;
* ``if <test>: break`` in a joint loop, with a test on loop indices only, ends a unit and stays a
  joint-level statement; other ``if`` statements stay inside their unit (per lane), but for one
  whose test reads only the function's scalars (the same in every lane), which stays a joint-level
  ``if`` around its rewritten branches;
* a call of another rewritten function passes its lane version the rest of ``regs``;
* a call of one of the spec's ``entrywise`` functions (per-sample functions that loop over every
  entry of the rows they are given: the plant's friction and drives) stays as it is: one call serves
  every lane.

Each lane's arithmetic is the scalar function's, operation for operation (``fastmath`` is off), so
lane ``l`` of the result is bit-identical to the scalar function on sample ``l``
(``tests/test_lanes.py``).
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from dataclasses import dataclass
from pathlib import Path

LANE = "_l"
LANES_NAME = "LANES"
REGS = "regs"
GENERATED = Path(__file__).with_name("_lanes_generated.py")


@dataclass(frozen=True)
class LaneSpec:
    """How to rewrite one function: its scalar (non-array) arguments and the array whose last axis
    gives the lane count."""

    name: str  #: the function's name in :mod:`.dynamics` (or :mod:`.kernel`)
    module: str  #: the module that defines it, relative to ``ladrc.compiled``
    scalars: tuple[str, ...]  #: arguments and locals that are the same in every lane (ints, shared floats)
    cols: tuple[tuple[str, str], ...] = ()  #: 2-D array arguments and the constant naming their column count
    entrywise: tuple[str, ...] = ()  #: functions it calls that loop over every entry: called as they are
    inline: bool = False  #: the lane version is inlined where it is called (:data:`._jit.INLINE`)


#: The functions the batch kernel needs in lane form.
_WS = (("ws", "WS_COLS"),)
SPECS = (
    LaneSpec("set_angles", "dynamics", (), _WS),
    LaneSpec("link_frames", "dynamics", ("n",), _WS + (("chain", "CHAIN_COLS"),)),
    LaneSpec("aba_at_angles", "dynamics", ("n",), _WS + (("chain", "CHAIN_COLS"),)),
    LaneSpec("_stage_angles", "kernel", ("c",), _WS),
)


def _flat(row: str) -> ast.expr:
    """The flat index of lane ``_l`` of row ``row`` in an array whose rows are :data:`LANES` long."""
    return ast.parse(f"({row}) * {LANES_NAME} + {LANE}", mode="eval").body


def _names(node: ast.AST, ctx: type) -> list[str]:
    return [n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, ctx)]


def _reads_writes(stmts: list[ast.stmt], written: set[str]) -> tuple[set[str], set[str]]:
    """Names read before being written in ``stmts`` (given those already ``written``), and the names
    written for certain; an ``if`` writes only what both of its branches write."""
    reads: set[str] = set()
    written = set(written)
    for s in stmts:
        if isinstance(s, ast.Assign):
            reads |= set(_names(s.value, ast.Load)) - written
            for t in s.targets:
                reads |= set(_names(t, ast.Load)) - written
                if isinstance(t, ast.Name):
                    written.add(t.id)
        elif isinstance(s, ast.AugAssign):
            reads |= (set(_names(s.value, ast.Load)) | set(_names(s.target, ast.Load))) - written
            if isinstance(s.target, ast.Name):
                reads |= {s.target.id} - written
                written.add(s.target.id)
        elif isinstance(s, ast.If):
            reads |= set(_names(s.test, ast.Load)) - written
            r1, w1 = _reads_writes(s.body, written)
            r2, w2 = _reads_writes(s.orelse, written)
            reads |= r1 | r2
            written |= w1 & w2
        elif isinstance(s, ast.Expr):
            reads |= set(_names(s.value, ast.Load)) - written
        else:
            raise ValueError(f"lanes: unsupported statement in a unit: {ast.unparse(s)}")
    return reads, written


def _assigned(stmts: list[ast.stmt]) -> set[str]:
    out: set[str] = set()
    for s in stmts:
        for n in ast.walk(s):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                out.add(n.id)
    return out


class _Rewriter:
    def __init__(self, fn: ast.FunctionDef, spec: LaneSpec, rewritten: dict[str, int]):
        self.fn = fn
        self.spec = spec
        self.rewritten = rewritten  # name -> number of registers it needs
        self.arrays = {a.arg for a in fn.args.args} - set(spec.scalars)
        self.units: list[list[ast.stmt]] = []

    # --- pass 1: split into units ------------------------------------------------------------
    def _is_scalar_stmt(self, s: ast.stmt) -> bool:
        scalars = self.spec.scalars

        def scalar_target(t: ast.expr) -> bool:
            if isinstance(t, ast.Tuple):
                return all(isinstance(e, ast.Name) and e.id in scalars for e in t.elts)
            return isinstance(t, ast.Name) and t.id in scalars

        if isinstance(s, ast.Assign) and all(scalar_target(t) for t in s.targets):
            return True
        if isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant):  # the docstring
            return True
        return False

    def _is_call(self, s: ast.stmt) -> bool:
        return (isinstance(s, ast.Expr) and isinstance(s.value, ast.Call) and isinstance(s.value.func, ast.Name)
                and s.value.func.id in self.rewritten)

    def _is_entrywise(self, s: ast.stmt) -> bool:
        return (isinstance(s, ast.Expr) and isinstance(s.value, ast.Call) and isinstance(s.value.func, ast.Name)
                and s.value.func.id in self.spec.entrywise)

    def _lane_free(self, e: ast.expr) -> bool:
        """Whether ``e`` is the same in every lane: it reads no local and no array but for its shape."""
        shapes = {id(n.value) for n in ast.walk(e) if isinstance(n, ast.Attribute) and n.attr == "shape"}
        used = {n.id for n in ast.walk(e) if isinstance(n, ast.Name) and id(n) not in shapes}
        return not (used & (self.arrays | self.locals))

    def _block(self, stmts: list[ast.stmt]) -> list:
        """A block as a list of items: ("unit", [stmts]) or ("stmt", stmt) or ("for", for, items)."""
        items: list = []
        unit: list[ast.stmt] = []

        def flush():
            if unit:
                items.append(("unit", list(unit)))
                self.units.append(items[-1][1])
                unit.clear()

        for s in stmts:
            if self._is_scalar_stmt(s):
                flush()
                items.append(("stmt", s))
            elif self._is_call(s):
                flush()
                items.append(("call", s))
            elif self._is_entrywise(s):
                flush()
                items.append(("stmt", s))
            elif isinstance(s, ast.For):
                flush()
                if s.orelse or not self._lane_free(s.iter):
                    raise ValueError(f"lanes: unsupported loop: {ast.unparse(s)[:80]}")
                items.append(("for", s, self._block(s.body)))
            elif (isinstance(s, ast.If) and len(s.body) == 1 and isinstance(s.body[0], ast.Break) and not s.orelse
                  and self._lane_free(s.test)):
                flush()
                items.append(("stmt", s))
            elif isinstance(s, ast.If) and self._lane_free(s.test) and self._scalar_test(s.test):
                flush()
                items.append(("if", s, self._block(s.body), self._block(s.orelse)))
            else:
                unit.append(s)
        flush()
        return items

    def _scalar_test(self, e: ast.expr) -> bool:
        """Whether ``e`` reads only the spec's scalars (and constants)."""
        return all(n.id in self.spec.scalars for n in ast.walk(e) if isinstance(n, ast.Name))

    # --- pass 2: emit --------------------------------------------------------------------------
    def _sub(self, node: ast.AST) -> ast.AST:
        arrays = self.arrays
        cols = dict(self.spec.cols)

        class Sub(ast.NodeTransformer):
            def visit_Subscript(self, n):
                self.generic_visit(n)
                if isinstance(n.value, ast.Name) and n.value.id in arrays:
                    elts = list(n.slice.elts) if isinstance(n.slice, ast.Tuple) else [n.slice]
                    if len(elts) == 2 and n.value.id in cols:
                        row = f"({ast.unparse(elts[0])}) * {cols[n.value.id]} + ({ast.unparse(elts[1])})"
                    elif len(elts) == 1 and n.value.id not in cols:
                        row = ast.unparse(elts[0])
                    else:
                        raise ValueError(f"lanes: unexpected subscript {ast.unparse(n)}")
                    return ast.Call(ast.Name("flat_load", ast.Load()), [n.value, _flat(row)], [])
                return n

        def store(s: ast.stmt) -> ast.stmt:
            if isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.targets[0], ast.Subscript):
                t = Sub().visit(s.targets[0])  # a flat_load call: its arguments are the address
                return ast.Expr(ast.Call(ast.Name("flat_store", ast.Load()), t.args + [Sub().visit(s.value)], []))
            if isinstance(s, ast.AugAssign) and isinstance(s.target, ast.Subscript):
                raise ValueError(f"lanes: augmented assignment to an array: {ast.unparse(s)}")
            if isinstance(s, ast.If):
                s.test = Sub().visit(s.test)
                s.body = [store(b) for b in s.body]
                s.orelse = [store(b) for b in s.orelse]
                return s
            return Sub().visit(s)

        return store(node)

    def _shapes(self, node: ast.AST) -> ast.AST:
        """``a.shape[0]`` of an array argument (now flat) as the original's row count."""
        arrays = self.arrays
        cols = dict(self.spec.cols)

        class Shape(ast.NodeTransformer):
            def visit_Subscript(self, n):
                self.generic_visit(n)
                v = n.value
                if (isinstance(v, ast.Attribute) and v.attr == "shape" and isinstance(v.value, ast.Name)
                        and v.value.id in arrays and isinstance(n.slice, ast.Constant) and n.slice.value == 0):
                    per_row = f"({cols[v.value.id]} * {LANES_NAME})" if v.value.id in cols else LANES_NAME
                    return ast.parse(f"({v.value.id}.shape[0] // {per_row})", mode="eval").body
                return n

        return Shape().visit(node)

    def _load_reg(self, name: str) -> ast.stmt:
        return ast.Assign([ast.Name(name, ast.Store())],
                          ast.Call(ast.Name("flat_load", ast.Load()),
                                   [ast.Name(REGS, ast.Load()), _flat(str(self.regs[name]))], []))

    def _store_reg(self, name: str) -> ast.stmt:
        return ast.Expr(ast.Call(ast.Name("flat_store", ast.Load()),
                                 [ast.Name(REGS, ast.Load()), _flat(str(self.regs[name])), ast.Name(name, ast.Load())],
                                 []))

    def _emit_unit(self, unit: list[ast.stmt]) -> ast.For:
        reads, _ = _reads_writes(unit, set())
        loads = sorted(reads & set(self.regs), key=self.regs.get)
        stores = sorted(_assigned(unit) & set(self.regs), key=self.regs.get)
        body: list[ast.stmt] = [self._load_reg(v) for v in loads]
        body += [self._sub(s) for s in unit]
        body += [self._store_reg(v) for v in stores]
        return ast.For(ast.Name(LANE, ast.Store()),
                       ast.Call(ast.Name("range", ast.Load()), [ast.Name(LANES_NAME, ast.Load())], []), body, [])

    def _emit(self, items: list) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for it in items:
            if it[0] == "unit":
                out.append(self._emit_unit(it[1]))
            elif it[0] == "stmt":
                out.append(self._shapes(it[1]))
            elif it[0] == "call":
                call = it[1].value
                callee = call.func.id
                rest = ast.parse(f"{self.nregs} * {LANES_NAME}", mode="eval").body
                regs = (ast.Name(REGS, ast.Load()) if self.nregs == 0 else  # (all of them: no view to make)
                        ast.Subscript(ast.Name(REGS, ast.Load()), ast.Slice(rest, None), ast.Load()))
                args = list(call.args) + [regs]
                out.append(ast.Expr(ast.Call(ast.Name(callee + "_lanes", ast.Load()), args, [])))
            elif it[0] == "if":
                out.append(ast.If(it[1].test, self._emit(it[2]) or [ast.Pass()], self._emit(it[3]), ))
            else:
                loop = it[1]
                out.append(ast.For(loop.target, self._shapes(loop.iter), self._emit(it[2]) or [ast.Pass()], []))
        return out

    def rewrite(self) -> tuple[ast.FunctionDef, int]:
        indices = {n.target.id for n in ast.walk(self.fn) if isinstance(n, ast.For)}
        self.locals = _assigned(self.fn.body) - set(self.spec.scalars) - indices
        body = self.fn.body
        doc = []
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
            doc, body = [body[0]], body[1:]
        items = self._block(body)
        crossing: set[str] = set()
        for unit in self.units:
            reads, _ = _reads_writes(unit, set())
            crossing |= reads & self.locals
        self.regs = {v: k for k, v in enumerate(sorted(crossing))}
        self.nregs = len(self.regs)
        callees = [it for it in ast.walk(self.fn) if isinstance(it, ast.Call) and isinstance(it.func, ast.Name)
                   and it.func.id in self.rewritten]
        total = self.nregs + max([self.rewritten[c.func.id] for c in callees], default=0)
        new_doc = ast.Expr(ast.Constant(f"Lane version of :func:`ladrc.compiled.{self.spec.module}.{self.fn.name}` "
                                        f"(generated by :mod:`ladrc.compiled.lanes`; ``regs``: shape "
                                        f"({total} LANES,), flat)."))
        args = ast.arguments(posonlyargs=[], args=list(self.fn.args.args) + [ast.arg(REGS)], kwonlyargs=[],
                             kw_defaults=[], defaults=[])
        fn = ast.FunctionDef(self.fn.name + "_lanes", args, [new_doc] + self._emit(items), [], None)
        del doc
        return fn, total


def _function(spec: LaneSpec) -> ast.FunctionDef:
    import importlib

    mod = importlib.import_module(f"ladrc.compiled.{spec.module}")
    fn = getattr(mod, spec.name)
    src = inspect.getsource(getattr(fn, "py_func", fn))
    tree = ast.parse(textwrap.dedent(src))
    node = tree.body[0]
    assert isinstance(node, ast.FunctionDef)
    return node


def _entrywise_imports() -> str:
    """The import lines of the ``entrywise`` functions, from the modules that define them."""
    import importlib

    by_module: dict[str, set[str]] = {}
    for spec in SPECS:
        mod = importlib.import_module(f"ladrc.compiled.{spec.module}")
        for name in spec.entrywise:
            by_module.setdefault(getattr(mod, name).__module__, set()).add(name)
    return "".join(f"from {'..' + m[len('ladrc.'):]} import {', '.join(sorted(names))}\n"
                   for m, names in sorted(by_module.items()))


def generate() -> str:
    """The source text of ``_lanes_generated.py``: every :data:`SPECS` function in lane form."""
    rewritten: dict[str, int] = {}
    fns: list[str] = []
    for spec in SPECS:
        fn, total = _Rewriter(_function(spec), spec, rewritten).rewrite()
        rewritten[spec.name] = total
        fns.append(f"@njit(**{'INLINE' if spec.inline else 'JIT'})\n" + ast.unparse(ast.fix_missing_locations(fn)))
    regs = "\n".join(f"{s.name.upper().lstrip('_')}_REGS = {rewritten[s.name]}" for s in SPECS)
    header = ('"""Generated by ``python -m ladrc.compiled.lanes`` from the functions in '
              ':data:`ladrc.compiled.lanes.SPECS`: do not edit."""\n'
              "import numpy as np\nfrom numba import njit\n\n"
              + _entrywise_imports() +
              "from ._jit import INLINE, JIT\nfrom ._unmanaged import flat_load, flat_store\nfrom .layout import LANES\n"
              "from .model import ARMATURE, CHAIN_COLS, COM, GRAVITY, INERTIA, MASS, PRISMATIC, ROT, TRANS, WS_C, WS_COS, "
              "WS_L, WS_P, WS_COLS, WS_Q, WS_S, WS_SIN, WS_U, WS_W\n\n"
              "#: Register rows each lane function needs (``regs``: shape (rows, lanes)).\n" + regs + "\n")
    return header + "\n\n" + "\n\n\n".join(fns) + "\n"


def write_module(path: Path = GENERATED) -> None:
    """Write :func:`generate`'s text to ``path`` (by default the package's ``_lanes_generated.py``)."""
    path.write_text(generate())


if __name__ == "__main__":
    write_module()
