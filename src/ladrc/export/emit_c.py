"""C99 from the per-sample functions' Python source: one definition, a third driver.

The per-sample functions (:func:`ladrc._subset.numba_subset`, and the serial-chain dynamics of
:mod:`ladrc.compiled.dynamics`) are written in the subset of Python that Numba compiles. This
module reads their syntax tree and writes the same function in C99, statement for statement and
operation for operation, so that the C code in ``double`` does what Python and Numba do, bit for
bit, when it is compiled without contraction of ``a*b + c`` into fused multiply-adds
(``-ffp-contract=off``; gcc's default with ``-std=c99``).

The subset it accepts, and how each piece is written:

* **Types**, inferred from the call site and the assignments (nothing is annotated): a value is a
  *real* (``double``, or ``float`` in single precision), an *int* (loop indices, ``a.shape[k]``,
  integer constants and arithmetic, comparisons and booleans) or an *array* of reals with known
  dimensions. An array argument is a C array parameter (``real a[]``, ``real a[][D1]...``),
  ``const`` where the function (and every function it passes it to) never writes it; a row
  ``a[i]`` of an array is a pointer to that row; ``np.zeros(shape)`` / ``np.empty(shape)`` at a
  function's top level with a shape of constant dimensions is a local array (zero-filled).
* **Statements**: assignments to locals and to array elements, augmented assignments, ``if`` /
  ``elif`` / ``else``, ``for i in range(...)`` with a constant step, ``break``, ``continue``,
  ``return``, calls. Every expression is written fully parenthesized in Python's evaluation order
  (``a + b + c`` is ``((a + b) + c)``), so C's precedence and associativity never decide.
* **Names**: a module-level integer constant (a named row such as ``Z1``, a column such as
  ``WS_COS``) is an ``enum`` constant ``PREFIX_NAME`` (:meth:`CEmitter.constant`); a module-level
  float is its literal; a float literal is the shortest decimal that reads back as the same double
  (``f``-suffixed in single precision); a local or argument keeps its name (``_`` appended where it
  is a C keyword).
* **Calls**: another function of the subset is emitted too (``static``, ``prefix_name_``), once
  per distinct specialization; the math functions of :data:`MATH` map to ``<math.h>``
  (``sqrtf`` etc. in single precision); ``min``/``max`` of two values keep Python's
  semantics (``b < a ? b : a``); ``float(x)`` and ``int(x)`` are casts.

Integer ``%`` and ``//`` keep Python's signs (``((a % b) + b) % b``). Anything else (slices, tuples,
``while``, ``**``, ``//`` and ``%`` of reals, strings, objects, an array allocated in
a loop or of a size that is not a constant, a loop variable read after its loop, an argument written
that the caller gave read-only) is refused with :class:`EmitError` naming the function and the
construct: the emitter never guesses. Generated code carries, above each function, the qualified
name of the Python function it is (``/* ladrc.controllers.ladrc.ladrc_law */``).
"""

from __future__ import annotations

import ast
import functools
import inspect
import math
import textwrap
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from .escape import c_comment_line

__all__ = ["Arr", "CEmitter", "EmitError", "INT", "MATH", "REAL", "c_real_literal"]

REAL, INT = "real", "int"

