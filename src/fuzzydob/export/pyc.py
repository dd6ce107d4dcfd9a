"""The generated right-hand side of a structure, printed as C99.

The C is printed from the same source numba compiles: the structure's generated module
(``engine/codegen.py``, the components' kernels pasted in and its constants folded), so a built-in
component, an expression component and the engine's assembly need no C written by hand, and the C
cannot drift from the engine.  That source is a small subset of Python, which this printer reads
and refuses beyond: assignments (tuples too), ``+= -= *= /=``, ``if``/``elif``/``else``,
``for ... in range(...)``, arithmetic, comparisons, ``and``/``or``/``not``, conditional
expressions, subscripts and slices of arrays (a slice is a pointer into its array, its ``.size`` the
slice's length), ``int``, ``abs``, ``min``, ``max``, the functions of ``math``, and calls of other
compiled functions of the package, which are printed too.

Types are those numba infers: a name that is ever a floating-point value is a ``double``, one
that is only ever an integer a ``long``, a slice a ``double *``.  ``a ** k`` with a literal integer
``k`` is printed as the products numba computes (squaring), any other power as ``pow``; ``/`` is a
division of doubles, as in Python; ``min``/``max`` keep Python's order of comparison.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
import types
from dataclasses import dataclass, field

from ..authoring.expressions import power_as_products

#: ``math`` functions and their C99 names.
MATH = {name: name for name in ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp",
                                "log", "log10", "sqrt", "copysign", "floor", "ceil", "fabs", "pow", "hypot", "expm1",
                                "log1p", "fmod")}
MATH_CONSTANTS = {"pi": math.pi, "e": math.e, "tau": math.tau, "inf": math.inf, "nan": math.nan}


class Unsupported(ValueError):
    """A construct the C printer does not know: the structure cannot be exported."""


@dataclass
class Var:
    kind: str  # "double", "long", "ptr" (double *), "lptr" (long *, read only)
    length: str | None = None  # of a pointer, a C expression


def literal(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return f"{v}L"
    v = float(v)
    if math.isnan(v):
        return "NAN"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    text = repr(v)
    return text if any(c in text for c in ".e") else text + ".0"


@dataclass
class Function:
    """One Python function printed as a C function."""

    name: str
    c_name: str
    params: list[tuple[str, Var]]
    returns: str  # "int", "long", "double", "void"
    body: list[str] = field(default_factory=list)
    locals: dict[str, Var] = field(default_factory=dict)

    def signature(self) -> str:
        def arg(n, v):
            return f"double *{n}" if v.kind == "ptr" else f"const long *{n}" if v.kind == "lptr" else f"{v.kind} {n}"
        args = ", ".join(arg(n, v) for n, v in self.params) or "void"
        return f"static {self.returns} {self.c_name}({args})"

    def source(self) -> str:
        decls = []
        for n, v in self.locals.items():
            decls.append(f"    double *{n} = 0;" if v.kind == "ptr" else f"    {v.kind} {n} = 0;")
        # every local counts as used: the pasted kernels leave some that a branch of this structure never reads
        used = [f"    (void){n};" for n in self.locals] + [f"    (void){n};" for n, _ in self.params]
        lines = decls + used + self.body
        return self.signature() + "\n{\n" + "\n".join(lines) + "\n}\n"


class Printer:
    """Prints functions of a module (and the compiled functions they call) as C."""

    def __init__(self, module: types.ModuleType, prefix: str):
        self.module, self.prefix = module, prefix
        self.functions: dict[str, Function] = {}
        self.order: list[str] = []

    # --- entry points ------------------------------------------------------------------------
    def function(self, fn, name: str, params: list[tuple[str, Var]], drop: tuple[str, ...] = (),
                 known: dict | None = None) -> Function:
        """``fn`` (a numba dispatcher or Python function) printed with the parameter types
        ``params`` (in order; those in ``drop`` are left out, and must not be read)."""
        key = f"{getattr(fn, '__module__', '')}.{name}"
        if key in self.functions:
            return self.functions[key]
        py = getattr(fn, "py_func", fn)
        tree = ast.parse(textwrap.dedent(inspect.getsource(py)))
        node = tree.body[0]
        if not isinstance(node, ast.FunctionDef):
            raise Unsupported(f"{name}: not a function")
        names = [a.arg for a in node.args.args]
        types_ = dict(params)
        kept = [(n, types_[n]) for n in names if n not in drop]
        c = Function(name, f"{self.prefix}_{name}", kept, "void")
        self.functions[key] = c
        _Body(self, c, py.__globals__, drop, known or {}).run(node)
        self.order.append(key)
        return c

    def source(self) -> str:
        """Every printed function, callees first."""
        protos = "".join(self.functions[k].signature() + ";\n" for k in self.order)
        return protos + "\n" + "\n".join(self.functions[k].source() for k in self.order)


class _Body:
    def __init__(self, printer: Printer, fn: Function, globals_: dict, drop, known: dict):
        self.p, self.fn, self.g, self.drop, self.known = printer, fn, globals_, set(drop), known
        self.vars: dict[str, Var] = dict(fn.params)
        self.returns: set[str] = set()

    # --- the pre-pass: every local's type ----------------------------------------------------
    def run(self, node: ast.FunctionDef) -> None:
        body = [s for s in node.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        self._types(body)
        for name, var in self.vars.items():
            if name not in dict(self.fn.params):
                self.fn.locals[name] = var
        self.fn.body = self._block(body, 1)
        kinds = self.returns
        self.fn.returns = "void" if not kinds else ("double" if "double" in kinds else "long" if kinds == {"long"} else "int")

    def _types(self, body) -> None:
        """Assign every local a type: a fixed point over the assignments (a name that is ever a
        double is a double)."""
        for _ in range(10):
            before = {k: (v.kind, v.length) for k, v in self.vars.items()}
            for stmt in body:
                for n in ast.walk(stmt):
                    if isinstance(n, ast.Assign):
                        self._assign_types(n.targets, n.value)
                    elif isinstance(n, ast.AugAssign) and isinstance(n.target, ast.Name):
                        kind = self._kind(n.value)
                        var = self.vars.get(n.target.id)
                        if var is not None and var.kind == "long" and (kind == "double" or isinstance(n.op, ast.Div)):
                            var.kind = "double"
                    elif isinstance(n, ast.For):
                        if isinstance(n.target, ast.Name) and n.target.id not in self.vars:
                            self.vars[n.target.id] = Var("long")
            if before == {k: (v.kind, v.length) for k, v in self.vars.items()}:
                return
        raise Unsupported(f"{self.fn.name}: the types of its locals do not settle")

    def _assign_types(self, targets, value) -> None:
        for target in targets:
            if isinstance(target, ast.Tuple):
                values = value.elts if isinstance(value, ast.Tuple) else None
                if values is None or len(values) != len(target.elts):
                    raise Unsupported(f"{self.fn.name}: an assignment of a tuple other than (a, b, ...)")
                for t, v in zip(target.elts, values):
                    self._assign_types([t], v)
            elif isinstance(target, ast.Name):
                name = target.id
                if isinstance(value, ast.Subscript) and isinstance(value.slice, ast.Slice):
                    base, length = self._slice(value)
                    old = self.vars.get(name)
                    if old is not None and old.kind != "ptr":
                        raise Unsupported(f"{self.fn.name}: {name} is both an array and a number")
                    self.vars[name] = Var("ptr", length)
                    continue
                kind = self._kind(value)
                if kind == "ptr":
                    self.vars[name] = Var("ptr", self._length(value))
                    continue
                old = self.vars.get(name)
                if old is None:
                    self.vars[name] = Var("double" if kind == "double" else "long")
                elif old.kind == "long" and kind == "double":
                    old.kind = "double"

    # --- types of expressions ----------------------------------------------------------------
    def _kind(self, e) -> str:
        """``"double"``, ``"long"`` (integers and truth values) or ``"ptr"``."""
        if isinstance(e, ast.Constant):
            if isinstance(e.value, bool) or isinstance(e.value, int):
                return "long"
            if isinstance(e.value, float):
                return "double"
            raise Unsupported(f"{self.fn.name}: the constant {e.value!r}")
        if isinstance(e, ast.Name):
            if e.id in self.vars:
                return self.vars[e.id].kind
            v = self._global(e.id)
            return "long" if isinstance(v, (bool, int)) else "double"
        if isinstance(e, ast.Attribute):
            if e.attr == "size":
                return "long"
            return "double"
        if isinstance(e, ast.BinOp):
            if isinstance(e.op, ast.Div):
                return "double"
            a, b = self._kind(e.left), self._kind(e.right)
            if isinstance(e.op, ast.Pow):
                k = self._exponent(e.right)
                return a if a == "long" and k is not None and k >= 0 else "double"
            return "double" if "double" in (a, b) else "long"
        if isinstance(e, ast.UnaryOp):
            return "long" if isinstance(e.op, ast.Not) else self._kind(e.operand)
        if isinstance(e, (ast.Compare, ast.BoolOp)):
            return "long"
        if isinstance(e, ast.IfExp):
            a, b = self._kind(e.body), self._kind(e.orelse)
            if "ptr" in (a, b) and a != b:
                raise Unsupported(f"{self.fn.name}: {ast.unparse(e)} is an array or a number")
            return "double" if "double" in (a, b) else a
        if isinstance(e, ast.Subscript):
            if isinstance(e.slice, ast.Slice):
                return "ptr"
            if isinstance(e.value, ast.Tuple):
                return self._kind(e.value.elts[self._int(e.slice)])
            return "long" if self._is_int_array(e.value) else "double"
        if isinstance(e, ast.Call):
            f = e.func
            if isinstance(f, ast.Name) and f.id == "int":
                return "long"
            if isinstance(f, ast.Name) and f.id in ("abs", "min", "max"):
                kinds = {self._kind(a) for a in e.args}
                return "double" if "double" in kinds else "long"
            if self._math_name(f) is not None:
                return "double"
            callee = self._callee(e)
            return callee.returns if callee.returns in ("double", "long") else "long"
        raise Unsupported(f"{self.fn.name}: the expression {ast.unparse(e)}")

    def _is_int_array(self, e) -> bool:
        return isinstance(e, ast.Name) and e.id == "off"

    def _global(self, name: str):
        if name in self.known:
            return self.known[name]
        if name not in self.g:
            raise Unsupported(f"{self.fn.name}: the name {name}")
        v = self.g[name]
        if isinstance(v, (bool, int, float)):
            return v
        raise Unsupported(f"{self.fn.name}: the global {name} = {v!r}")

    def _int(self, e) -> int:
        """The value of an integer expression known when printing."""
        try:
            value = eval(compile(ast.Expression(e), "<c>", "eval"), {**self.g, **self.known})  # constants only
        except Exception:
            raise Unsupported(f"{self.fn.name}: {ast.unparse(e)} is not a constant") from None
        if not isinstance(value, int):
            raise Unsupported(f"{self.fn.name}: {ast.unparse(e)} is not an integer")
        return value

    def _math_name(self, f) -> str | None:
        """The C name of a call of a ``math`` function (``math.sin``, ``_math.sin``, ``_math_sin``)."""
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name):
            mod = self.g.get(f.value.id)
            if mod is math and f.attr in MATH:
                return MATH[f.attr]
        if isinstance(f, ast.Name) and f.id not in self.vars:
            obj = self.g.get(f.id)
            for name, c in MATH.items():
                if obj is getattr(math, name, None):
                    return c
        return None

    def _callee(self, call: ast.Call) -> Function:
        f = call.func
        obj = self.g.get(f.id) if isinstance(f, ast.Name) else None
        if obj is None or not (hasattr(obj, "py_func") or inspect.isfunction(obj)):
            raise Unsupported(f"{self.fn.name}: the call {ast.unparse(call)}")
        src = getattr(obj, "py_func", obj)
        names = [a.arg for a in ast.parse(textwrap.dedent(inspect.getsource(src))).body[0].args.args]
        if len(names) != len(call.args) or call.keywords:
            raise Unsupported(f"{self.fn.name}: the call {ast.unparse(call)}")
        params = []
        for n, a in zip(names, call.args):
            kind = self._kind(a)
            params.append((n, Var(kind, self._length(a) if kind == "ptr" else None)))
        tag = "_".join(k for _, v in params for k in [v.kind[0]])
        return self.p.function(obj, f"{getattr(src, '__name__', f.id)}_{tag}", params)

    # --- slices and lengths ------------------------------------------------------------------
    def _slice(self, e: ast.Subscript) -> tuple[str, str]:
        """``(C pointer, C length)`` of ``a[lo:hi]``."""
        base = self._ptr(e.value)
        sl = e.slice
        if sl.step is not None:
            raise Unsupported(f"{self.fn.name}: a slice with a step")
        lo = "0L" if sl.lower is None else self._expr(sl.lower)
        hi = self._length(e.value) if sl.upper is None else self._expr(sl.upper)
        return f"({base} + {lo})", f"({hi} - {lo})"

    def _ptr(self, e) -> str:
        if isinstance(e, ast.Name) and e.id in self.vars and self.vars[e.id].kind == "ptr":
            return e.id
        if isinstance(e, ast.Subscript) and isinstance(e.slice, ast.Slice):
            return self._slice(e)[0]
        if isinstance(e, ast.IfExp):
            return f"({self._expr(e.test)} ? {self._ptr(e.body)} : {self._ptr(e.orelse)})"
        raise Unsupported(f"{self.fn.name}: {ast.unparse(e)} is not an array")

    def _length(self, e) -> str:
        if isinstance(e, ast.Name) and e.id in self.vars and self.vars[e.id].kind == "ptr":
            length = self.vars[e.id].length
            if length is None:
                raise Unsupported(f"{self.fn.name}: the size of {e.id} is not known")
            return length
        if isinstance(e, ast.Subscript) and isinstance(e.slice, ast.Slice):
            return self._slice(e)[1]
        if isinstance(e, ast.IfExp):
            a, b = self._length(e.body), self._length(e.orelse)
            return a if a == b else f"({self._expr(e.test)} ? {a} : {b})"
        raise Unsupported(f"{self.fn.name}: the size of {ast.unparse(e)}")

    # --- statements --------------------------------------------------------------------------
    def _block(self, body, depth) -> list[str]:
        out = []
        for stmt in body:
            out += self._stmt(stmt, depth)
        return out

    def _stmt(self, s, depth) -> list[str]:
        pad = "    " * depth
        if isinstance(s, ast.Assign):
            lines = []
            for target in s.targets:
                if isinstance(target, ast.Tuple):
                    temps = []
                    for i, (t, v) in enumerate(zip(target.elts, s.value.elts)):
                        kind = self._kind(v)
                        ctype = "double *" if kind == "ptr" else f"{kind} "
                        temps.append(f"{ctype}_t{i} = {self._value(v)};")
                    lines.append(pad + "{ " + " ".join(temps) + " " + " ".join(
                        f"{self._target(t)} = _t{i};" for i, t in enumerate(target.elts)) + " }")
                else:
                    lines.append(f"{pad}{self._target(target)} = {self._value(s.value)};")
            return lines
        if isinstance(s, ast.AugAssign):
            ops = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*=", ast.Div: "/="}
            op = ops.get(type(s.op))
            if op is None:
                raise Unsupported(f"{self.fn.name}: {ast.unparse(s)}")
            value = self._expr(s.value)
            if isinstance(s.op, ast.Div):
                value = f"(double)({value})"
            return [f"{pad}{self._target(s.target)} {op} {value};"]
        if isinstance(s, ast.If):
            lines = [f"{pad}if ({self._expr(s.test)}) {{", *self._block(s.body, depth + 1)]
            orelse = s.orelse
            while len(orelse) == 1 and isinstance(orelse[0], ast.If):
                lines += [f"{pad}}} else if ({self._expr(orelse[0].test)}) {{", *self._block(orelse[0].body, depth + 1)]
                orelse = orelse[0].orelse
            if orelse:
                lines += [f"{pad}}} else {{", *self._block(orelse, depth + 1)]
            return lines + [f"{pad}}}"]
        if isinstance(s, ast.For):
            it = s.iter
            if not (isinstance(it, ast.Call) and isinstance(it.func, ast.Name) and it.func.id == "range" and not s.orelse):
                raise Unsupported(f"{self.fn.name}: a loop other than for ... in range(...)")
            args = [self._expr(a) for a in it.args]
            start, stop, step = ("0L", args[0], "1L") if len(args) == 1 else (args[0], args[1], args[2] if len(args) == 3 else "1L")
            i = s.target.id
            if len(args) == 3 and self._int(it.args[2]) < 0:
                head = f"for ({i} = {start}; {i} > {stop}; {i} += {step})"
            else:
                head = f"for ({i} = {start}; {i} < {stop}; {i} += {step})"
            return [f"{pad}{head} {{", *self._block(s.body, depth + 1), f"{pad}}}"]
        if isinstance(s, ast.Return):
            if s.value is None:
                return [f"{pad}return;"]
            kind = self._kind(s.value)
            self.returns.add(kind)
            return [f"{pad}return {self._expr(s.value)};"]
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant):
                return []
            return [f"{pad}{self._expr(s.value)};"]
        if isinstance(s, ast.Pass):
            return [f"{pad};"]
        raise Unsupported(f"{self.fn.name}: the statement {ast.unparse(s).splitlines()[0]}")

    def _target(self, t) -> str:
        if isinstance(t, ast.Name):
            if t.id in self.drop:
                raise Unsupported(f"{self.fn.name}: writes {t.id}")
            return t.id
        if isinstance(t, ast.Subscript) and not isinstance(t.slice, ast.Slice):
            return self._expr(t)
        raise Unsupported(f"{self.fn.name}: the target {ast.unparse(t)}")

    def _value(self, v) -> str:
        """An assigned value: a slice is its pointer."""
        if isinstance(v, ast.Subscript) and isinstance(v.slice, ast.Slice):
            return self._slice(v)[0]
        return self._expr(v)

    # --- expressions -------------------------------------------------------------------------
    def _expr(self, e) -> str:
        if isinstance(e, ast.Constant):
            return literal(e.value)
        if isinstance(e, ast.Name):
            if e.id in self.drop:
                raise Unsupported(f"{self.fn.name}: reads {e.id}")
            if e.id in self.vars:
                return e.id
            return literal(self._global(e.id))
        if isinstance(e, ast.Attribute):
            if e.attr == "size":
                return self._length(e.value)
            if isinstance(e.value, ast.Name):
                mod = self.g.get(e.value.id)
                if getattr(mod, "__name__", None) in ("math", "numpy") and e.attr in MATH_CONSTANTS:
                    return literal(MATH_CONSTANTS[e.attr])
            raise Unsupported(f"{self.fn.name}: {ast.unparse(e)}")
        if isinstance(e, ast.BinOp):
            if isinstance(e.op, ast.Pow):
                return self._pow(e)
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
            op = ops.get(type(e.op))
            if op is None:
                raise Unsupported(f"{self.fn.name}: the operator in {ast.unparse(e)}")
            left, right = self._expr(e.left), self._expr(e.right)
            if isinstance(e.op, ast.Div):
                left = f"(double)({left})"
            return f"({left} {op} {right})"
        if isinstance(e, ast.UnaryOp):
            if isinstance(e.op, ast.USub):
                return f"(-{self._expr(e.operand)})"
            if isinstance(e.op, ast.UAdd):
                return self._expr(e.operand)
            if isinstance(e.op, ast.Not):
                return f"(!{self._expr(e.operand)})"
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self._expr(v) for v in e.values) + ")"
        if isinstance(e, ast.Compare):
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
            parts, left = [], e.left
            for op, right in zip(e.ops, e.comparators):
                if type(op) not in ops:
                    raise Unsupported(f"{self.fn.name}: the comparison {ast.unparse(e)}")
                parts.append(f"({self._expr(left)} {ops[type(op)]} {self._expr(right)})")
                left = right
            return "(" + " && ".join(parts) + ")"
        if isinstance(e, ast.IfExp):
            return f"({self._expr(e.test)} ? {self._expr(e.body)} : {self._expr(e.orelse)})"
        if isinstance(e, ast.Subscript):
            if isinstance(e.slice, ast.Slice):
                return self._slice(e)[0]
            if isinstance(e.value, ast.Tuple):
                return self._expr(e.value.elts[self._int(e.slice)])
            index = e.slice
            if isinstance(index, ast.UnaryOp) and isinstance(index.op, ast.USub):
                idx = f"({self._length(e.value)} - {self._expr(index.operand)})"
            else:
                idx = self._expr(index)
            base = e.value.id if isinstance(e.value, ast.Name) else f"({self._ptr(e.value)})"
            return f"{base}[{idx}]"
        if isinstance(e, ast.Call):
            return self._call(e)
        raise Unsupported(f"{self.fn.name}: the expression {ast.unparse(e)}")

    def _exponent(self, e) -> int | None:
        """The value of an integer exponent known when printing (a literal, a module constant),
        else ``None``."""
        if any(isinstance(n, ast.Name) and n.id in self.vars for n in ast.walk(e)):
            return None
        try:
            return self._int(e)
        except Unsupported:
            return None

    def _pow(self, e: ast.BinOp) -> str:
        base = self._expr(e.left)
        k = self._exponent(e.right)
        if k is not None and abs(k) <= 0x10000:
            if k == 0:
                return "1.0"
            # numba's integer power; a negative exponent the reciprocal of the positive one
            acc = power_as_products(f"({base})", abs(k))
            return acc if k > 0 else f"(1.0 / (double)({acc}))"
        return f"pow((double)({base}), (double)({self._expr(e.right)}))"

    def _call(self, e: ast.Call) -> str:
        f = e.func
        if e.keywords:
            raise Unsupported(f"{self.fn.name}: keyword arguments in {ast.unparse(e)}")
        if isinstance(f, ast.Name) and f.id == "int" and f.id not in self.vars:
            return f"((long)({self._expr(e.args[0])}))"
        if isinstance(f, ast.Name) and f.id == "abs":
            return (f"fabs({self._expr(e.args[0])})" if self._kind(e.args[0]) == "double"
                    else f"labs({self._expr(e.args[0])})")
        if isinstance(f, ast.Name) and f.id in ("min", "max") and len(e.args) == 2:
            a, b = (self._expr(x) for x in e.args)
            op = "<" if f.id == "min" else ">"
            return f"(({b}) {op} ({a}) ? ({b}) : ({a}))"  # Python's: the first unless the second is strictly beyond
        c = self._math_name(f)
        if c is not None:
            return f"{c}(" + ", ".join(f"(double)({self._expr(a)})" for a in e.args) + ")"
        callee = self._callee(e)
        args = []
        for a in e.args:
            args.append(self._value(a))
        return f"{callee.c_name}(" + ", ".join(args) + ")"
