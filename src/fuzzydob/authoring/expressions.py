"""Components written as expressions: a plant, a disturbance and a reference of one's own.

Expressions are strings in the states ``x1..xn``, the time ``t``, the disturbance's own states
and named ``parameters``, with ``+ - * / **``, numbers, ``pi`` and the functions of
:data:`FUNCTIONS`; conditions add ``< <= > >=``, ``and``, ``or``, ``not``.  They are parsed with
Python's ``ast`` module against that whitelist and turned into SymPy expressions node by node:
nothing is ever evaluated as code.  An expression has at most :data:`MAX_LENGTH` characters and
:data:`MAX_DEPTH` levels of nesting, every number in it stays within the float range, and it must
not reduce to something undefined, complex or infinite (``1/(x1 - x1)``).  SymPy then gives
the derivatives (``k_dot`` of the state-gain observer by the chain rule, the reference's
derivatives), and each component is printed into a small module of numba kernels in the kernel
cache.  Parameter *values* are run-time data: a sweep over them compiles nothing; the
expressions and the parameter *names* are the structure.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import functools
import hashlib
import keyword
import math
import re
import sys
import types
from dataclasses import dataclass, field
from typing import Any, ClassVar

import mpmath
import numpy as np
import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from ..system.base import AbstractDisturbance, AbstractPlant, AbstractReference

FUNCTIONS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos, "atan": sp.atan,
    "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh, "exp": sp.exp, "log": sp.log,
    "sqrt": sp.sqrt, "abs": sp.Abs, "Abs": sp.Abs, "sign": sp.sign, "min": sp.Min, "max": sp.Max,
}
CONSTANTS = {"pi": sp.pi}
_COMPARE = {ast.Lt: sp.Lt, ast.LtE: sp.Le, ast.Gt: sp.Gt, ast.GtE: sp.Ge}
#: Runs of ``+ -`` (or of ``* /``) are built flat, as SymPy stores them, without recursing along them.
_CHAINS = {ast.Add: sp.Add, ast.Sub: sp.Add, ast.Mult: sp.Mul, ast.Div: sp.Mul}
_OPERAND = {ast.Add: lambda v: v, ast.Sub: lambda v: -v, ast.Mult: lambda v: v, ast.Div: lambda v: sp.Pow(v, -1)}
_CONDITIONS = (sp.core.relational.Relational, sp.logic.boolalg.BooleanFunction, sp.logic.boolalg.BooleanAtom)
OTHERWISE = ("otherwise", "true", "")
#: Where an expression is not smooth, or a condition changes (see :class:`_Guards`).
_KINKS = (sp.Abs, sp.sign, sp.Heaviside, sp.Max, sp.Min, sp.StrictLessThan, sp.LessThan, sp.StrictGreaterThan,
          sp.GreaterThan)

#: The longest expression (in characters) and the deepest nesting (a run of ``+ -`` or of ``* /``
#: is one level) that are parsed: beyond them Python's parser and SymPy's recursive algorithms
#: (derivatives, printing) would exhaust the stack.
MAX_LENGTH = 2000
MAX_DEPTH = 50
#: Every number stays within the float range, ``10^(+-308.25)``.
_LOG10_MAX = math.log10(sys.float_info.max)
#: Exact powers of numbers whose result would need more bits than this are taken in floating point.
_EXACT_BITS = 2**16


def _symbol(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


def _chain(node) -> type | None:
    """``sp.Add`` or ``sp.Mul`` for a node ``a + b``, ``a - b``, ``a * b`` or ``a / b``, else None."""
    return _CHAINS.get(type(node.op)) if isinstance(node, ast.BinOp) else None


def _depth(tree: ast.Expression) -> int:
    """How deep ``tree`` nests, counted without recursion (a run of ``+ -`` or ``* /`` is one level)."""
    deepest, todo = 0, [(tree.body, 1)]
    while todo:
        node, depth = todo.pop()
        deepest = max(deepest, depth)
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.expr):
                flat = child is getattr(node, "left", None) and _chain(node) is not None and _chain(child) is _chain(node)
                todo.append((child, depth if flat else depth + 1))
    return deepest


def _log10_abs(value: sp.Expr) -> float | None:
    """``log10 |value|`` of a numeric constant (mpmath evaluates it beyond the float range too);
    None when it is zero or not finite."""
    magnitude = abs(value.evalf(17))
    if not (magnitude.is_Float and magnitude.is_finite) or magnitude == 0:
        return None
    return float(mpmath.log10(mpmath.mpf(magnitude)))


def _decimal_exponent(mag: float) -> str:
    """``400`` or ``3.7e8``: the decimal exponent of a number, for messages."""
    if not math.isfinite(mag) or abs(mag) < 1e5:
        return f"{mag:.0f}"
    mantissa, exponent = f"{mag:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def _finite_real(value: sp.Expr) -> bool:
    """Whether a numeric constant is a finite real number (``asin(2)`` is not)."""
    v = value.evalf(17)
    return bool(v.is_real and v.is_finite)


#: The functions whose calls are kinks (see :class:`_Guards`), as written in an expression.
_KINK_FUNCTIONS = ("abs", "Abs", "sign", "min", "max")


@dataclass
class Written:
    """What :func:`parse` saw as written, left to right: the names read, and the comparisons and
    kinks (``abs``, ``sign``, ``min``, ``max``) in the order they appear (an enclosing one before
    those inside it), with the arguments of each ``min`` and ``max`` in their written order.
    SymPy keeps neither order (the terms of ``and`` and of ``max`` are sets); the guards follow it."""

    names: set[str] = field(default_factory=set)
    kinks: list = field(default_factory=list)
    arguments: dict = field(default_factory=dict)


def parse(text: Any, names: dict[str, sp.Symbol], path: str, condition: bool = False,
          written: Written | None = None) -> sp.Basic:
    """SymPy expression of ``text``; ``names`` are the symbols it may use, ``path`` names the field;
    ``written`` (when given) collects what was written, in order (:class:`Written`).

    Raises ``ValueError`` naming ``path`` for anything outside the whitelist, an expression longer
    than :data:`MAX_LENGTH` characters or nested deeper than :data:`MAX_DEPTH`, a number beyond
    the float range (``1e999``, ``9**9**9``: powers of numbers are estimated before SymPy computes
    them exactly) and an expression that is undefined, complex or not finite (``1/(x1 - x1)``).
    """
    if not isinstance(text, (str, int, float)) or isinstance(text, bool):
        raise ValueError(f"{path}: must be an expression (a string), got {text!r}")
    if isinstance(text, float) and not math.isfinite(text):
        raise ValueError(f"{path}: must be a finite number, got {text!r}")
    src = str(text).strip()
    if len(src) > MAX_LENGTH:
        raise ValueError(f"{path}: the expression is {len(src)} characters long; the limit is {MAX_LENGTH}")
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{path}: cannot parse {text!r} ({exc.msg})") from None
    except (RecursionError, MemoryError):
        raise ValueError(f"{path}: the expression is nested too deep for Python's parser; the limit is {MAX_DEPTH}") from None
    depth = _depth(tree)
    if depth > MAX_DEPTH:
        raise ValueError(f"{path}: the expression is nested {depth} deep; the limit is {MAX_DEPTH}")

    def bad(node, what):
        raise ValueError(f"{path}: {what} (in {text!r})")

    def segment(node) -> str:
        return " ".join((ast.get_source_segment(src, node) or ast.unparse(node)).split())

    def in_range(node, mag: float, what: str = "constant") -> None:
        if mag > _LOG10_MAX:  # (below the range a number is merely zero in floating point)
            written = segment(node)
            written = written if len(written) <= 60 else f"{written[:25]}...{written[-25:]}"
            raise ValueError(
                f"{path}: the {what} {written} is too large (about 10^({_decimal_exponent(mag)})); "
                "numbers must stay within the float range"
            )

    def constant(node, value, what: str = "constant"):
        """``value``, refused when it is a number beyond the float range."""
        if isinstance(value, sp.Expr) and value.is_number:
            mag = _log10_abs(value)
            if mag is not None:
                in_range(node, mag, what)
        return value

    def power(node, base, exp):
        """``base**exp``: with numeric operands, the size of the result is estimated first (SymPy
        computes such powers exactly: ``9**9**9`` would never end)."""
        if base.is_number and exp.is_number:
            mag, e = _log10_abs(base), exp.evalf(17)
            if mag is not None and e.is_real and e.is_finite:
                in_range(node, float(e) * mag)
                bits = max((max(abs(r.p), r.q).bit_length() for r in base.atoms(sp.Rational)), default=0)
                if bits * abs(float(e)) > _EXACT_BITS:  # e.g. (1000001/1000000)**10**8
                    base = base.evalf(17)
        return sp.Pow(base, exp)

    def defined(what: str, expr) -> None:
        """Refuse ``expr`` (written ``what``) when it is or holds something undefined, complex or
        not finite."""
        if expr.has(sp.zoo, sp.oo, -sp.oo, sp.nan, sp.I):
            raise ValueError(f"{path}: the expression is undefined or not finite ({what} reduces to {expr})")
        for sub in sp.preorder_traversal(expr):
            if isinstance(sub, sp.Expr) and sub.is_number and not _finite_real(sub):
                raise ValueError(f"{path}: the expression is undefined or not finite ({sub} reduces to {sub.evalf(6)})")

    def reserve() -> int | None:
        """A place in ``written.kinks`` for a node, taken before its arguments are walked."""
        if written is None:
            return None
        written.kinks.append(None)
        return len(written.kinks) - 1

    def record(slot: int | None, value, args=None):
        """``value`` into its reserved place (when it is still a kink once SymPy has built it)."""
        if slot is not None and isinstance(value, _KINKS):
            written.kinks[slot] = value
            if args is not None and isinstance(value, (sp.Max, sp.Min)):
                written.arguments.setdefault(value, tuple(args))
        return value

    def walk(node, cond: bool):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            if isinstance(node.value, float) and not math.isfinite(node.value):  # a literal beyond the float range
                in_range(node, float(mpmath.log10(mpmath.mpf(segment(node).replace("_", "")))), "number")
            value = sp.Integer(node.value) if isinstance(node.value, int) else sp.Float(repr(node.value), 17)
            return constant(node, value, "number")
        if isinstance(node, ast.Name):
            if node.id in names:
                if written is not None:
                    written.names.add(node.id)
                return names[node.id]
            if node.id in CONSTANTS:
                return CONSTANTS[node.id]
            allowed = sorted([*names, *CONSTANTS])
            close = difflib.get_close_matches(node.id, allowed, n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            bad(node, f"unknown symbol {node.id!r}{hint}; allowed: {', '.join(allowed)}")
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.BitXor):
                bad(node, "'^' is not a power: write '**'")
            if isinstance(node.op, ast.Pow):
                return constant(node, power(node, walk(node.left, False), walk(node.right, False)))
            kind = _chain(node)
            if kind is None:
                bad(node, f"operator {type(node.op).__name__} is not allowed")
            whole, operands = node, []
            while _chain(node) is kind:  # down the left side of a + b - c ..., without recursion
                operands.append((node.op, node.right))
                node = node.left
            args = [walk(node, False)] + [_OPERAND[type(op)](walk(right, False)) for op, right in reversed(operands)]
            return constant(whole, kind(*args))
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return -walk(node.operand, False)
            if isinstance(node.op, ast.UAdd):
                return walk(node.operand, False)
            if isinstance(node.op, ast.Not) and cond:
                slot = reserve()  # SymPy turns `not a < b` into `a >= b`: a comparison here
                return record(slot, sp.Not(condition_of(node.operand)))
            bad(node, f"operator {type(node.op).__name__} is not allowed here")
        if isinstance(node, ast.Call):
            fn = node.func.id if isinstance(node.func, ast.Name) else None
            if fn not in FUNCTIONS or node.keywords:
                bad(node, f"unknown function {fn or ast.unparse(node.func)!r}; allowed: {', '.join(sorted(FUNCTIONS))}")
            slot = reserve() if fn in _KINK_FUNCTIONS else None
            args = [walk(a, False) for a in node.args]
            try:
                value = FUNCTIONS[fn](*args)
            except (TypeError, ValueError) as exc:  # e.g. sin(): "sin takes exactly 1 argument (0 given)"
                bad(node, str(exc))
            if slot is not None:
                record(slot, value, args)
            return constant(node, value)
        if cond and isinstance(node, ast.Compare):
            slots = [reserve() for _ in node.ops]  # the comparisons before the kinks inside them
            parts, left = [], walk(node.left, False)
            defined(segment(node.left), left)
            for op, comp in zip(node.ops, node.comparators):
                if type(op) not in _COMPARE:
                    bad(node, f"comparison {type(op).__name__} is not allowed (use < <= > >=)")
                right = walk(comp, False)
                defined(segment(comp), right)
                parts.append(record(slots[len(parts)], _COMPARE[type(op)](left, right)))
                left = right
            return sp.And(*parts)
        if cond and isinstance(node, ast.BoolOp):
            op = sp.And if isinstance(node.op, ast.And) else sp.Or
            return op(*(condition_of(v) for v in node.values))
        bad(node, f"{type(node).__name__} is not allowed")

    def condition_of(node):
        value = walk(node, True)
        if not isinstance(value, _CONDITIONS):
            bad(node, f"{segment(node)!r} is not a condition such as 'eta < 0.5'")
        return value

    expr = walk(tree.body, condition)
    if written is not None:
        written.kinks[:] = [k for k in written.kinks if k is not None]
    if condition and not isinstance(expr, _CONDITIONS):
        raise ValueError(f"{path}: must be a condition such as 'eta < 0.5', got {text!r}")
    if not condition and not isinstance(expr, sp.Expr):
        raise ValueError(f"{path}: must be an expression, not a condition, got {text!r}")
    defined(src, expr)
    return expr


def _check_parameters(path: str, parameters, reserved: set[str]) -> dict[str, float]:
    if not isinstance(parameters, dict):
        raise ValueError(f"{path}.parameters: must be a table of name = number, got {parameters!r}")
    out = {}
    for name, value in parameters.items():
        if not (isinstance(name, str) and name.isidentifier() and not keyword.iskeyword(name)):
            raise ValueError(f"{path}.parameters: {name!r} is not a valid name")
        if name in reserved or name in FUNCTIONS or name in CONSTANTS:
            raise ValueError(f"{path}.parameters: {name!r} is already a state, the time or a function")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{path}.parameters.{name}: must be a finite number, got {value!r}")
        out[name] = float(value)
    return out


def _check_used(path: str, parameters: dict[str, float], written) -> None:
    """Refuse a parameter that no expression of the component names: its value would change
    nothing (a misspelt name, or one the expressions stopped using)."""
    used = set().union(*(w.names for w in written))
    for name in parameters:
        if name not in used:
            named = [p for p in parameters if p in used]
            lower = {p.lower(): p for p in named}  # (a case apart is close: `a` for `A`)
            close = [lower[c] for c in difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.5)]
            hint = (f"did you mean {close[0]!r}?" if close else
                    f"its expressions use {', '.join(named)}" if named else "its expressions use no parameters")
            raise ValueError(f"{path}.parameters.{name}: unused, no expression of the {path} names it ({hint})")


_EXPAND_LIMIT = 10_000


def _expanded_size(expr) -> int:
    """An upper bound on the number of terms ``sp.expand`` makes of ``expr`` or of any argument
    in it, capped just above :data:`_EXPAND_LIMIT`."""
    if expr.is_Add:
        size = sum(_expanded_size(a) for a in expr.args)
    elif expr.is_Mul:
        size = math.prod(_expanded_size(a) for a in expr.args)
    elif expr.is_Pow and expr.exp.is_Rational and abs(expr.exp) > 1:  # (a + b)**k: multinomial
        base = _expanded_size(expr.base)
        size = base if base == 1 else base ** min(int(abs(expr.exp)), 64)
    else:
        size = max((_expanded_size(a) for a in expr.args), default=1)
    return min(size, _EXPAND_LIMIT + 1)


def _identically_zero(expr) -> bool:
    """Whether ``expr`` expands to zero; an expansion that would be large (``(x1 + x2)**300``) is
    not tried."""
    return expr == 0 or (_expanded_size(expr) <= _EXPAND_LIMIT and sp.expand(expr) == 0)


#: Prefix of every user name in generated code, so that no parameter or state (``math``, ``x``,
#: ``out``, ``njit``...) can shadow a name the generated code itself uses.
PREFIX = "v_"


#: A symbol to an integer power up to this is printed as products (:meth:`_Printer._print_Pow`):
#: beyond it the products (seven for the 8th power) cost more compile time than the one `**`.
_MAX_PRODUCT_POWER = 4

#: The name of the symbol that stands for the held sign of guard k in a held expression.
_MODE = "@mode"



def power_as_products(a: str, k: int) -> str:
    """``a ** k`` (``k >= 1``) as the products numba computes an integer power by: repeated
    squaring, the result multiplied by the squares of the exponent's set bits, in that order (so
    the same numbers). Used by the SymPy printer here and by the C printer (``export/pyc.py``)."""
    r = None
    while k:
        if k & 1:
            r = a if r is None else f"({r}*{a})"
        k >>= 1
        if k:
            a = f"({a}*{a})"
    return r

class _Printer(PythonCodePrinter):
    def _print_Symbol(self, expr):
        if expr.name.startswith(_MODE):  # the held sign of a guard: the kernel's argument mode[k]
            return f"mode[{expr.name[len(_MODE):]}]"
        return PREFIX + expr.name

    def _print_DiracDelta(self, expr):  # derivative of sign(): zero almost everywhere
        return "0.0"

    def _print_Heaviside(self, expr):
        return f"(0.0 if {self._print(expr.args[0])} < 0 else 1.0)"

    def _print_Pow(self, expr, rational=False):
        """A symbol to a small positive integer power as the products numba computes it by
        (repeated squaring, the same multiplications in the same order, so the same numbers):
        numba compiles each ``**`` with an integer exponent on its own, a sixtieth of a second."""
        base, e = expr.args
        if not (base.is_Symbol and e.is_Integer and 2 <= e <= _MAX_PRODUCT_POWER):
            return super()._print_Pow(expr, rational=rational)
        return power_as_products(self._print(base), int(e))

    # numba refuses integer literals beyond int64 (2**70, or a derivative's coefficient): floats
    def _print_Integer(self, expr):
        return super()._print_Integer(expr) if abs(expr.p) < 2**63 else self._print_Float(sp.Float(expr, 17))

    def _print_Rational(self, expr):
        return super()._print_Rational(expr) if max(abs(expr.p), expr.q) < 2**63 else self._print_Float(sp.Float(expr, 17))


def code(expr) -> str:
    """Python (math-module) source of a SymPy expression, as numba compiles it."""
    return _Printer({"fully_qualified_modules": True, "inline": True}).doprint(expr)


def _unpack(names: list[tuple[str, str]]) -> str:
    """Lines binding the (prefixed) user names to the kernel's arguments."""
    return "".join(f"    {PREFIX}{name} = {src}\n" for name, src in names)


