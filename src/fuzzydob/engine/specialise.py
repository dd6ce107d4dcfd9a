"""Fold a structure's constants into the generated code, before numba sees it.

The generated modules test their structure constants (``MEASURED``, ``FUZZY``, the block bounds
``B_x``...) in conditions and offsets, and numba drops the branches they rule out, but only
after it has translated and analysed them, and it computes ``wk[2 * n + 2 : ...]`` at run time
from the constants each time.  :func:`fold` rewrites chosen functions of a module with every
such constant replaced by its value, integer arithmetic on constants done, and the branches
whose condition the constants decide removed (a constant after a run-time term of an ``and``
stays, for numba to prune); :func:`variant` does the same for a copy of a
function in which an argument is known to be ``None`` or not (``evaluate``'s ``mode``: the
exported C's variant has none, the solvers always pass the guards' signs).

Only integers, booleans, ``None`` and tuples of them are folded; a float is never computed here,
so the numbers are the ones numba would compute.  Every other line of the module stays as it is.
"""

from __future__ import annotations

import ast
import copy
import operator

from .inline import assigned, splice

_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.FloorDiv: operator.floordiv,
           ast.Mod: operator.mod}
_COMPARE = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
            ast.Gt: operator.gt, ast.GtE: operator.ge}


def _foldable(value) -> bool:
    if isinstance(value, tuple):
        return all(_foldable(v) for v in value)
    return value is None or (isinstance(value, (int, bool)))


def _bound(node) -> list[str]:
    """The names a module-level statement binds, however it binds them."""
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        return [(a.asname or a.name).split(".")[0] for a in node.names]
    if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
        return [node.name]
    return [n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, (ast.Store, ast.Del))]


def module_constants(tree: ast.Module) -> dict:
    """The module-level names bound exactly once, to a foldable literal (``N_x = 3``,
    ``B_x = (0, 3)``), and declared ``global`` by no function."""
    counts: dict[str, int] = {}
    for node in tree.body:
        for name in _bound(node):
            counts[name] = counts.get(name, 0) + 1
    declared = {name for n in ast.walk(tree) if isinstance(n, ast.Global) for name in n.names}
    found = {}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name)
                and counts[node.targets[0].id] == 1 and node.targets[0].id not in declared):
            try:
                value = ast.literal_eval(node.value)
            except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
                continue
            if _foldable(value):
                found[node.targets[0].id] = value
    return found


def _literal(value, like=None):
    """A node for ``value``: a negative number as ``-(n)``, which prints with the parentheses it
    needs (``(-3) ** 2``), where a constant ``-3`` would print as ``-3 ** 2``."""
    if isinstance(value, int) and not isinstance(value, bool) and value < 0:
        node = ast.UnaryOp(ast.USub(), ast.Constant(-value))
    else:
        node = ast.Constant(value)
    return ast.copy_location(node, like) if like is not None else node


def _value(node):
    """``(True, value)`` for a folded constant (see :func:`_literal`), else ``(False, None)``."""
    if isinstance(node, ast.Constant) and _foldable(node.value):
        return True, node.value
    if (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) and isinstance(node.operand, ast.Constant)
            and isinstance(node.operand.value, int) and not isinstance(node.operand.value, bool)):
        return True, -node.operand.value
    return False, None


def fold(source: str, functions: tuple[str, ...] | None = None, known: dict[str, dict] | None = None) -> str:
    """``source`` with ``functions`` (None: all its functions) folded; ``known[f]`` maps
    arguments of ``f`` to the facts known of them (``{"mode": None}``: it is None;
    ``{"mode": "not None"}``: it is not)."""
    tree = ast.parse(source)
    constants = module_constants(tree)
    changed = [node for node in tree.body if isinstance(node, ast.FunctionDef) and (functions is None or node.name in functions)]
    for node in changed:
        _fold_function(node, constants, (known or {}).get(node.name, {}))
    return splice(source, changed)


def variant(source: str, function: str, name: str, known: dict) -> str:
    """``source`` with a copy of ``function`` named ``name``, folded with the facts ``known`` of
    its arguments, added after it (the original is left as it is)."""
    tree = ast.parse(source)
    node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == function)
    copy_ = copy.deepcopy(node)
    copy_.name = name
    _fold_function(copy_, module_constants(tree), known)
    lines = source.split("\n")
    lines[node.end_lineno:node.end_lineno] = ["", ""] + ast.unparse(copy_).split("\n")
    return "\n".join(lines)


