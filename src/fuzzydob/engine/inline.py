"""Inline the components' kernels into the generated right-hand side, as source.

numba inlines a kernel marked ``inline="always"`` by translating it on its own and copying its
intermediate code into the caller, twice over for each call (a kernel that calls a helper is
copied with the helper in it, at every level): for Example 1 that was a ninth of its structure's
compile.  Pasting the kernels' source into ``evaluate`` instead gives numba one function to
translate, with the same operations in the same order, so the same numbers.

:func:`expand` rewrites the calls that are a whole statement (``v = k(...)``, ``a, b = k(...)``,
``s[i] = k(...)``, ``v += k(...)``, ``return k(...)``, ``k(...)``) of the functions it is given,
after moving a call of a kernel that writes to no array from inside an expression into a
statement of its own before it (not from where Python may skip it: ``a if c else b``, ``and``,
``or``, a chained comparison; ``s[i] += k(...)``, which reads ``s[i]`` first, stays a call); the kernel's
arguments are bound once, in order, to names of its own (a plain name or constant is used as it
is unless the kernel assigns to it), its locals are renamed apart, its module's globals are
imported under names of their own, and each ``return`` becomes an assignment to the call's
target, the code after an ``if`` that returns moving into its ``else``.  A kernel is left as a
call (numba inlines it as before) when it has a return inside a loop, or other arguments
than plain ones (defaults, ``*args``, keywords), or would grow more than :data:`MAX_GROWTH`
times when its returns are unfolded.
"""

from __future__ import annotations

import ast
import copy
import functools
import inspect
import itertools
import logging
import sys
import textwrap
import types
from dataclasses import dataclass
from typing import Any

#: A kernel whose returns, unfolded into if/else, would make it this many times longer stays a call.
MAX_GROWTH = 3

#: Every call this module declines to paste, or to move out of an expression, is logged here at
#: debug level with the reason (``logging.getLogger("fuzzydob.engine.inline").setLevel("DEBUG")``).
log = logging.getLogger(__name__)

#: Functions of numpy that write into an array they are given (any call with ``out=`` does too).
_NUMPY_WRITERS = {"copyto", "put", "place", "putmask", "fill_diagonal", "put_along_axis"}


@dataclass(frozen=True)
class Callee:
    """What a name called in the generated code stands for: a numba kernel, and for a
    :class:`~fuzzydob.system.base.Sized` one its shape (the last argument, a constant)."""

    kernel: Any
    shape: tuple[int, ...] | None = None


#: Modules whose names the generated code imports from where they are defined (``math.sin``
#: read by two kernels is one ``_math_sin``); any other global comes from the kernel's module.
_LIBRARIES = {"math", "numpy", "cmath"}

#: The target of a ``return k(...)``: each of the kernel's returns stays a return.
RETURN = object()


def expand(source: str, functions: tuple[str, ...], callees: dict[str, Callee]) -> str:
    """``source`` with the calls to ``callees`` in ``functions`` replaced by the kernels' code.

    Only those functions are rewritten (printed again from their syntax tree, so without their
    comments); every other line of ``source``, its header included, stays as it is."""
    tree = ast.parse(source)
    imports: dict[tuple[str, str], str] = {}
    expander = _Expander(callees, imports, itertools.count())
    changed = [node for node in tree.body if isinstance(node, ast.FunctionDef) and node.name in functions]
    for node in changed:
        node.body = expander.block(node.body)
    lines = splice(source, changed).split("\n")
    if imports:
        first = next(_start(n) for n in tree.body if isinstance(n, ast.FunctionDef))
        lines[first:first] = [f"import {module} as {alias}" if name is None else f"from {module} import {name} as {alias}"
                              for (module, name), alias in imports.items()] + ["", ""]
    return "\n".join(lines)


def _start(node: ast.FunctionDef) -> int:
    """The index of a function's first line (its first decorator's) in its source's lines."""
    return min([node.lineno] + [d.lineno for d in node.decorator_list]) - 1


def splice(source: str, functions: list) -> str:
    """``source`` with each of ``functions`` (top-level definitions parsed from it, then changed)
    printed again in place of its lines (so without its comments); every other line stays."""
    lines = source.split("\n")
    for node in sorted(functions, key=lambda n: n.lineno, reverse=True):
        lines[_start(node):node.end_lineno] = ast.unparse(node).split("\n")
    return "\n".join(lines)