def _without_unused_names(function: str) -> str:
    """``function``'s source without the lines of :func:`_unpack` whose name it never reads: numba
    types and lowers every line, used or not (a fifth of a second of each structure's compile)."""
    lines = function.split("\n")
    bound = re.compile(rf"    ({PREFIX}\w+) = ")
    def used(i: int, name: str) -> bool:
        return any(re.search(rf"\b{name}\b", line) for j, line in enumerate(lines) if j != i)
    return "\n".join(line for i, line in enumerate(lines) if not ((m := bound.match(line)) and not used(i, m[1])))


@functools.cache
def _kernel_module(functions: tuple[str, ...]) -> types.ModuleType:
    """The module of numba kernels with these sources, in the kernel cache."""
    from ..engine import cache

    body = "\n\n".join(f'@njit(cache=True, inline="always")\n{_without_unused_names(f)}' for f in functions)
    # math's functions imported by name: a global read, where `math.sin` is one and an attribute
    names = sorted(set(re.findall(r"\bmath\.(\w+)", body)))
    body = re.sub(r"\bmath\.(\w+)", r"\1", body)
    source = (f"from math import {', '.join(names)}\n\n" if names else "") + "from numba import njit\n\n" + body + "\n"
    return cache.write_and_import(f"fuzzydob_expr_{hashlib.sha256(source.encode()).hexdigest()[:16]}", source)