C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary NULL NAN HUGE_VAL HUGE_VALF main
sqrt exp log tanh cos sin tan fabs copysign hypot atan2 atan fmin fmax floor ceil isnan isfinite isinf
sqrtf expf logf tanhf cosf sinf tanf fabsf copysignf hypotf atan2f atanf fminf fmaxf floorf ceilf""".split())


class EmitError(ValueError):
    """A construct outside the subset the C emitter accepts (the message names the function and it)."""


@dataclass(frozen=True)
class Arr:
    """An array value: real elements, C dimensions (integer constant expressions, as text), whether
    it is read-only where it comes from, and the name of the top-level argument it belongs to (for
    the table of named rows)."""

    dims: tuple[str, ...]
    const: bool = False
    origin: str | None = None

    @property
    def ndim(self) -> int:
        return len(self.dims)


def _math_table() -> dict[int, tuple[str, int, str]]:
    """id(python function) -> (C name, arity, result kind); the float variant appends ``f`` (where marked)."""
    entries = [
        (("sqrt",), "sqrt", 1, REAL), (("exp",), "exp", 1, REAL), (("log",), "log", 1, REAL),
        (("tanh",), "tanh", 1, REAL), (("cos",), "cos", 1, REAL), (("sin",), "sin", 1, REAL),
        (("tan",), "tan", 1, REAL), (("fabs",), "fabs", 1, REAL), (("copysign",), "copysign", 2, REAL),
        (("hypot",), "hypot", 2, REAL), (("atan2",), "atan2", 2, REAL),
    ]
    table: dict[int, tuple[str, int, str]] = {}
    for names, cname, arity, kind in entries:
        for mod in (np, math):
            for nm in names:
                if hasattr(mod, nm):
                    table[id(getattr(mod, nm))] = (cname, arity, kind)
    for obj, cname, arity, kind in ((np.abs, "fabs", 1, REAL), (abs, "fabs", 1, REAL), (np.arctan2, "atan2", 2, REAL),
                                    (np.arctan, "atan", 1, REAL), (math.atan, "atan", 1, REAL),
                                    (np.fmin, "fmin", 2, REAL), (np.fmax, "fmax", 2, REAL), (np.floor, "floor", 1, REAL),
                                    (np.ceil, "ceil", 1, REAL), (np.isnan, "isnan", 1, INT),
                                    (math.isnan, "isnan", 1, INT), (np.isfinite, "isfinite", 1, INT),
                                    (math.isfinite, "isfinite", 1, INT), (np.isinf, "isinf", 1, INT),
                                    (math.isinf, "isinf", 1, INT)):
        table[id(obj)] = (cname, arity, kind)
    return table


#: The math functions a subset function may call, by the Python object (numpy or math), with their C names.
MATH = _math_table()
_MACROS = {"isnan", "isfinite", "isinf"}  # type-generic in C99: no f variant


def c_real_literal(x: float, precision: str) -> str:
    """``x`` as a C literal of ``precision`` ("double" or "float"): the shortest decimal that reads back
    as the same double (``f``-suffixed for float); ``HUGE_VAL``/``HUGE_VALF`` for infinities, ``NAN``."""
    x = float(x)
    huge = "HUGE_VALF" if precision == "float" else "HUGE_VAL"
    if x == math.inf:
        return huge
    if x == -math.inf:
        return f"(-{huge})"
    if x != x:
        return "NAN"
    text = repr(x)
    if "e" not in text and "." not in text:
        text += ".0"
    text += "f" if precision == "float" else ""
    return f"({text})" if text.startswith("-") else text


def _source_of(fn: Callable) -> tuple[ast.FunctionDef, dict, str]:
    py = getattr(fn, "py_func", fn)
    return _parsed(py)


@functools.lru_cache(maxsize=None)
def _parsed(py: Callable) -> tuple[ast.FunctionDef, dict, str]:
    """The syntax tree of ``py`` (read once per function; the tree is never modified)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(py)))
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise EmitError(f"{py.__qualname__}: not a function definition")
    return node, py.__globals__, f"{py.__module__}.{py.__qualname__}"


def _subset_function(obj: object) -> Callable | None:
    """The plain Python function behind ``obj`` (a function or a Numba dispatcher), else None."""
    py = getattr(obj, "py_func", obj)
    return py if inspect.isfunction(py) else None


@dataclass
class _Fn:
    """What is known of one function's specialization."""

    name: str
    cname: str
    ret: str | None
    written: frozenset[int]  # positions of array parameters the function writes
    text: str = ""


@dataclass
class _Ctx:
    """One function being translated: its environment and output."""

    qualname: str
    globals: dict
    env: dict[str, object] = field(default_factory=dict)  # name -> REAL | INT | Arr
    ints: dict[str, str] = field(default_factory=dict)  # int locals with a constant value (C expression)
    arrays: dict[str, Arr] = field(default_factory=dict)  # local arrays (np.zeros)
    views: dict[str, str] = field(default_factory=dict)  # local -> the array it is a row of
    returns: list[str] = field(default_factory=list)
    emit: bool = False