def _nodes(body):
    """Every node of a list of statements."""
    return ast.walk(ast.Module(body=body, type_ignores=[]))


def _parsed(fn) -> ast.FunctionDef | None:
    """The definition of ``fn``, or None when it cannot be inlined as source (:func:`_definition` says why)."""
    return _definition(fn)[0]


@functools.cache
def _definition(fn) -> tuple[ast.FunctionDef | None, str | None]:
    """``(the definition of fn, None)``, or ``(None, why it cannot be inlined as source)``."""
    try:
        node = ast.parse(textwrap.dedent(inspect.getsource(fn))).body[0]
    except (OSError, TypeError, SyntaxError, IndexError) as exc:
        return None, f"its source cannot be read ({exc})"
    a = node.args if isinstance(node, ast.FunctionDef) else None
    why = ("it is not a plain function definition" if a is None
           else "it has other arguments than plain ones" if a.vararg or a.kwarg or a.kwonlyargs or a.posonlyargs or a.defaults
           else "it is a closure" if fn.__code__.co_freevars
           else next((f"it uses {type(n).__name__}" for n in _nodes(node.body)
                      if isinstance(n, (ast.Global, ast.Nonlocal, ast.Lambda, ast.FunctionDef, ast.ListComp, ast.GeneratorExp,
                                        ast.DictComp, ast.SetComp, ast.Yield, ast.YieldFrom, ast.Try, ast.With, ast.Match))),
                     "it returns from inside a loop" if _returns_in_loops(node.body) else None))
    if why is not None:
        return None, why
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
        body = body[1:]  # the docstring
    node.body = body or [ast.Pass()]
    return node, None


def _name(fn) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__name__', fn)}"


def _pure(fn, seen: frozenset = frozenset()) -> bool:
    """Whether the kernel ``fn`` writes to no array and calls no kernel that does: moving a call to
    it ahead of the rest of an expression cannot change what the rest reads.

    A write is an assignment to a subscript or an attribute, a method call on a value
    (``x.fill(0.0)``, ``x.sort()``: the method may write to ``x``), a call with ``out=``, a numpy
    function that writes into its argument (:data:`_NUMPY_WRITERS`), or a call of a kernel that is
    not pure itself; calls of ``math``'s and numpy's other functions and of builtins are pure."""
    node = _parsed(fn)
    if node is None or fn in seen:
        return False
    for n in _nodes(node.body):
        if isinstance(n, (ast.Subscript, ast.Attribute)) and isinstance(n.ctx, ast.Store):
            return False
        if isinstance(n, ast.Call) and not _pure_call(fn, n, seen):
            return False
    return True


def _pure_call(fn, call: ast.Call, seen: frozenset) -> bool:
    if any(k.arg == "out" for k in call.keywords):
        return False
    if isinstance(call.func, ast.Name):
        callee = fn.__globals__.get(call.func.id)
        if hasattr(callee, "py_func"):
            return _pure(callee.py_func, seen | {fn})
        return getattr(callee, "__name__", None) not in _NUMPY_WRITERS or getattr(callee, "__module__", "") != "numpy"
    if isinstance(call.func, ast.Attribute):  # module.function(...) is pure, value.method(...) may write
        base = call.func.value
        while isinstance(base, ast.Attribute):
            base = base.value
        module = fn.__globals__.get(base.id) if isinstance(base, ast.Name) else None
        return isinstance(module, types.ModuleType) and call.func.attr not in _NUMPY_WRITERS
    return False


def _returns_in_loops(body, in_loop: bool = False) -> bool:
    for stmt in body:
        if isinstance(stmt, ast.Return) and in_loop:
            return True
        inner = in_loop or isinstance(stmt, (ast.For, ast.While))
        for field in ("body", "orelse"):
            if _returns_in_loops(getattr(stmt, field, []), inner):
                return True
    return False


def _has_return(body) -> bool:
    return any(isinstance(n, ast.Return) for stmt in body for n in ast.walk(stmt))


def assigned(body) -> set[str]:
    """Names a function body assigns (its locals, with the arguments it rebinds)."""
    return {n.id for stmt in body for n in ast.walk(stmt) if isinstance(n, ast.Name) and isinstance(n.ctx, (ast.Store, ast.Del))}