class _Guards:
    """The guards of a set of expressions: where they are not smooth.

    A comparison ``a < b`` (or ``<=``) has the guard ``b - a``, ``a > b`` the guard ``a - b``;
    ``abs(a)``, ``sign(a)`` and ``Heaviside(a)`` the guard ``a``; ``max(a, b)`` and ``min(a, b)``
    the guard ``a - b``.  A guard and its negative are one guard (``x2 > 0`` and ``x2 < 0`` share
    the surface ``x2 = 0``).  :meth:`held` rewrites an expression with each guard's sign a symbol
    ``mode[k]``, so that on one side of every guard it is smooth.

    The guards are numbered in the order :meth:`held` meets them, and it meets the places of an
    expression in the order they are written (:class:`Written`), an enclosing one before those
    inside it; places SymPy made (a derivative's) come after the written ones, in SymPy's sort
    order.  Never in the order of a set: the numbering, the guards' names and the generated
    code are the same under any hash seed."""

    def __init__(self):
        self.exprs: list[sp.Expr] = []
        self._rank: dict = {}  # a written place -> its position
        self._arguments: dict = {}  # a written max or min -> its arguments as written

    def write(self, written: Written) -> None:
        """Take the order of the places of ``written`` (those seen before keep theirs)."""
        for kink in written.kinks:
            self._rank.setdefault(kink, len(self._rank))
        for kink, args in written.arguments.items():
            self._arguments.setdefault(kink, args)

    def index(self, g: sp.Expr) -> tuple[int, int]:
        """(k, sign): ``g = sign * guard_k``, registering a new guard."""
        for k, known in enumerate(self.exprs):
            if sp.expand(g - known) == 0:
                return k, 1
            if sp.expand(g + known) == 0:
                return k, -1
        self.exprs.append(g)
        return len(self.exprs) - 1, 1

    def sign(self, g: sp.Expr) -> sp.Expr:
        k, sgn = self.index(g)
        return sgn * sp.Symbol(f"{_MODE}{k}", real=True)

    def _held_atom(self, atom):
        if isinstance(atom, sp.core.relational.Relational):
            a, b = atom.lhs, atom.rhs
            g = b - a if isinstance(atom, (sp.StrictLessThan, sp.LessThan)) else a - b
            return sp.StrictGreaterThan(self.sign(g), 0)
        if isinstance(atom, sp.Abs):
            return self.sign(atom.args[0]) * atom.args[0]
        if isinstance(atom, sp.sign):
            return self.sign(atom.args[0])
        if isinstance(atom, sp.Heaviside):
            return (1 + self.sign(atom.args[0])) / 2
        args = self._arguments.get(atom, ())
        args = args if len(args) == len(atom.args) and set(args) == set(atom.args) else atom.args
        a, b = args[0], atom.func(*args[1:]) if len(args) > 2 else args[1]
        s = self.sign(a - b)
        first, second = (a, b) if isinstance(atom, sp.Max) else (b, a)
        return (1 + s) / 2 * first + (1 - s) / 2 * second

    def held(self, expr, written: Written | None = None):
        """``expr`` with every non-smooth place replaced by its held side: of the outermost
        places, the first written first (see the class)."""
        if written is not None:
            self.write(written)
        last = len(self._rank)
        for _ in range(MAX_DEPTH + 1):
            atoms = _outermost(expr)
            if not atoms:
                return expr
            atom = min(atoms, key=lambda a: (self._rank.get(a, last), sp.default_sort_key(a)))
            expr = expr.xreplace({atom: self._held_atom(atom)})
        return expr