def _fold_function(node: ast.FunctionDef, constants: dict, known: dict) -> None:
    stored = assigned(node.body)
    args = {a.arg for a in node.args.args}
    values = {k: v for k, v in constants.items() if k not in stored and k not in args}
    # locals bound once, at the top of the function, to a constant expression (n = N_x)
    counts: dict[str, int] = {}
    for n in ast.walk(node):
        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
            counts[n.id] = counts.get(n.id, 0) + 1
    folder = _Folder(values, {k: v for k, v in known.items() if k in args and k not in stored})
    body = []
    for stmt in node.body:
        if (isinstance(stmt, ast.Assign) and len(stmt.targets) == 1 and isinstance(stmt.targets[0], ast.Name)
                and counts.get(stmt.targets[0].id) == 1 and stmt.targets[0].id not in args):
            value = folder.visit(stmt.value)
            known_, v = _value(value)
            if known_:
                folder.values[stmt.targets[0].id] = v
                continue
            stmt.value = value
            body.append(stmt)
            continue
        body.extend(folder.statements([stmt]))
    node.body = body or [ast.Pass()]


class _Folder(ast.NodeTransformer):
    def __init__(self, values: dict, known: dict):
        self.values, self.known = values, known

    def statements(self, body: list) -> list:
        out = []
        for stmt in body:
            if isinstance(stmt, ast.If):
                test = self.visit(stmt.test)
                known_, v = _value(test)
                if known_:
                    out.extend(self.statements(stmt.body if v else stmt.orelse))
                    continue
                stmt.test = test
                stmt.body = self.statements(stmt.body) or [ast.Pass()]
                stmt.orelse = self.statements(stmt.orelse)
                out.append(stmt)
            elif isinstance(stmt, (ast.For, ast.While)):
                if isinstance(stmt, ast.For):
                    stmt.iter = self.visit(stmt.iter)
                else:
                    stmt.test = self.visit(stmt.test)
                    known_, v = _value(stmt.test)
                    if known_ and not v:
                        out.extend(self.statements(stmt.orelse))
                        continue
                stmt.body = self.statements(stmt.body) or [ast.Pass()]
                stmt.orelse = self.statements(stmt.orelse)
                out.append(stmt)
            else:
                out.append(self.visit(stmt))
        return out

    def visit_Name(self, node):
        if isinstance(node.ctx, ast.Load) and node.id in self.values:
            return _literal(self.values[node.id], node)
        return node

    def visit_BinOp(self, node):
        self.generic_visit(node)
        op = _BINARY.get(type(node.op))
        (a, x), (b, y) = _value(node.left), _value(node.right)
        if op and a and b and _int(x) and _int(y) and not (isinstance(node.op, (ast.FloorDiv, ast.Mod)) and y == 0):
            return _literal(op(x, y), node)
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        known_, v = _value(node.operand)
        if known_:
            if isinstance(node.op, ast.Not):
                return _literal(not v, node)
            if isinstance(node.op, ast.USub) and _int(v):
                return _literal(-v, node)
        return node

    def visit_Subscript(self, node):
        self.generic_visit(node)
        (a, seq), (b, i) = _value(node.value), _value(node.slice)
        if a and b and isinstance(seq, tuple) and _int(i) and -len(seq) <= i < len(seq):
            return _literal(seq[i], node)
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if len(node.ops) == 1 and isinstance(node.ops[0], (ast.Is, ast.IsNot)) and isinstance(node.left, ast.Name) \
                and node.left.id in self.known and isinstance(node.comparators[0], ast.Constant) \
                and node.comparators[0].value is None:
            is_none = self.known[node.left.id] is None
            return ast.copy_location(ast.Constant(is_none == isinstance(node.ops[0], ast.Is)), node)
        (a, x), (b, y) = _value(node.left), _value(node.comparators[0])
        if len(node.ops) == 1 and a and b:
            if isinstance(node.ops[0], (ast.Is, ast.IsNot)) and (x is None or y is None):  # identity with None only
                return _literal((x is y) == isinstance(node.ops[0], ast.Is), node)
            op = _COMPARE.get(type(node.ops[0]))
            if op is not None and not isinstance(x, tuple) and not isinstance(y, tuple) and None not in (x, y):
                return _literal(op(x, y), node)
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        values = list(node.values)
        stop = isinstance(node.op, ast.Or)  # the value that decides: True for or, False for and
        while len(values) > 1 and _value(values[0])[0]:
            if bool(_value(values[0])[1]) == stop:
                return values[0]
            values.pop(0)
        if len(values) == 1:
            return values[0]
        node.values = values
        return node

    def visit_IfExp(self, node):
        self.generic_visit(node)
        known_, v = _value(node.test)
        if known_:
            return node.body if v else node.orelse
        return node


def _int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