def inlinable(value) -> Any:
    """The numba kernel that ``value`` is, if numba would inline it (``inline="always"``) and it
    can be imported by its name (a function of a script, or one kept in this process only, as
    :mod:`fuzzydob.authoring.functions` keeps a user's lambda, stays a call)."""
    options = getattr(value, "targetoptions", None)
    fn = getattr(value, "py_func", None)
    if options is None or options.get("inline") != "always" or fn is None:
        return None
    if fn.__module__ == "__main__" or getattr(sys.modules.get(fn.__module__), fn.__name__, None) is not value:
        log.debug("%s stays a call: it cannot be imported by its name (a function of a script, or of this process only)",
                  _name(fn))
        return None
    return value


class _Expander:
    def __init__(self, callees: dict[str, Callee], imports: dict, counter):
        self.callees, self.imports, self.counter = callees, imports, counter
        self.active: list = []  # the kernels being pasted, outermost first

    # --- the statements of a block, with the whole-statement calls expanded ---------------------
    def block(self, body, scope: dict[str, Callee] | None = None) -> list:
        out = []
        for stmt in body:
            if isinstance(stmt, (ast.If, ast.For, ast.While)):
                stmt.body = self.block(stmt.body, scope) or [ast.Pass()]
                stmt.orelse = self.block(stmt.orelse, scope)
            for hoisted in self.hoist(stmt, scope):
                expanded = self.statement(hoisted, scope)
                out.extend(expanded if expanded is not None else [hoisted])
            expanded = self.statement(stmt, scope)
            out.extend(expanded if expanded is not None else [stmt])
        return out

    def hoist(self, stmt, scope) -> list:
        """Assignments ``_callN = k(...)`` for the calls inside ``stmt``'s expressions of kernels
        that write to no array (:func:`_pure`: so computing them first cannot change what the
        rest of the expression reads), inner calls first, with each call in ``stmt`` replaced by
        its name; not from where an expression may be skipped (``a if c else b``, ``and``,
        ``or``, a chained comparison) or evaluated again (a loop's condition)."""
        if isinstance(stmt, ast.AugAssign) and not isinstance(stmt.target, ast.Name):
            self._declined(stmt, "its target is read before its value, so no call moves ahead of it")
            return []  # the target is read before the value: a call moved ahead could change it
        if isinstance(stmt, (ast.Assign, ast.AugAssign, ast.Return, ast.Expr)) and isinstance(stmt.value, ast.Call):
            holder, field = stmt.value, "args"  # the call itself is inlined whole: hoist from its arguments
        elif isinstance(stmt, (ast.Assign, ast.AugAssign, ast.Return, ast.Expr)) and stmt.value is not None:
            holder, field = stmt, "value"
        elif isinstance(stmt, ast.If):
            holder, field = stmt, "test"
        else:
            return []
        callees = scope if scope is not None else self.callees
        out = []

        def visit(node):
            if isinstance(node, (ast.IfExp, ast.BoolOp, ast.Lambda, ast.ListComp, ast.SetComp, ast.DictComp,
                                 ast.GeneratorExp, ast.NamedExpr)) or (isinstance(node, ast.Compare) and len(node.ops) > 1):
                self._declined(node, f"Python may skip or repeat parts of it ({type(node).__name__})", callees, stmt)
                return node
            for name, value in ast.iter_fields(node):
                if isinstance(value, ast.AST):
                    setattr(node, name, visit(value))
                elif isinstance(value, list):
                    setattr(node, name, [visit(v) if isinstance(v, ast.AST) else v for v in value])
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in callees:
                if node.keywords or not _pure(callees[node.func.id].kernel.py_func):
                    log.debug("%s stays a call inside `%s`: %s", node.func.id, ast.unparse(stmt).split("\n")[0],
                              "it has keywords" if node.keywords else "it may write to an array, so it is not moved ahead")
                    return node
                name = f"_call{next(self.counter)}"
                out.append(ast.Assign([ast.Name(name, ast.Store())], node, lineno=0))
                return ast.Name(name, ast.Load())
            return node

        value = getattr(holder, field)
        setattr(holder, field, [visit(v) for v in value] if isinstance(value, list) else visit(value))
        return out

    def statement(self, stmt, scope):
        call, target, aug = None, None, None
        if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call):
            call = stmt.value
        elif isinstance(stmt, ast.Return) and isinstance(stmt.value, ast.Call):
            call, target = stmt.value, RETURN
        elif isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.value, ast.Call):
            call, target = stmt.value, stmt.targets[0]
        elif isinstance(stmt, ast.AugAssign) and isinstance(stmt.value, ast.Call) and isinstance(stmt.target, ast.Name):
            call, target, aug = stmt.value, stmt.target, stmt.op  # (s[i] += k(): s[i] is read first, stays a call)
        if call is None or not isinstance(call.func, ast.Name):
            return None
        callee = (scope if scope is not None else self.callees).get(call.func.id)
        if callee is None:
            return None
        if call.keywords or any(isinstance(a, ast.Starred) for a in call.args):
            log.debug("%s stays a call: called with keywords or *args", call.func.id)
            return None
        return self.inline(callee, call.args, target, aug)

    def _declined(self, node, why: str, callees: dict | None = None, where=None) -> None:
        """Log that the calls of kernels inside ``node`` (of the statement ``where``) are not moved out of it, and why."""
        callees = self.callees if callees is None else callees
        names = sorted({n.func.id for n in ast.walk(node) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
                        and n.func.id in callees})
        if names:
            log.debug("%s stay%s a call inside `%s`: %s", ", ".join(names), "s" if len(names) == 1 else "",
                      ast.unparse(node if where is None else where).split("\n")[0], why)

    # --- one call -----------------------------------------------------------------------------
    def inline(self, callee: Callee, args, target, aug):
        fn = callee.kernel.py_func
        node = _parsed(fn)
        params = [a.arg for a in node.args.args] if node is not None else []
        given = list(args) + ([ast.Constant(callee.shape)] if callee.shape is not None else [])
        if node is None:
            log.debug("%s stays a call: %s", _name(fn), _definition(fn)[1])
            return None
        if len(given) != len(params) or (target is not None and not _has_return(node.body)):
            log.debug("%s stays a call: %s", _name(fn), f"given {len(given)} arguments for {len(params)} parameters"
                      if len(given) != len(params) else "its value is used but it has no return")
            return None
        if fn in self.active:
            log.debug("%s stays a call: it calls itself", _name(fn))
            return None
        k = next(self.counter)
        prefix = f"_{fn.__name__.lstrip('_')}_{k}_"  # the last _k_ is unique: no two pastes share a prefix
        body = copy.deepcopy(node.body)
        stored = assigned(body)
        read = {n.id for stmt in body for n in ast.walk(stmt) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}
        rename: dict[str, ast.expr] = {}
        bind = []
        for p, a in zip(params, given):
            if p not in read and p not in stored and not any(isinstance(n, ast.Call) for n in ast.walk(a)):
                continue  # an argument the kernel never reads, and computing it does nothing else
            if isinstance(a, (ast.Name, ast.Constant)) and p not in stored:
                rename[p] = a  # used as it is
            else:
                rename[p] = ast.Name(prefix + p, ast.Load())
                bind.append(ast.Assign([ast.Name(prefix + p, ast.Store())], a, lineno=0))
        body = _fold_constant_unpacking(body, rename)
        stored = assigned(body)
        local = stored | set(params)
        scope: dict[str, Callee] = {}
        for n in _nodes(body):
            if isinstance(n, ast.Name) and n.id not in local and n.id not in rename and n.id in fn.__globals__:
                alias = self.alias(fn, n.id)
                if (kernel := inlinable(fn.__globals__[n.id])) is not None:
                    scope[alias] = Callee(kernel)
                rename[n.id] = ast.Name(alias, ast.Load())
        for n in local - set(rename):
            rename[n] = ast.Name(prefix + n, ast.Load())
        body = [_Rename(rename).visit(s) for s in body]
        unfolded = self.returns(body, target, aug, prefix)
        if unfolded is None:
            log.debug("%s stays a call: a path that its value needs ends without a return, or unfolding its "
                      "returns would make it more than %d times longer", _name(fn), MAX_GROWTH)
            return None
        self.active.append(fn)
        try:
            return bind + self.block(unfolded, scope)
        finally:
            self.active.pop()

    def alias(self, fn, name: str) -> str:
        """The generated module's name for the global ``name`` of ``fn``'s module: imported from
        where it is defined (``math.sin``, whichever kernel module imported it, is ``_math_sin``)."""
        value = fn.__globals__[name]
        home, own = fn.__module__, name  # the kernel's module, importable (see inlinable)
        module = value if isinstance(value, types.ModuleType) else sys.modules.get(getattr(value, "__module__", None) or "")
        if module is not None and module.__name__.split(".")[0] in _LIBRARIES:
            if module is value:
                home, own = value.__name__, None
            elif getattr(module, getattr(value, "__name__", ""), None) is value:
                home, own = module.__name__, value.__name__
        key = (home, own)
        if key not in self.imports:
            alias = "_" + "_".join(p.lstrip("_") for p in (home.rsplit(".", 1)[-1], own) if p)
            while alias in self.imports.values():  # another module's name of the same form
                alias += "_"
            self.imports[key] = alias
        return self.imports[key]

    def returns(self, body, target, aug, prefix):
        """``body`` with each ``return v`` an assignment of ``v`` to the call's target; None when
        a path that the call's value needs ends without a return, or the body would grow too much."""
        size = sum(1 for _ in _nodes(body))
        out, falls_off = self._unfold(body, target, aug, prefix)
        if (falls_off and target is not None) or sum(1 for _ in _nodes(out)) > MAX_GROWTH * size + 10:
            return None
        return out

    def _unfold(self, body, target, aug, prefix) -> tuple[list, bool]:
        """(the statements, whether a path reaches their end without a return)."""
        out = []
        for i, stmt in enumerate(body):
            if isinstance(stmt, ast.Return):
                out.extend(self._assign(stmt.value, target, aug, prefix))
                return out, stmt.value is None and target is not RETURN  # a bare return gives no value
            if isinstance(stmt, ast.If) and _has_return([stmt]):
                rest = body[i + 1:]
                then, a = self._unfold(stmt.body + copy.deepcopy(rest), target, aug, prefix)
                other, b = self._unfold(stmt.orelse + copy.deepcopy(rest), target, aug, prefix)
                out.append(ast.If(stmt.test, then or [ast.Pass()], other))
                return out, a or b
            out.append(stmt)
        return out, True

    @staticmethod
    def _assign(value, target, aug, prefix):
        if target is RETURN:
            return [ast.Return(value)]
        if value is None:
            return []
        if target is None:  # the value is not used: numba would type it all the same
            return [ast.Assign([ast.Name(prefix + "unused", ast.Store())], value, lineno=0)]
        target = copy.deepcopy(target)
        if aug is not None:
            return [ast.AugAssign(target, aug, value)]
        if (isinstance(target, ast.Tuple) and isinstance(value, ast.Tuple) and len(target.elts) == len(value.elts)
                and all(isinstance(e, ast.Name) for e in target.elts)):
            if not {n.id for e in target.elts for n in ast.walk(e) if isinstance(n, ast.Name)} & {
                    n.id for e in value.elts for n in ast.walk(e) if isinstance(n, ast.Name)}:
                return [ast.Assign([t], v, lineno=0) for t, v in zip(target.elts, value.elts)]
        return [ast.Assign([target], value, lineno=0)]