def _outermost(expr) -> list:
    """The places of ``expr`` not yet held (:data:`_KINKS`) that are inside no other one."""
    found, todo = [], [expr]
    while todo:
        node = todo.pop()
        if isinstance(node, _KINKS) and not _is_held(node):
            found.append(node)
        else:
            todo.extend(node.args)
    return found


def _is_held(atom) -> bool:
    """Whether ``atom`` is already a held comparison ``mode[k] > 0``."""
    return isinstance(atom, sp.core.relational.Relational) and any(
        str(s).startswith(_MODE) for s in atom.free_symbols)


def _x_symbols(n: int) -> dict[str, sp.Symbol]:
    return {f"x{i + 1}": _symbol(f"x{i + 1}") for i in range(n)}


def _rebuild(cls, kwargs):
    return cls(**kwargs)


class _Picklable:
    """Expression components hold compiled lambdas; pickling rebuilds them from the fields."""

    def __reduce__(self):
        return (_rebuild, (type(self), {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}))


def _key(name: str) -> dict:
    """Field metadata: the key of this field in a TOML file (``f`` for ``f_expr``...)."""
    return {"key": name}


@dataclass(frozen=True)
class ExpressionPlant(_Picklable, AbstractPlant):
    """``x_n' = f(x) + g(x) u`` with ``f`` and ``g`` written as expressions in ``x1..xn``.

    Example: ``ExpressionPlant(n=2, f_expr="-a*x1 - b*x2*abs(x2)", g_expr="1 + 0.5*cos(x1)",
    parameters={"a": 2.0, "b": 0.3})``; in a file the keys are ``f`` and ``g``.
    """

    n: int
    f_expr: str = field(metadata=_key("f"))
    g_expr: str = field(metadata=_key("g"))
    parameters: dict[str, float] = field(default_factory=dict)

    kind: ClassVar[str] = "expression"

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"plant.n: must be an integer >= 1, got {self.n!r}")
        xs = _x_symbols(self.n)
        params = _check_parameters("plant", self.parameters, set(xs))
        object.__setattr__(self, "parameters", params)
        names = {**xs, **{p: _symbol(p) for p in params}}
        seen_f, seen_g = Written(), Written()
        f = parse(self.f_expr, names, "plant.f", written=seen_f)
        g = parse(self.g_expr, names, "plant.g", written=seen_g)
        if _identically_zero(g):
            raise ValueError(f"plant.g: the control gain must not be identically zero, got {self.g_expr!r}")
        object.__setattr__(self, "_lam_args", [*xs.values(), *(names[p] for p in params)])
        _check_used("plant", params, (seen_f, seen_g))
        object.__setattr__(self, "_sym", (f, g))
        gs = _Guards()  # the kinks of f and g: the adaptive solver's events
        object.__setattr__(self, "_held", (gs.held(f, seen_f), gs.held(g, seen_g), tuple(gs.exprs)))

    @functools.cached_property
    def _num(self):  # the plain evaluation, built on first use (the compiled path never needs it)
        return tuple(sp.lambdify(self._lam_args, e, modules="math") for e in (*self._sym, *self._held[2]))

    @functools.cached_property  # printing SymPy is slow (a millisecond), and asked for every run
    def guard_names(self) -> tuple[str, ...]:
        """The guards of the kinks of ``f`` and ``g`` (see :class:`_Guards`), as expressions."""
        return tuple(str(g) for g in self._held[2])

    def guards(self, x) -> np.ndarray:
        return np.array([float(g(*x, *self.parameters.values())) for g in self._num[2:]])

    def f(self, x) -> float:
        return float(self._num[0](*x, *self.parameters.values()))

    def g(self, x) -> float:
        return float(self._num[1](*x, *self.parameters.values()))

    @functools.cached_property
    def _kernels(self) -> dict:
        unpack = _unpack([(f"x{i + 1}", f"x[{i}]") for i in range(self.n)] + [(p, f"pp[{j}]") for j, p in enumerate(self.parameters)])
        f, g = self._sym
        module = _kernel_module((
            f"def plant_f(x, pp):\n{unpack}    return {code(f)}\n",
            f"def plant_g(x, pp):\n{unpack}    return {code(g)}\n",
        ))
        kernels = {"plant_f": module.plant_f, "plant_g": module.plant_g}
        f_held, g_held, guards = self._held
        if not guards:
            return kernels
        lines = "".join(f"    out[{k}] = {code(g)}\n" for k, g in enumerate(guards))
        module = _kernel_module((
            f"def plant_guards(x, pp, out):\n{unpack}{lines}",
            f"def plant_f_held(mode, x, pp):\n{unpack}    return {code(f_held)}\n",
            f"def plant_g_held(mode, x, pp):\n{unpack}    return {code(g_held)}\n",
        ))
        return {**kernels, **{r: getattr(module, r) for r in ("plant_guards", "plant_f_held", "plant_g_held")}}

    def kernels(self) -> dict:
        """``f`` and ``g`` printed into numba kernels (rendered once per component), with their
        guards and held sides when they have kinks."""
        return self._kernels

    def params(self) -> np.ndarray:
        return np.array(list(self.parameters.values()), dtype=float)