class CEmitter:
    """Translates subset functions into C functions of one module (``prefix``, ``precision``).

    :meth:`function` emits a function for given argument kinds (and everything it calls) and returns
    its C name; :meth:`definitions` is the C text of every function emitted so far, callees first;
    :meth:`enum` the ``enum`` of the integer constants they use; :attr:`rows` the named rows each
    top-level argument was indexed with; :attr:`sources` the Python functions translated.
    """

    def __init__(self, prefix: str, precision: str = "double") -> None:
        if precision not in ("double", "float"):
            raise EmitError(f"precision: expected 'double' or 'float', got {precision!r}")
        self.prefix = prefix
        self.precision = precision
        self.real = precision
        self.uses_math = False
        self.constants: dict[str, int] = {}  # C name -> value
        self._const_names: dict[tuple[str, str], str] = {}  # (module, name) -> C name
        self.rows: dict[str, dict[int, str]] = {}  # origin -> {row: C constant name}
        self.sources: list[str] = []
        self._specs: dict[tuple, _Fn] = {}
        self._order: list[_Fn] = []
        self._by_cname: dict[str, str] = {}  # C name -> text (dedup)
        self._written: dict[str, frozenset[str]] = {}

    # ---- public --------------------------------------------------------------------------------------
    def function(self, fn: Callable, args: list[object], *, name: str | None = None) -> str:
        """Emit ``fn`` specialized for ``args`` (each :data:`REAL`, :data:`INT` or an :class:`Arr`); its C name."""
        return self._specialize(fn, tuple(args), emit=True, name=name).cname

    def written(self, fn: Callable) -> frozenset[str]:
        """The array parameters of ``fn`` that it (or a function it passes them to) writes."""
        node, glb, qual = _source_of(fn)
        return self._written_params(node, glb, qual)

    def definitions(self) -> str:
        """The C text of every emitted function, each callee before its callers."""
        return "\n".join(f.text for f in self._order)

    def enum(self, names: list[str] | None = None, comment: str = "") -> str:
        """``enum { NAME = value, ... };`` of the constants ``names`` (default: all used)."""
        names = sorted(self.constants, key=lambda k: (self.constants[k], k)) if names is None else names
        if not names:
            return ""
        body = ",\n".join(f"    {k} = {self.constants[k]}" for k in names)
        lead = f"/* {c_comment_line(comment)} */\n" if comment else ""
        return f"{lead}enum {{\n{body}\n}};\n"

    def literal(self, x: float) -> str:
        """A real literal of this module's precision (records ``<math.h>`` for infinities and NaN)."""
        text = c_real_literal(x, self.precision)
        if "HUGE_VAL" in text or text == "NAN":
            self.uses_math = True
        return text

    def constant(self, module: str, name: str, value: int) -> str:
        """The C name of the integer constant ``module.name``: ``PREFIX_NAME`` (``NAME`` itself where it
        already starts with ``PREFIX_``), ``PREFIX_MODULE_NAME`` where two modules' constants of one
        name differ."""
        key = (module, name)
        if key in self._const_names:
            return self._const_names[key]
        P = self.prefix.upper()
        cand = name if name.upper().startswith(P + "_") else f"{P}_{name}"
        if cand in self.constants and self.constants[cand] != value:
            cand = f"{P}_{module.rsplit('.', 1)[-1].upper()}_{name}"
        if cand in self.constants and self.constants[cand] != value:
            raise EmitError(f"constant {module}.{name}: the C name {cand} is taken by another value")
        self.constants[cand] = int(value)
        self._const_names[key] = cand
        return cand

    # ---- analysis ------------------------------------------------------------------------------------
    def _written_params(self, node: ast.FunctionDef, glb: dict, qual: str) -> frozenset[str]:
        if qual in self._written:
            return self._written[qual]
        self._written[qual] = frozenset()  # (no recursion in the subset)
        params = [a.arg for a in node.args.args]
        alias: dict[str, str] = {p: p for p in params}

        def root(e: ast.expr) -> str | None:
            while isinstance(e, ast.Subscript):
                e = e.value
            return alias.get(e.id) if isinstance(e, ast.Name) else None

        out: set[str] = set()
        for s in ast.walk(node):
            if isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.targets[0], ast.Name):
                r = root(s.value) if isinstance(s.value, (ast.Subscript, ast.Name)) else None
                if r is not None:
                    alias[s.targets[0].id] = r
        for s in ast.walk(node):
            targets = s.targets if isinstance(s, ast.Assign) else [s.target] if isinstance(s, ast.AugAssign) else []
            for t in targets:
                if isinstance(t, ast.Subscript):
                    r = root(t)
                    if r is not None:
                        out.add(r)
            if isinstance(s, ast.Call):
                callee = self._resolve(s.func, glb)
                sub = _subset_function(callee) if callee is not None else None
                if sub is None or id(callee) in MATH:
                    continue
                cnode, cglb, cqual = _source_of(sub)
                cw = self._written_params(cnode, cglb, cqual)
                cparams = [a.arg for a in cnode.args.args]
                for p, a in zip(cparams, s.args):
                    if p in cw:
                        r = root(a)
                        if r is not None:
                            out.add(r)
        result = frozenset(out & set(params))
        self._written[qual] = result
        return result

    @staticmethod
    def _resolve(e: ast.expr, glb: dict) -> object | None:
        if isinstance(e, ast.Name):
            if e.id in glb:
                return glb[e.id]
            import builtins

            return getattr(builtins, e.id, None)
        if isinstance(e, ast.Attribute):
            base = CEmitter._resolve(e.value, glb)
            return getattr(base, e.attr, None) if base is not None else None
        return None

    # ---- specialization ------------------------------------------------------------------------------
    def _specialize(self, fn: Callable, args: tuple, *, emit: bool, name: str | None = None) -> _Fn:
        node, glb, qual = _source_of(fn)
        params = [a.arg for a in node.args.args]
        if len(args) != len(params):
            raise EmitError(f"{qual}: called with {len(args)} arguments, takes {len(params)}")
        written = self._written_params(node, glb, qual)
        _check_loop_variables(node, qual)
        kinds = []
        for p, a in zip(params, args):
            if isinstance(a, Arr):
                if p in written and a.const:
                    raise EmitError(f"{qual}: writes its argument {p!r}, given a read-only array")
                kinds.append(replace(a, const=p not in written and (a.ndim == 1 or a.const)))
            else:
                kinds.append(a)
        key = (qual, tuple(kinds), name)
        if key in self._specs and (self._specs[key].text or not emit):
            return self._specs[key]
        ctx = _Ctx(qual, glb)
        ctx.env = {p: k for p, k in zip(params, kinds)}
        body = [s for s in node.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        for _ in range(8):  # types to a fixed point (a local first an int, later a real, is a real)
            before = dict(ctx.env)
            ctx.returns = []
            self._stmts(ctx, body, 0, toplevel=True)
            if ctx.env == before:
                break
        else:
            raise EmitError(f"{qual}: the types of its locals do not settle")
        ret = None
        if ctx.returns:
            ret = REAL if REAL in ctx.returns else INT
            if any(isinstance(r, Arr) for r in ctx.returns):
                raise EmitError(f"{qual}: returns an array")
        base = name or self._static_name(node.name)
        spec = _Fn(node.name, base, ret, frozenset(i for i, p in enumerate(params) if p in written))
        if not emit:
            self._specs.setdefault(key, spec)
            return spec
        ctx.emit = True
        lines = self._stmts(ctx, body, 1, toplevel=True)
        loaded = {n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        decl_params = ", ".join(self._param_decl(p, k) for p, k in zip(params, kinds)) or "void"
        locals_ = [n for n in ctx.env if n not in params]
        decls = []
        for v in locals_:
            k = ctx.env[v]
            if v in ctx.arrays:
                a = ctx.arrays[v]
                decls.append(f"    {self.real} {_cname(v)}{''.join(f'[{d}]' for d in a.dims)} = {{0}};")
            elif isinstance(k, Arr):
                const = "const " if k.const else ""
                if k.ndim == 1:
                    decls.append(f"    {const}{self.real} *{_cname(v)} = 0;")
                else:
                    decls.append(f"    {const}{self.real} (*{_cname(v)}){''.join(f'[{d}]' for d in k.dims[1:])} = 0;")
            elif k == INT:
                decls.append(f"    int {_cname(v)} = 0;")
            else:
                decls.append(f"    {self.real} {_cname(v)} = {self.literal(0.0)};")
        unused = [f"    (void){_cname(v)};" for v in [*params, *locals_] if v not in loaded]
        rtype = "void" if ret is None else ("int" if ret == INT else self.real)
        doc = f"/* {c_comment_line(qual)} */"
        cname = base
        text = (f"{doc}\nstatic {rtype} {cname}({decl_params})\n{{\n" + "\n".join(decls + unused + lines)
                + ("\n" if decls or unused or lines else "") + "}\n")
        k = 2
        while cname in self._by_cname and self._by_cname[cname] != text:
            cname = f"{base}{k}"
            text = text.replace(f" {base}(", f" {cname}(", 1)
            k += 1
        spec.cname = cname
        spec.text = text
        self._specs[key] = spec
        if cname not in self._by_cname:
            self._by_cname[cname] = text
            self._order.append(spec)
            if qual not in self.sources:
                self.sources.append(qual)
        return spec

    def _static_name(self, pyname: str) -> str:
        p = self.prefix
        stem = pyname.strip("_")
        stem = stem[len(p) + 1:] if stem.startswith(p + "_") else stem
        return f"{p}_{stem}_"

    def _param_decl(self, p: str, k: object) -> str:
        if isinstance(k, Arr):
            const = "const " if k.const else ""
            return f"{const}{self.real} {_cname(p)}[]{''.join(f'[{d}]' for d in k.dims[1:])}"
        return f"int {_cname(p)}" if k == INT else f"{self.real} {_cname(p)}"

    # ---- statements ----------------------------------------------------------------------------------
    def _stmts(self, ctx: _Ctx, stmts: list[ast.stmt], depth: int, toplevel: bool = False) -> list[str]:
        out: list[str] = []
        for s in stmts:
            out += self._stmt(ctx, s, depth, toplevel)
        return out

    def _err(self, ctx: _Ctx, node: ast.AST, what: str) -> EmitError:
        return EmitError(f"{ctx.qualname}: {what}: {ast.unparse(node)[:100]}")

    def _set(self, ctx: _Ctx, name: str, kind: object, node: ast.AST) -> None:
        old = ctx.env.get(name)
        if old is None or old == kind:
            ctx.env[name] = kind
        elif isinstance(old, Arr) or isinstance(kind, Arr):
            if not (isinstance(old, Arr) and isinstance(kind, Arr) and old.dims == kind.dims):
                raise self._err(ctx, node, f"{name!r} is both an array and a scalar (or arrays of two shapes)")
            ctx.env[name] = replace(old, const=old.const or kind.const)
        else:
            ctx.env[name] = REAL  # int and real: real

    def _stmt(self, ctx: _Ctx, s: ast.stmt, depth: int, toplevel: bool) -> list[str]:
        ind = "    " * depth
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant):
                return []
            if not isinstance(s.value, ast.Call):
                raise self._err(ctx, s, "an expression statement that is not a call")
            text, _ = self._expr(ctx, s.value)
            return [f"{ind}{text};"]
        if isinstance(s, ast.Pass):
            return []
        if isinstance(s, ast.Assign):
            if len(s.targets) != 1:
                raise self._err(ctx, s, "chained assignment")
            t = s.targets[0]
            if isinstance(t, ast.Name):
                if _is_alloc(s.value, ctx.globals):
                    if not toplevel:
                        raise self._err(ctx, s, "an array allocated inside a loop or a branch")
                    arr = self._alloc(ctx, s.value)
                    ctx.arrays[t.id] = arr
                    self._set(ctx, t.id, arr, s)
                    return []
                text, kind = self._expr(ctx, s.value)
                if t.id in ctx.arrays:
                    raise self._err(ctx, s, f"the local array {t.id!r} assigned again")
                if isinstance(kind, Arr):
                    if not isinstance(s.value, ast.Subscript):
                        raise self._err(ctx, s, "an array alias that is not a row")
                    ctx.views[t.id] = ast.unparse(s.value)
                self._set(ctx, t.id, kind, s)
                const = self._const_dims(ctx, text) if kind == INT and toplevel and _constant_int(text, ctx) \
                    else "?"
                ctx.ints[t.id] = const if ctx.ints.get(t.id) in (None, const) else "?"
                return [f"{ind}{_cname(t.id)} = {text};"]
            if isinstance(t, ast.Subscript):
                lhs, lk = self._expr(ctx, t)
                if isinstance(lk, Arr):
                    raise self._err(ctx, s, "assignment to an array row (a slice)")
                text, kind = self._expr(ctx, s.value)
                if isinstance(kind, Arr):
                    raise self._err(ctx, s, "an array stored into an element")
                return [f"{ind}{lhs} = {text};"]
            raise self._err(ctx, s, "assignment to a tuple or an attribute")
        if isinstance(s, ast.AugAssign):
            op = _BINOPS.get(type(s.op))
            if op is None:
                raise self._err(ctx, s, "this augmented assignment")
            if isinstance(s.target, ast.Name):
                tk = ctx.env.get(s.target.id)
                if tk is None:
                    raise self._err(ctx, s, f"{s.target.id!r} read before it is assigned")
                vtext, vk = self._expr(ctx, s.value)
                if isinstance(vk, Arr) or isinstance(tk, Arr):
                    raise self._err(ctx, s, "augmented assignment of arrays")
                new = REAL if REAL in (tk, vk) or op == "/" else INT
                self._set(ctx, s.target.id, new, s)
                ctx.ints[s.target.id] = "?"
                return [f"{ind}{_cname(s.target.id)} {op}= {_strip(vtext)};"]
            lhs, lk = self._expr(ctx, s.target)
            vtext, vk = self._expr(ctx, s.value)
            if isinstance(lk, Arr) or isinstance(vk, Arr):
                raise self._err(ctx, s, "augmented assignment of arrays")
            return [f"{ind}{lhs} {op}= {vtext};"]
        if isinstance(s, ast.If):
            test, _ = self._scalar(ctx, s.test)
            lines = [f"{ind}if ({_strip(test)}) {{"] + self._stmts(ctx, s.body, depth + 1)
            orelse = s.orelse
            while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                e = orelse[0]
                t2, _ = self._scalar(ctx, e.test)
                lines += [f"{ind}}} else if ({_strip(t2)}) {{"] + self._stmts(ctx, e.body, depth + 1)
                orelse = e.orelse
            if orelse:
                lines += [f"{ind}}} else {{"] + self._stmts(ctx, orelse, depth + 1)
            return lines + [f"{ind}}}"]
        if isinstance(s, ast.For):
            return self._for(ctx, s, depth)
        if isinstance(s, ast.Break):
            return [f"{ind}break;"]
        if isinstance(s, ast.Continue):
            return [f"{ind}continue;"]
        if isinstance(s, ast.Return):
            if s.value is None:
                return [f"{ind}return;"]
            text, kind = self._scalar(ctx, s.value)
            ctx.returns.append(kind)
            return [f"{ind}return {_strip(text)};"]
        raise self._err(ctx, s, f"unsupported statement ({type(s).__name__})")

    def _for(self, ctx: _Ctx, s: ast.For, depth: int) -> list[str]:
        ind = "    " * depth
        it = s.iter
        if (s.orelse or not isinstance(s.target, ast.Name) or not isinstance(it, ast.Call)
                or self._resolve(it.func, ctx.globals) is not range or it.keywords or not 1 <= len(it.args) <= 3):
            raise self._err(ctx, s, "a loop other than `for name in range(...)`")
        var = s.target.id
        body_stores = _stores(s)
        if var in body_stores:
            raise self._err(ctx, s, f"the loop variable {var!r} assigned in the loop")
        bounds = it.args if len(it.args) > 1 else [ast.Constant(0), it.args[0]]
        for b in bounds[1:2]:
            used = {n.id for n in ast.walk(b) if isinstance(n, ast.Name)}
            if used & body_stores:
                raise self._err(ctx, s, "a loop bound the loop body changes")
        step = 1
        if len(it.args) == 3:
            st = it.args[2]
            if isinstance(st, ast.Constant) and isinstance(st.value, int):
                step = st.value
            elif (isinstance(st, ast.UnaryOp) and isinstance(st.op, ast.USub) and isinstance(st.operand, ast.Constant)
                  and isinstance(st.operand.value, int)):
                step = -st.operand.value
            else:
                raise self._err(ctx, s, "a range step that is not an integer literal")
            if step == 0:
                raise self._err(ctx, s, "a zero range step")
        start, sk = self._scalar(ctx, bounds[0])
        stop, tk = self._scalar(ctx, bounds[1])
        if sk != INT or tk != INT:
            raise self._err(ctx, s, "a range over non-integers")
        self._set(ctx, var, INT, s)
        ctx.ints[var] = "?"
        v = _cname(var)
        cond = f"{v} < {_strip(stop)}" if step > 0 else f"{v} > {_strip(stop)}"
        inc = f"++{v}" if step == 1 else f"--{v}" if step == -1 else f"{v} += {step}"
        head = f"{ind}for ({v} = {_strip(start)}; {cond}; {inc}) {{"
        return [head] + self._stmts(ctx, s.body, depth + 1) + [f"{ind}}}"]

    def _alloc(self, ctx: _Ctx, call: ast.Call) -> Arr:
        if call.keywords or len(call.args) != 1:
            raise self._err(ctx, call, "np.zeros/np.empty with other than one shape argument")
        shape = call.args[0]
        elts = shape.elts if isinstance(shape, ast.Tuple) else [shape]
        dims = []
        for e in elts:
            text, kind = self._scalar(ctx, e)
            if kind != INT or not _constant_int(text, ctx):
                raise self._err(ctx, call, "an array whose size is not a constant of the module")
            dims.append(_strip(self._const_dims(ctx, text)))
        return Arr(tuple(dims))

    def _const_dims(self, ctx: _Ctx, text: str) -> str:
        """``text`` with its int locals of constant value replaced by that value."""
        import re

        def sub(m):
            return ctx.ints.get(m.group(0), m.group(0)) if m.group(0) in ctx.ints and ctx.ints[m.group(0)] != "?" \
                else m.group(0)

        return re.sub(r"\b[A-Za-z_][A-Za-z0-9_]*\b", sub, text)

    # ---- expressions ---------------------------------------------------------------------------------
    def _scalar(self, ctx: _Ctx, e: ast.expr) -> tuple[str, str]:
        text, kind = self._expr(ctx, e)
        if isinstance(kind, Arr):
            raise self._err(ctx, e, "an array where a number is expected")
        return text, kind

    def _expr(self, ctx: _Ctx, e: ast.expr) -> tuple[str, object]:
        if isinstance(e, ast.Constant):
            v = e.value
            if isinstance(v, bool):
                return ("1" if v else "0"), INT
            if isinstance(v, int):
                return str(v), INT
            if isinstance(v, float):
                return self.literal(v), REAL
            raise self._err(ctx, e, "a constant that is not a number")
        if isinstance(e, ast.Name):
            if e.id in ctx.env:
                return _cname(e.id), ctx.env[e.id]
            return self._global(ctx, e, self._resolve(e, ctx.globals), e.id)
        if isinstance(e, ast.Attribute):
            obj = self._resolve(e, ctx.globals)
            if obj is None:
                raise self._err(ctx, e, "an attribute")
            return self._global(ctx, e, obj, e.attr)
        if isinstance(e, ast.Subscript):
            return self._subscript(ctx, e)
        if isinstance(e, ast.BinOp):
            a, ak = self._scalar(ctx, e.left)
            b, bk = self._scalar(ctx, e.right)
            if isinstance(e.op, (ast.Mod, ast.FloorDiv)) and ak == INT and bk == INT:
                mod = f"((({a} % {b}) + {b}) % {b})"  # Python's: the sign of the divisor
                return (mod, INT) if isinstance(e.op, ast.Mod) else (f"(({a} - {mod}) / {b})", INT)
            op = _BINOPS.get(type(e.op))
            if op is None:
                raise self._err(ctx, e, f"the operator {type(e.op).__name__}"
                                + (" on reals" if isinstance(e.op, (ast.Mod, ast.FloorDiv)) else ""))
            if op == "/" and ak == INT and bk == INT:
                return f"((({self.real}){a}) / (({self.real}){b}))", REAL
            return f"({a} {op} {b})", (INT if ak == INT and bk == INT else REAL)
        if isinstance(e, ast.UnaryOp):
            a, ak = self._scalar(ctx, e.operand)
            if isinstance(e.op, ast.USub):
                return f"(-{a})", ak
            if isinstance(e.op, ast.UAdd):
                return a, ak
            if isinstance(e.op, ast.Not):
                return f"(!{a})", INT
            raise self._err(ctx, e, "this unary operator")
        if isinstance(e, ast.Compare):
            parts = []
            left, _ = self._scalar(ctx, e.left)
            for op, right in zip(e.ops, e.comparators):
                c = _CMPOPS.get(type(op))
                if c is None:
                    raise self._err(ctx, e, f"the comparison {type(op).__name__}")
                r, _ = self._scalar(ctx, right)
                parts.append(f"({left} {c} {r})")
                left = r
            return (parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"), INT
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self._scalar(ctx, v)[0] for v in e.values) + ")", INT
        if isinstance(e, ast.IfExp):
            t, _ = self._scalar(ctx, e.test)
            a, ak = self._scalar(ctx, e.body)
            b, bk = self._scalar(ctx, e.orelse)
            return f"({t} ? {a} : {b})", (INT if ak == INT and bk == INT else REAL)
        if isinstance(e, ast.Call):
            return self._call(ctx, e)
        raise self._err(ctx, e, f"unsupported expression ({type(e).__name__})")

    def _global(self, ctx: _Ctx, e: ast.expr, obj: object, name: str) -> tuple[str, object]:
        if isinstance(obj, bool):
            return ("1" if obj else "0"), INT
        if isinstance(obj, (int, np.integer)):
            module = ctx.globals.get("__name__", "?")
            return self.constant(module, name, int(obj)), INT
        if isinstance(obj, (float, np.floating)):
            return self.literal(float(obj)), REAL
        raise self._err(ctx, e, f"the global {name!r} (not a number)")

    def _subscript(self, ctx: _Ctx, e: ast.Subscript) -> tuple[str, object]:
        v = e.value
        if isinstance(v, ast.Attribute) and v.attr == "shape":
            arr, ak = self._expr(ctx, v.value)
            if not isinstance(ak, Arr) or not isinstance(e.slice, ast.Constant) or not isinstance(e.slice.value, int):
                raise self._err(ctx, e, "a shape that is not `array.shape[k]`")
            k = e.slice.value
            if not -ak.ndim <= k < ak.ndim:
                raise self._err(ctx, e, "a shape index out of range")
            return _paren(ak.dims[k]), INT
        base, bk = self._expr(ctx, v)
        if not isinstance(bk, Arr):
            raise self._err(ctx, e, "a subscript of a number")
        idx = e.slice.elts if isinstance(e.slice, ast.Tuple) else [e.slice]
        if len(idx) > bk.ndim:
            raise self._err(ctx, e, "too many indices")
        texts = []
        for i, ix in enumerate(idx):
            if isinstance(ix, ast.Slice):
                raise self._err(ctx, e, "a slice")
            t, k = self._scalar(ctx, ix)
            if k != INT:
                raise self._err(ctx, e, "an index that is not an integer")
            if i == 0 and bk.origin is not None and isinstance(ix, ast.Name) and ix.id not in ctx.env:
                obj = self._resolve(ix, ctx.globals)
                if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
                    self.rows.setdefault(bk.origin, {})[int(obj)] = t
            texts.append(_strip(t))
        text = base + "".join(f"[{t}]" for t in texts)
        if len(idx) == bk.ndim:
            return text, REAL
        return text, Arr(bk.dims[len(idx):], bk.const, bk.origin)

    def _call(self, ctx: _Ctx, e: ast.Call) -> tuple[str, object]:
        if e.keywords:
            raise self._err(ctx, e, "a call with keyword arguments")
        obj = self._resolve(e.func, ctx.globals)
        if obj is None:
            raise self._err(ctx, e, "a call of an unknown function")
        if id(obj) in MATH:
            cname, arity, kind = MATH[id(obj)]
            if len(e.args) != arity:
                raise self._err(ctx, e, f"{cname} with {len(e.args)} arguments")
            args = [self._scalar(ctx, a) for a in e.args]
            if obj is abs and args[0][1] == INT:
                a = args[0][0]
                return f"(({a} < 0) ? (-{a}) : {a})", INT
            self.uses_math = True
            if self.precision == "float" and cname not in _MACROS:
                cname += "f"
            return f"{cname}({', '.join(_strip(a) for a, _ in args)})", kind
        if obj in (min, max):
            if len(e.args) != 2:
                raise self._err(ctx, e, "min/max of other than two values")
            (a, ak), (b, bk) = (self._scalar(ctx, x) for x in e.args)
            op = "<" if obj is min else ">"  # Python keeps the first unless the second is strictly beyond it
            return f"(({b} {op} {a}) ? {b} : {a})", (INT if ak == INT and bk == INT else REAL)
        if obj is float or obj is int:
            if len(e.args) != 1:
                raise self._err(ctx, e, "float()/int() of other than one value")
            a, _ = self._scalar(ctx, e.args[0])
            return (f"(({self.real}){a})", REAL) if obj is float else (f"((int){a})", INT)
        sub = _subset_function(obj)
        if sub is None:
            raise self._err(ctx, e, "a call of something that is not a subset function")
        args, texts = [], []
        for a in e.args:
            t, k = self._expr(ctx, a)
            args.append(k)
            texts.append(_strip(t))
        spec = self._specialize(sub, tuple(args), emit=ctx.emit)
        return f"{spec.cname}({', '.join(texts)})", (spec.ret if spec.ret is not None else INT)


_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
_CMPOPS = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}


