"""The package's layers import one way only, no module imports itself back, and files stay small.

An `ast` scan of every module under ``sysid/``. Every import counts: relative ones, those inside
functions (a deferred import is still a dependency), both branches of an ``if TYPE_CHECKING:``
block, and names taken from a package (``from sysid import FlightDataset``, ``from sysid.models
import GreyBox``), which are followed through the package's re-exports to the module that defines
them. The layer table is read from ARCHITECTURE.md, the one place it is written down.
"""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sysid"
MAX_LINES = 800
_LAYER_ROW = re.compile(r"^\|\s*(\d+)\s*\|([^|]*)\|")


def layers_from_architecture(text: str) -> dict[str, int]:
    """The rank of each unit, from the ``| rank | units | what they hold |`` table."""
    rank: dict[str, int] = {}
    for line in text.splitlines():
        match = _LAYER_ROW.match(line)
        if match:
            for unit in re.findall(r"`([a-z_]+)`", match.group(2)):
                rank[unit] = int(match.group(1))
    return rank


RANK = layers_from_architecture((ROOT / "ARCHITECTURE.md").read_text())


class ImportScan:
    """The module graph of a package tree whose top package is ``root``'s name."""

    def __init__(self, root: Path):
        self.root = root
        self._trees: dict[Path, ast.Module] = {}
        self._defining: dict[tuple[str, str], str] = {}

    def module_name(self, path: Path) -> str:
        parts = path.relative_to(self.root.parent).with_suffix("").parts
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    def module_path(self, module: str) -> Path | None:
        base = self.root.parent.joinpath(*module.split("."))
        if (base / "__init__.py").is_file():
            return base / "__init__.py"
        if base.with_suffix(".py").is_file():
            return base.with_suffix(".py")
        return None

    def tree(self, path: Path) -> ast.Module:
        if path not in self._trees:
            self._trees[path] = ast.parse(path.read_text(), filename=str(path))
        return self._trees[path]

    def defining_module(self, package: str, name: str) -> str:
        """Where ``from package import name`` really comes from: a submodule of that name,
        else the module the package's ``__init__`` re-exports it from (followed down), else
        the package itself."""
        key = (package, name)
        if key not in self._defining:
            self._defining[key] = self._find_definition(package, name)
        return self._defining[key]

    def _find_definition(self, package: str, name: str) -> str:
        if self.module_path(f"{package}.{name}") is not None:
            return f"{package}.{name}"
        path = self.module_path(package)
        if path is None or path.name != "__init__.py":
            return package
        for node in ast.walk(self.tree(path)):
            if not isinstance(node, ast.ImportFrom):
                continue
            for alias in node.names:
                source = _from_module(node, package)
                if (alias.asname or alias.name) == name and source != package:
                    if self.module_path(source) is not None:
                        return self.defining_module(source, alias.name)
        return package

    def imported_modules(self, path: Path) -> set[str]:
        """Every module of the tree that ``path`` imports, from anywhere in the file.

        ``from pkg import name`` counts twice, the package (its ``__init__`` must have run to
        define the name) and the module that defines ``name``; ``from pkg import submodule``
        counts as ``import pkg.submodule``: only the submodule, as a parent package is never
        an import of its own.
        """
        top = self.root.name
        name = self.module_name(path)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(self.tree(path)):
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                module = _from_module(node, package)
                if not (module == top or module.startswith(top + ".")):
                    continue
                for alias in node.names:
                    if self.module_path(f"{module}.{alias.name}") is not None:
                        found.add(f"{module}.{alias.name}")  # a submodule, as ``import a.b``
                    else:
                        found.update({module, self.defining_module(module, alias.name)})
        return {m for m in found if self.module_path(m) is not None}

    def graph(self) -> dict[str, frozenset[str]]:
        graph = {}
        for path in sorted(self.root.rglob("*.py")):
            name = self.module_name(path)
            graph[name] = frozenset(m for m in self.imported_modules(path) if m != name)
        return graph


def _from_module(node: ast.ImportFrom, package: str) -> str:
    if not node.level:
        return node.module or ""
    parts = package.split(".")
    base = parts[: len(parts) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _unit(module: str) -> str | None:
    """The layer unit of a module: its top-level module or subpackage under ``sysid``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None  # None: the facade, sysid/__init__.py


@cache
def module_graph() -> dict[str, frozenset[str]]:
    return ImportScan(PACKAGE).graph()


def cycles(graph: dict[str, frozenset[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return found


def _unit_edges() -> set[tuple[str, str]]:
    edges = set()
    for source, targets in module_graph().items():
        for target in targets:
            a, b = _unit(source), _unit(target)
            if a is not None and b is not None and a != b:
                edges.add((a, b))
    return edges


def test_the_layer_table_is_read_from_architecture_md():
    assert RANK["errors"] == 0
    assert RANK["cli"] == max(RANK.values())
    assert RANK["sim"] == RANK["models"]  # siblings on one row


def test_every_unit_of_the_package_has_a_layer():
    units = {_unit(m) for m in module_graph()} - {None}
    missing = sorted(units - set(RANK))
    assert not missing, f"give {missing} a row in ARCHITECTURE.md's layer table"


def test_no_module_imports_itself_back():
    assert cycles(module_graph()) == []


def test_units_import_only_lower_layers():
    upward = sorted(
        f"{a} imports {b}" for a, b in _unit_edges() if RANK.get(b, -1) >= RANK.get(a, -1)
    )
    assert upward == []


def test_readers_know_nothing_of_preparation_or_models():
    upward = {b for a, b in _unit_edges() if a == "readers"}
    assert not upward & {"prep", "ingest", "models", "fit", "validate", "report"}


def test_the_report_does_not_import_fitting():
    assert ("report", "fit") not in _unit_edges()


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: p.name)
def test_no_source_file_is_over_800_lines(path: Path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.relative_to(PACKAGE.parent)} has {lines} lines"


# -- the scanner's own checks, on small packages written for them -------------------------


def _scan(tmp_path: Path, files: dict[str, str]) -> dict[str, frozenset[str]]:
    root = tmp_path / "sysid"
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return ImportScan(root).graph()


def test_the_scan_sees_both_branches_of_type_checking_and_deferred_imports(tmp_path):
    graph = _scan(
        tmp_path,
        {
            "__init__.py": "",
            "a.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from sysid.b import B\nelse:\n    from sysid import c\n"
                "def f():\n    from . import d\n"
            ),
            "b.py": "B = 1\n",
            "c.py": "",
            "d.py": "",
        },
    )
    assert {"sysid.b", "sysid.c", "sysid.d"} <= graph["sysid.a"]


def test_the_scan_follows_names_through_a_facade_and_finds_the_cycle(tmp_path):
    graph = _scan(
        tmp_path,
        {
            "__init__.py": "",
            "pkg/__init__.py": "from sysid.pkg.inner import Thing\n",
            "pkg/inner.py": "from sysid.other import helper\nclass Thing: ...\n",
            "other.py": "from sysid.pkg import Thing\ndef helper(): ...\n",
        },
    )
    assert "sysid.pkg.inner" in graph["sysid.other"]
    assert ["sysid.other", "sysid.pkg", "sysid.pkg.inner"] in cycles(graph)


def test_the_layer_table_parser_reads_ranks_and_sibling_units():
    text = "| rank | units | what |\n|---|---|---|\n| 0 | `errors` | e |\n"
    text += "| 9 | `sim`, `models` | x |\n"
    assert layers_from_architecture(text) == {"errors": 0, "sim": 9, "models": 9}