@dataclass(frozen=True)
class ExpressionDisturbance(_Picklable, AbstractDisturbance):
    """A compounded disturbance written as expressions (Assumption 1).

    ``states`` name its internal states (integrals such as ``g(x_1, t)``), ``rates`` give their
    derivatives and ``initial`` their values at ``t = 0``.  ``regimes`` is a list of tables
    ``{when = "<condition>", d = "<expression>"}``, tried in order; the last may say
    ``when = "otherwise"`` (and is used whenever no condition holds).  ``D`` is the smooth part and
    ``phi(x)`` the bound on ``|D'|``; ``k_dot`` for the state-gain observer is derived from ``phi``
    by the chain rule along ``x_i' = x_(i+1)`` when ``phi`` does not depend on ``x_n``.
    In a file the keys are ``D`` and ``phi``.
    """

    n: int
    regimes: tuple[dict[str, str], ...]
    D_expr: str = field(metadata=_key("D"))
    phi_expr: str = field(metadata=_key("phi"))
    states: tuple[str, ...] = ()
    rates: tuple[str, ...] = ()
    initial: tuple[float, ...] = ()
    parameters: dict[str, float] = field(default_factory=dict)

    kind: ClassVar[str] = "expression"
    n_from_plant: ClassVar[bool] = True

    def __post_init__(self):
        if isinstance(self.n, bool) or not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"disturbance.n: must be an integer >= 1, got {self.n!r}")
        for name in ("states", "rates", "initial", "regimes"):
            v = getattr(self, name)
            if not isinstance(v, (list, tuple)):
                raise ValueError(f"disturbance.{name}: must be a list, got {v!r}")
            object.__setattr__(self, name, tuple(v))
        xs = _x_symbols(self.n)
        for name in self.states:
            if not (isinstance(name, str) and name.isidentifier()) or name in xs or name == "t" or name in FUNCTIONS:
                raise ValueError(f"disturbance.states: {name!r} is not a valid new name")
        if not (len(self.rates) == len(self.states) == len(self.initial)):
            raise ValueError(
                f"disturbance: states, rates and initial need one entry each per state, got "
                f"{len(self.states)}, {len(self.rates)}, {len(self.initial)}"
            )
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in self.initial):
            raise ValueError(f"disturbance.initial: must be finite numbers, got {self.initial!r}")
        params = _check_parameters("disturbance", self.parameters, {*xs, "t", *self.states})
        object.__setattr__(self, "parameters", params)
        t = _symbol("t")
        etas = {name: _symbol(name) for name in self.states}
        ps = {p: _symbol(p) for p in params}
        every = {**xs, "t": t, **etas, **ps}
        seen = {}  # what each expression's text holds, as written
        rates = [parse(r, every, f"disturbance.rates[{i}]", written=seen.setdefault(f"rates[{i}]", Written()))
                 for i, r in enumerate(self.rates)]
        D = parse(self.D_expr, every, "disturbance.D", written=seen.setdefault("D", Written()))
        phi = parse(self.phi_expr, {**xs, **ps}, "disturbance.phi", written=seen.setdefault("phi", Written()))
        if not self.regimes:
            raise ValueError("disturbance.regimes: needs at least one regime {when = ..., d = ...}")
        conds, ds = [], []
        for i, reg in enumerate(self.regimes):
            if not isinstance(reg, dict):
                raise ValueError(f"disturbance.regimes[{i}]: must be a table {{when = ..., d = ...}}, got {reg!r}")
            unknown = set(reg) - {"when", "d"}
            if unknown or "d" not in reg:
                raise ValueError(f"disturbance.regimes[{i}]: needs the keys 'when' and 'd' only, got {sorted(reg)}")
            when = str(reg.get("when", "otherwise")).strip()
            cond = sp.true if when.lower() in OTHERWISE else parse(
                when, every, f"disturbance.regimes[{i}].when", condition=True, written=seen.setdefault(f"when{i}", Written()))
            if cond == sp.true and i < len(self.regimes) - 1:
                said = f'"{when}"' if when.lower() in OTHERWISE else f'"{when}" (always true)'
                if "when" not in reg:
                    said = '"otherwise" (the default)'
                raise ValueError(
                    f"disturbance.regimes[{i}].when: {said} may only be the last regime "
                    "(the regimes after it would never apply)"
                )
            conds.append(cond)
            ds.append(parse(reg["d"], every, f"disturbance.regimes[{i}].d", written=seen.setdefault(f"d{i}", Written())))
        # exact k_dot along x_i' = x_(i+1): needs d phi / d x_n = 0
        last_free = xs[f"x{self.n}"] not in phi.free_symbols
        phi_dot = sp.Integer(0)
        if last_free:
            phi_dot = sum((sp.diff(phi, xs[f"x{i + 1}"]) * xs[f"x{i + 2}"] for i in range(self.n - 1)), sp.Integer(0))
            phi_dot = phi_dot.replace(sp.DiracDelta, lambda *a: 0)
        _check_used("disturbance", params, seen.values())
        # the guards in their documented order: regime by regime (its when, then its d), phi,
        # phi_dot, the rates; within each, as written (docs/experiments.md)
        gs, none = _Guards(), Written()
        held_regimes = [(gs.held(c, seen.get(f"when{i}", none)), gs.held(d, seen[f"d{i}"])) for i, (c, d) in enumerate(zip(conds, ds))]
        held = {"conds": [c for c, _ in held_regimes], "ds": [d for _, d in held_regimes], "phi": gs.held(phi, seen["phi"]),
                "phi_dot": gs.held(phi_dot), "rates": [gs.held(r, seen[f"rates[{i}]"]) for i, r in enumerate(rates)]}
        object.__setattr__(self, "_sym", {"rates": rates, "D": D, "phi": phi, "phi_dot": phi_dot, "conds": conds, "ds": ds,
                                          "guards": tuple(gs.exprs), "held": held})
        object.__setattr__(self, "_last_free", bool(last_free))
        object.__setattr__(self, "_held_rates", any(h != r for h, r in zip(held["rates"], rates)))
        object.__setattr__(self, "_lam_args", [*xs.values(), t, *etas.values(), *ps.values()])

    @functools.cached_property
    def _num(self):  # the plain evaluation, built on first use (the compiled path never needs it)
        lam = functools.partial(sp.lambdify, self._lam_args, modules="math")
        sym = self._sym
        return {
            "rates": [lam(r) for r in sym["rates"]], "D": lam(sym["D"]), "phi": lam(sym["phi"]),
            "phi_dot": lam(sym["phi_dot"]), "conds": [lam(c) for c in sym["conds"]], "ds": [lam(d) for d in sym["ds"]],
            "guards": [lam(g) for g in sym["guards"]],
            "held_conds": [sp.lambdify([sp.Symbol(f"{_MODE}{k}", real=True) for k in range(len(sym["guards"]))], c, modules="math")
                           for c in sym["held"]["conds"]],
        }

    # --- the disturbance protocol ---------------------------------------------------------
    @property
    def n_eta(self) -> int:
        return len(self.states)

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.states

    def initial_state(self) -> np.ndarray:
        return np.array(self.initial, dtype=float)

    def _args(self, x, t=0.0, eta=()):
        return (*(float(v) for v in x), float(t), *(float(v) for v in eta), *self.parameters.values())

    def eta_dot(self, x, t, eta) -> np.ndarray:
        return np.array([r(*self._args(x, t, eta)) for r in self._num["rates"]], dtype=float)

    def branch(self, x, t, eta) -> int:
        a = self._args(x, t, eta)
        for i, cond in enumerate(self._num["conds"]):
            if cond(*a):
                return i
        return len(self._num["conds"]) - 1

    def thresholds(self) -> tuple[float, ...]:
        """The levels of the first state at which a regime's condition changes, the guards that
        read that state and parameters alone (``mu >= b0`` gives ``b0``), in the order of the
        guards; a condition on ``x``, ``t`` or several states is no level of one state, and gives
        none (nor does a disturbance without states)."""
        if not self.states:
            return ()
        eta = _symbol(self.states[0])
        values = {_symbol(p): v for p, v in self.parameters.items()}
        used = sorted({int(s.name[len(_MODE):]) for c in self._sym["held"]["conds"] for s in c.free_symbols
                       if s.name.startswith(_MODE)})
        levels: list[float] = []
        for k in used:
            g = self._sym["guards"][k]
            if not g.free_symbols - set(values) <= {eta} or eta not in g.free_symbols:
                continue
            roots = sp.solveset(g.xreplace(values), eta, domain=sp.S.Reals)
            if isinstance(roots, sp.FiniteSet):
                levels += [float(r) for r in roots if r.is_number and float(r) not in levels]
        return tuple(levels)

    @property
    def held_rates(self) -> bool:
        """Whether a rate has a kink (an ``abs``, ``sign``...): then it is held too."""
        return self._held_rates

    @functools.cached_property  # printing SymPy is slow (a millisecond), and asked for every run
    def guard_names(self) -> tuple[str, ...]:
        """The guards of the regimes' conditions and of the kinks of ``d``, the rates, ``phi`` and
        ``phi_dot`` (see :class:`_Guards`), as expressions."""
        return tuple(str(g) for g in self._sym["guards"])

    def guards(self, x, t, eta) -> np.ndarray:
        a = self._args(x, t, eta)
        return np.array([float(g(*a)) for g in self._num["guards"]])

    def regime(self, mode) -> int:
        for i, cond in enumerate(self._num["held_conds"]):
            if cond(*(float(m) for m in mode[: len(self.guard_names)])):
                return i
        return len(self.regimes) - 1

    def d(self, x, t, eta) -> float:
        return float(self._num["ds"][self.branch(x, t, eta)](*self._args(x, t, eta)))

    def D(self, x, t, eta) -> float:
        return float(self._num["D"](*self._args(x, t, eta)))

    def phi(self, x) -> float:
        return float(self._num["phi"](*self._args(x, 0.0, np.zeros(self.n_eta))))

    def phi_dot(self, x) -> float:
        return float(self._num["phi_dot"](*self._args(x, 0.0, np.zeros(self.n_eta))))

    def phi_depends_on_last_state(self, n: int) -> bool:
        return not self._last_free

    def check(self, n: int) -> None:
        if self.n != n:
            raise ValueError(f"disturbance.n: the plant has n = {n} states, got {self.n}")

    def kernels(self) -> dict:
        """Every role printed into numba kernels (rendered once per component)."""
        return self._kernels

    @functools.cached_property
    def _kernels(self) -> dict:
        sym = self._sym
        unpack = _unpack(
            [(f"x{i + 1}", f"x[{i}]") for i in range(self.n)] + [("t", "t")]
            + [(name, f"eta[{i}]") for i, name in enumerate(self.states)]
            + [(p, f"dp[{j}]") for j, p in enumerate(self.parameters)]
        )
        unpack_x = _unpack([(f"x{i + 1}", f"x[{i}]") for i in range(self.n)] + [(p, f"dp[{j}]") for j, p in enumerate(self.parameters)])

        def bodies(part):  # the live expressions (sym) or the held ones: the same kernels' bodies
            rates = "".join(f"    out[{i}] = {code(r)}\n" for i, r in enumerate(part["rates"])) or "    pass\n"
            chooser = "".join(f"    if {code(c)}:\n        return {i}.0\n" for i, c in enumerate(part["conds"]))
            d_body = "".join(f"    if {code(c)}:\n        return {code(d)}\n" for c, d in zip(part["conds"], part["ds"]))
            return rates, chooser, d_body

        rates, chooser, d_body = bodies(sym)
        module = _kernel_module((
            f"def dist_eta_dot(x, t, eta, dp, out):\n{unpack}{rates}",
            f"def dist_d(x, t, eta, dp):\n{unpack}{d_body}    return {code(sym['ds'][-1])}\n",
            f"def dist_D(x, t, eta, dp):\n{unpack}    return {code(sym['D'])}\n",
            f"def dist_phi(x, dp):\n{unpack_x}    return {code(sym['phi'])}\n",
            f"def dist_phi_dot(x, dp):\n{unpack_x}    return {code(sym['phi_dot'])}\n",
            f"def dist_branch(x, t, eta, dp):\n{unpack}{chooser}    return {len(sym['conds']) - 1}.0\n",
        ))
        kernels = {f"dist_{r}": getattr(module, f"dist_{r}") for r in ("eta_dot", "d", "D", "phi", "phi_dot", "branch")}
        if not sym["guards"]:
            return kernels
        held = sym["held"]
        guards = "".join(f"    out[{k}] = {code(g)}\n" for k, g in enumerate(sym["guards"]))
        held_rates, regime, d_held = bodies(held)
        module = _kernel_module((
            f"def dist_guards(x, t, eta, dp, out):\n{unpack}{guards}",
            f"def dist_regime(mode, dp):\n{regime}    return {len(held['conds']) - 1}.0\n",
            f"def dist_d_held(mode, x, t, eta, dp):\n{unpack}{d_held}    return {code(held['ds'][-1])}\n",
            f"def dist_phi_held(mode, x, dp):\n{unpack_x}    return {code(held['phi'])}\n",
            f"def dist_phi_dot_held(mode, x, dp):\n{unpack_x}    return {code(held['phi_dot'])}\n",
            f"def dist_eta_dot_held(mode, x, t, eta, dp, out):\n{unpack}{held_rates}",
        ))
        return {**kernels, **{f"dist_{r}": getattr(module, f"dist_{r}")
                              for r in ("guards", "regime", "d_held", "phi_held", "phi_dot_held", "eta_dot_held")}}

    def params(self) -> np.ndarray:
        return np.array(list(self.parameters.values()), dtype=float)


