"""Fold a structure's constants into the generated code, before numba sees it.

The generated modules test their structure constants (``MEASURED``, ``FUZZY``, the block bounds
``B_x``...) in conditions and offsets, and numba drops the branches they rule out, but only
after it has translated and analysed them, and it computes ``wk[2 * n + 2 : ...]`` at run time
from the constants each time.  :func:`fold` rewrites chosen functions of a module with every
such constant replaced by its value, integer arithmetic on constants done, and the branches
that a constant condition rules out removed; :func:`variant` does the same for a copy of a
function in which an argument is known to be ``None`` or not (``evaluate``'s ``mode``: the
fixed-step solvers pass none, the adaptive one always passes the guards' signs).

Only integers, booleans, ``None`` and tuples of them are folded; a float is never computed here,
so the numbers are the ones numba would compute.  Every other line of the module stays as it is.
"""

from __future__ import annotations

import ast
import copy
import operator

_BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.FloorDiv: operator.floordiv,
           ast.Mod: operator.mod}
_COMPARE = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
            ast.Gt: operator.gt, ast.GtE: operator.ge, ast.Is: operator.is_, ast.IsNot: operator.is_not}


def _foldable(value) -> bool:
    if isinstance(value, tuple):
        return all(_foldable(v) for v in value)
    return value is None or (isinstance(value, (int, bool)))


def module_constants(tree: ast.Module) -> dict:
    """The module-level names bound once to a foldable literal (``N_x = 3``, ``B_x = (0, 3)``)."""
    found, seen = {}, set()
    for node in tree.body:
        targets = node.targets if isinstance(node, ast.Assign) else []
        names = [t.id for t in targets if isinstance(t, ast.Name)]
        for name in names:
            if name in seen:
                found.pop(name, None)
            seen.add(name)
        if len(names) == 1 and len(targets) == 1:
            try:
                value = ast.literal_eval(node.value)
            except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
                continue
            if _foldable(value):
                found[names[0]] = value
    return found


def fold(source: str, functions: tuple[str, ...] | None = None, known: dict[str, dict] | None = None) -> str:
    """``source`` with ``functions`` (None: all its functions) folded; ``known[f]`` maps
    arguments of ``f`` to the facts known of them (``{"mode": None}``: it is None;
    ``{"mode": "not None"}``: it is not)."""
    tree = ast.parse(source)
    constants = module_constants(tree)
    lines = source.split("\n")
    edits = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and (functions is None or node.name in functions):
            start = min([node.lineno] + [d.lineno for d in node.decorator_list]) - 1
            _fold_function(node, constants, (known or {}).get(node.name, {}))
            edits.append((start, node.end_lineno, ast.unparse(node).split("\n")))
    for start, end, new in reversed(edits):
        lines[start:end] = new
    return "\n".join(lines)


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
    stored = {n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, (ast.Store, ast.Del))}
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
            if isinstance(value, ast.Constant) and _foldable(value.value):
                folder.values[stmt.targets[0].id] = value.value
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
                if isinstance(test, ast.Constant):
                    out.extend(self.statements(stmt.body if test.value else stmt.orelse))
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
                    if isinstance(stmt.test, ast.Constant) and not stmt.test.value:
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
            return ast.copy_location(ast.Constant(self.values[node.id]), node)
        return node

    def visit_BinOp(self, node):
        self.generic_visit(node)
        op = _BINARY.get(type(node.op))
        if op and _is_int(node.left) and _is_int(node.right) and not (
                isinstance(node.op, (ast.FloorDiv, ast.Mod)) and node.right.value == 0):
            return ast.copy_location(ast.Constant(op(node.left.value, node.right.value)), node)
        return node

    def visit_UnaryOp(self, node):
        self.generic_visit(node)
        if isinstance(node.operand, ast.Constant) and _foldable(node.operand.value):
            if isinstance(node.op, ast.Not):
                return ast.copy_location(ast.Constant(not node.operand.value), node)
            if isinstance(node.op, ast.USub) and _is_int(node.operand):
                return ast.copy_location(ast.Constant(-node.operand.value), node)
        return node

    def visit_Subscript(self, node):
        self.generic_visit(node)
        if (isinstance(node.value, ast.Constant) and isinstance(node.value.value, tuple) and _is_int(node.slice)
                and -len(node.value.value) <= node.slice.value < len(node.value.value)):
            return ast.copy_location(ast.Constant(node.value.value[node.slice.value]), node)
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if len(node.ops) == 1 and isinstance(node.ops[0], (ast.Is, ast.IsNot)) and isinstance(node.left, ast.Name) \
                and node.left.id in self.known and isinstance(node.comparators[0], ast.Constant) \
                and node.comparators[0].value is None:
            is_none = self.known[node.left.id] is None
            return ast.copy_location(ast.Constant(is_none == isinstance(node.ops[0], ast.Is)), node)
        if len(node.ops) == 1 and isinstance(node.left, ast.Constant) and isinstance(node.comparators[0], ast.Constant) \
                and _foldable(node.left.value) and _foldable(node.comparators[0].value):
            return ast.copy_location(ast.Constant(_COMPARE[type(node.ops[0])](node.left.value, node.comparators[0].value)), node)
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        values = list(node.values)
        stop = isinstance(node.op, ast.Or)  # the value that decides: True for or, False for and
        while len(values) > 1 and isinstance(values[0], ast.Constant) and _foldable(values[0].value):
            if bool(values[0].value) == stop:
                return values[0]
            values.pop(0)
        if len(values) == 1:
            return values[0]
        node.values = values
        return node

    def visit_IfExp(self, node):
        self.generic_visit(node)
        if isinstance(node.test, ast.Constant) and _foldable(node.test.value):
            return node.body if node.test.value else node.orelse
        return node


def _is_int(node) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool)
