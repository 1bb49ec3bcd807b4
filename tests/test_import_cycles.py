"""No import cycle among the modules of `sysid.models`, `sysid.trajopt` and `sysid.control`.

Stricter than `tests/test_layers.py`: every ``sysid`` import counts (top level, inside
functions, inside ``if TYPE_CHECKING:``; relative ones resolved), and ``from pkg import name``
counts as an import of the submodule that defines `name` when ``pkg/__init__.py`` re-exports
it, besides the package itself. So a submodule importing a name from its own package's
``__init__``, which re-exports that submodule's siblings, is a cycle too: submodules import
from their siblings directly.

Run as a script (``python tests/test_import_cycles.py``) it prints the cycles it finds.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sysid.models", "sysid.trajopt", "sysid.control")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    """Every module of `sysid`, by dotted name (the targets of imports)."""
    return {_module_name(p): p for p in (ROOT / "sysid").rglob("*.py")}


def _is_package(name: str, modules: dict[str, Path]) -> bool:
    return modules[name].name == "__init__.py"


def _resolve(node: ast.ImportFrom, module: str, modules: dict[str, Path]) -> str:
    """The absolute module of a ``from X import ...``."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    if not _is_package(module, modules):
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _defining_module(package: str, name: str, modules: dict[str, Path], seen: set[str]) -> str:
    """The submodule that defines `name` re-exported by `package`'s ``__init__``, or the
    package itself (followed through chains of re-exports)."""
    if f"{package}.{name}" in modules:
        return f"{package}.{name}"
    if package in seen or package not in modules or not _is_package(package, modules):
        return package
    seen.add(package)
    tree = ast.parse(modules[package].read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            source = _resolve(node, package, modules)
            for alias in node.names:
                if (alias.asname or alias.name) == name and source in modules:
                    return _defining_module(source, alias.name, modules, seen)
    return package


def _imports(module: str, modules: dict[str, Path]) -> set[str]:
    """Every `sysid` module that `module` imports, wherever the import statement is."""
    tree = ast.parse(modules[module].read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name in modules:
                    out.add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            source = _resolve(node, module, modules)
            if source not in modules:
                continue
            out.add(source)
            for alias in node.names:
                out.add(_defining_module(source, alias.name, modules, set()))
    out.discard(module)
    return out


def _in_scope(module: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in PACKAGES)


def import_cycles() -> list[list[str]]:
    """The import cycles among the modules of `PACKAGES` (each a list of modules, first
    repeated at the end)."""
    modules = _modules()
    graph = {m: {t for t in _imports(m, modules) if _in_scope(t)} for m in modules if _in_scope(m)}
    cycles: list[list[str]] = []
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t) :] + [t])
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return cycles


def test_models_trajopt_and_control_have_no_import_cycle() -> None:
    cycles = import_cycles()
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


if __name__ == "__main__":
    found = import_cycles()
    for c in found:
        print(" -> ".join(c))
    print(f"{len(found)} cycle(s) among {', '.join(PACKAGES)}")
    sys.exit(1 if found else 0)