@dataclass(frozen=True)
class ExpressionReference(_Picklable, AbstractReference):
    """A reference ``y_d(t)`` written as an expression in ``t``; SymPy gives its derivatives
    (up to order :attr:`max_order`, so for systems with ``n <= max_order``).

    Assumption 2 wants it smooth and bounded: use smooth functions of ``t``.
    """

    y_d: str
    parameters: dict[str, float] = field(default_factory=dict)

    kind: ClassVar[str] = "expression"
    max_order: ClassVar[int] = 6

    def __post_init__(self):
        params = _check_parameters("reference", self.parameters, {"t"})
        object.__setattr__(self, "parameters", params)
        t = _symbol("t")
        ps = {p: _symbol(p) for p in params}
        seen = Written()
        expr = parse(self.y_d, {"t": t, **ps}, "reference.y_d", written=seen)
        _check_used("reference", params, (seen,))
        derivs = [expr]
        for _ in range(self.max_order):
            derivs.append(sp.diff(derivs[-1], t))
        object.__setattr__(self, "_sym", derivs)
        object.__setattr__(self, "_lam_args", (t, *ps.values()))
        gs = _Guards()  # kinks in t (Assumption 2 wants none): the adaptive solver's events
        gs.write(seen)
        object.__setattr__(self, "_held", ([gs.held(e) for e in derivs], tuple(gs.exprs)))

    @functools.cached_property
    def _num(self):
        return [sp.lambdify(self._lam_args, e, modules="math") for e in (*self._sym, *self._held[1])]

    @functools.cached_property  # printing SymPy is slow (a millisecond), and asked for every run
    def guard_names(self) -> tuple[str, ...]:
        """The guards of the kinks of ``y_d`` and its derivatives (see :class:`_Guards`)."""
        return tuple(str(g) for g in self._held[1])

    def guards(self, t: float) -> np.ndarray:
        return np.array([float(g(t, *self.parameters.values())) for g in self._num[len(self._sym):]])

    def derivatives(self, t: float, order: int) -> np.ndarray:
        return np.array([float(f(t, *self.parameters.values())) for f in self._num[: order + 1]])

    def check(self, n: int) -> None:
        if n > self.max_order:
            raise ValueError(f"reference: its derivatives are available up to order {self.max_order}, n = {n} needs {n}")

    def _kernels(self, order: int | None) -> dict:
        """The kernels for the derivatives up to ``order`` (``out`` has ``order + 1`` entries), or,
        for ``None``, up to :attr:`max_order` for any ``out.size``; printed once per order."""
        printed = self.__dict__.setdefault("_printed", {})  # a cache beside the frozen fields
        if order not in printed:
            printed[order] = self._print_kernels(order)
        return printed[order]

    def _print_kernels(self, order: int | None) -> dict:
        unpack = _unpack([("t", "t")] + [(p, f"rp[{j}]") for j, p in enumerate(self.parameters)])
        held, guards = self._held

        def lines(exprs) -> str:
            if order is None:  # any size: each derivative behind a test of it
                return "".join(f"    if out.size > {k}:\n        out[{k}] = {code(e)}\n" for k, e in enumerate(exprs))
            return "".join(f"    out[{k}] = {code(e)}\n" for k, e in enumerate(exprs[: order + 1]))

        kernels = {"reference": _kernel_module((f"def reference(t, rp, out):\n{unpack}{lines(self._sym)}",)).reference}
        if not guards:
            return kernels
        guard_lines = "".join(f"    out[{k}] = {code(g)}\n" for k, g in enumerate(guards))
        module = _kernel_module((f"def reference_guards(t, rp, out):\n{unpack}{guard_lines}",
                                 f"def reference_held(mode, t, rp, out):\n{unpack}{lines(held)}"))
        return {**kernels, "reference_guards": module.reference_guards, "reference_held": module.reference_held}

    def kernels(self) -> dict:
        """``y_d`` and its derivatives printed into a numba kernel (rendered once per component),
        with their guards and held sides when they have kinks: every derivative up to
        :attr:`max_order`, as many as ``out`` has room for."""
        return self._kernels(None)

    def kernels_up_to(self, order: int) -> dict:
        """The kernels for a loop of order ``n = order``: the derivatives up to ``order`` only, with
        no test of ``out.size`` (a fifth of a second less to compile for Example 1, n = 3)."""
        if not 0 <= order <= self.max_order:
            raise ValueError(f"reference: its derivatives are available up to order {self.max_order}, asked for {order}")
        return self._kernels(int(order))

    def params(self) -> np.ndarray:
        return np.array(list(self.parameters.values()), dtype=float)
