"""The package's shape: no import cycle, no class reaching into another's private parts.

Both checks read the source (every ``import`` anywhere in a module, inside functions too),
so a cycle hidden by an import inside a function is found as well as a top-level one.
"""
from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "limbkin"


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, ast.Module]:
    return {_module_name(p): ast.parse(p.read_text(), str(p)) for p in SRC.rglob("*.py")}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    if not is_package:
        base = base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """module -> the limbkin modules it imports (anywhere in its body)."""
    mods = _modules()
    packages = {_module_name(p) for p in SRC.rglob("__init__.py")}
    graph = {m: set() for m in mods}
    for m, tree in mods.items():
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(m, m in packages, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                           for a in node.names]
            for t in targets:
                while t and t not in mods:      # a name inside a module: the module
                    t = t.rpartition(".")[0]
                if t.startswith("limbkin") and t != m:
                    graph[m].add(t)
    return graph


def _cycle(graph):
    """One import cycle (a list of modules), or None."""
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            # a package importing its own submodules (re-exports) is not a cycle through it
            if n.startswith(m + "."):
                continue
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_cycle():
    """No module imports (directly or through others) a module that imports it back,
    counting the imports inside functions; packages' re-exports of their own submodules
    aside."""
    graph = import_graph()
    assert "limbkin.estimators.rbpf" in graph and graph["limbkin.estimators.rbpf"]
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_cycle_detector_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def private_reaches():
    """(module, line, text) of every access to a private name (``_x``, not dunder) through
    anything but ``self`` / ``cls``, and every import of a private name from another module."""
    out = []
    for m, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                    and not node.attr.startswith("__"):
                if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                    out.append((m, node.lineno, ast.unparse(node)))
            elif isinstance(node, ast.ImportFrom):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__") and node.module:
                        out.append((m, node.lineno, f"from {node.module} import {a.name}"))
    return out


def test_no_cross_class_private_access():
    """Objects talk through public methods and attributes: no ``other._x`` and no import
    of another module's ``_x``."""
    bad = private_reaches()
    assert not bad, "\n".join(f"{m}:{line}: {text}" for m, line, text in bad)