def _check_loop_variables(node: ast.FunctionDef, qual: str) -> None:
    """A loop variable read outside every loop that binds it would hold C's end value, not Python's last:
    refused."""
    bound_in: dict[str, list[ast.For]] = {}
    for f in ast.walk(node):
        if isinstance(f, ast.For) and isinstance(f.target, ast.Name):
            bound_in.setdefault(f.target.id, []).append(f)
    for name, loops in bound_in.items():
        inside = {id(n) for f in loops for b in f.body for n in ast.walk(b)}
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Load) and id(n) not in inside:
                raise EmitError(f"{qual}: the loop variable {name!r} read after its loop: {name}")


_STORES: dict[int, frozenset[str]] = {}


def _stores(loop: ast.For) -> frozenset[str]:
    """The names a loop's body assigns (the parsed trees are kept, so their ids are stable)."""
    key = id(loop)
    if key not in _STORES:
        _STORES[key] = frozenset(n.id for b in loop.body for n in ast.walk(b)
                                 if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store))
    return _STORES[key]


def _cname(name: str) -> str:
    return name + "_" if name in C_KEYWORDS else name


def _paren(text: str) -> str:
    return text if text.replace("_", "").isalnum() else f"({text})"


def _strip(text: str) -> str:
    """``text`` without one pair of enclosing parentheses that spans all of it."""
    if not (text.startswith("(") and text.endswith(")")):
        return text
    depth = 0
    for i, ch in enumerate(text):
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0 and i < len(text) - 1:
            return text
    return text[1:-1]


def _constant_int(text: str, ctx: _Ctx) -> bool:
    """Whether ``text`` is an integer constant expression: literals, names that are not the function's
    locals or arguments (enum constants, the module's size macros) and int locals of constant value,
    with + - *."""
    import re

    for tok in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text):
        if tok in ctx.env and ctx.ints.get(tok, "?") == "?":
            return False
    return re.fullmatch(r"[A-Za-z0-9_ ()+*-]*", text) is not None


def _is_alloc(e: ast.expr, glb: dict) -> bool:
    if not isinstance(e, ast.Call):
        return False
    obj = CEmitter._resolve(e.func, glb)
    return obj is np.zeros or obj is np.empty
