"""The house: every module's imports, read from its source (``ast``, imports inside functions
included), against the layers of docs/architecture.md. A cycle fails, an import of the package's
face (``fuzzydob/__init__.py``) from inside fails, and so do more than three imports from a lower
layer to a higher one. Imports under ``if TYPE_CHECKING:`` are annotations, never executed: they
are not imports here."""

from __future__ import annotations

import ast
from pathlib import Path

import fuzzydob

ROOT = Path(fuzzydob.__file__).parent

#: Bottom first: a module may import from its own layer and the layers below it.
LAYERS = (
    ("base", ("_version", "layout", "system")),
    ("engine", ("engine",)),
    ("authoring", ("authoring",)),
    ("loop", ("closed_loop", "result", "metrics", "simulate", "discrete", "paper")),
    ("io", ("io",)),
    ("report", ("report",)),
    ("analyses", ("studies", "tuning", "theory", "export")),
    ("front", ("front",)),
)
#: Imports from a lower layer to a higher one that are allowed, each with why (at most three).
UPWARD = {
    ("fuzzydob.result", "fuzzydob.report.plotting"): "Result.plot(), imported when called so that importing "
                                                     "fuzzydob does not import matplotlib",
}
MAX_UPWARD = 3


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        if "__pycache__" in path.parts or path.name.startswith("_") and path.name.endswith("_template.py"):
            continue
        parts = ("fuzzydob", *path.relative_to(ROOT).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


MODULES = _modules()


def _type_checking_blocks(tree) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:``."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            skip |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return skip


def imports(module: str) -> dict[str, str]:
    """``{imported module: what the line imports}`` of ``module``, within the package."""
    path = MODULES[module]
    tree = ast.parse(path.read_text())
    skip = _type_checking_blocks(tree)
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = {}
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "fuzzydob":
                    out[a.name] = a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "fuzzydob":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out[sub if sub in MODULES else target] = f"from {target} import {a.name}"
    out.pop(module, None)
    return out


def layer(module: str) -> int:
    top = module.split(".")[1] if module.count(".") else ""
    for i, (_, names) in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{module}: in no layer of LAYERS (add it, and to docs/architecture.md)")


def test_every_module_has_a_layer():
    for module in MODULES:
        if module != "fuzzydob":
            layer(module)


def test_no_module_imports_the_package_face():
    offenders = [f"{m}: {line}" for m in MODULES if m != "fuzzydob"
                 for target, line in imports(m).items() if target == "fuzzydob"]
    assert offenders == []


def test_no_import_cycle():
    graph = {m: [t for t in imports(m) if t in MODULES and t != "fuzzydob"] for m in MODULES if m != "fuzzydob"}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in graph.get(m, ()):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_imports_go_down_the_layers():
    upward = sorted((m, t) for m in MODULES if m != "fuzzydob" for t in imports(m)
                    if t in MODULES and t != "fuzzydob" and layer(t) > layer(m))
    assert len(upward) <= MAX_UPWARD, upward
    assert [u for u in upward if u not in UPWARD] == []


def test_the_reader_sees_lazy_imports_and_skips_annotations():
    # a check of the checker: Result.plot's import is inside a method; metrics' of Result is an annotation
    assert "fuzzydob.report.plotting" in imports("fuzzydob.result")
    assert "fuzzydob.result" not in imports("fuzzydob.metrics")
    assert "fuzzydob.io.config" in imports("fuzzydob.studies.spec")


def test_every_slot_of_a_loop_with_an_interface_names_an_abstract_class():
    import inspect

    from fuzzydob.closed_loop import INTERFACES

    from fuzzydob.system.base import AbstractController

    assert INTERFACES["controller"] is AbstractController
    for slot in ("plant", "disturbance", "observer", "controller", "reference"):
        assert inspect.isabstract(INTERFACES[slot]), slot