def _fold_constant_unpacking(body, rename: dict) -> list:
    """``a, b = (0, 5)`` at the top of ``body`` (a sized kernel's shape), with ``a`` and ``b``
    assigned nowhere else: the names become the constants, so that numba drops ``if a:``."""
    out = []
    for stmt in body:
        if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Tuple)
                and isinstance(stmt.value, ast.Name) and isinstance(rename.get(stmt.value.id), ast.Constant)
                and isinstance(rename[stmt.value.id].value, tuple)
                and all(isinstance(e, ast.Name) for e in stmt.targets[0].elts)
                and len(stmt.targets[0].elts) == len(rename[stmt.value.id].value)):
            names = [e.id for e in stmt.targets[0].elts]
            others = assigned([s for s in body if s is not stmt])
            if not set(names) & others:
                rename.update({n: ast.Constant(v) for n, v in zip(names, rename[stmt.value.id].value)})
                continue
        out.append(stmt)
    return out


class _Rename(ast.NodeTransformer):
    """Names replaced by expressions (a parameter by its argument) or by other names."""

    def __init__(self, rename: dict[str, ast.expr]):
        self.rename = rename

    def visit_Name(self, node):
        new = self.rename.get(node.id)
        if new is None:
            return node
        if isinstance(node.ctx, ast.Load):
            return copy.deepcopy(new)
        assert isinstance(new, ast.Name), node.id  # only locals are stored to, and they are renamed apart
        return ast.Name(new.id, node.ctx)
