"""The package's layers import one way only, and its files stay a size a newcomer can hold.

An `ast` scan of every module under ``sysid/``: relative imports and imports inside functions
count (a deferred import is still a dependency); ``if TYPE_CHECKING:`` blocks do not.
ARCHITECTURE.md draws the layers.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "sysid"

# Bottom to top. A unit may import units of a lower rank, or of its own rank when the two are
# siblings that do not know each other (an import between them still fails the cycle check).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors",),
    ("atomic", "tomlfile", "progress"),
    ("frames",),
    ("rigid_body", "input_lag", "vehicles"),
    ("dataset_meta",),
    ("dataset",),
    ("readers",),
    ("prep",),
    ("ingest",),
    ("sim", "models"),
    ("trajopt",),
    ("validate",),
    ("control",),
    ("fit",),
    ("report",),
    ("batch",),
    ("cli",),
)
RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}
MAX_LINES = 800


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for n in ast.walk(node))
    return skipped


def _imported_modules(path: Path) -> set[str]:
    """Every ``sysid`` module that ``path`` imports, relative imports resolved."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    skipped = _type_checking_nodes(tree)
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            found.add(module)
            # ``from sysid import report`` imports the subpackage, not a name.
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return {m for m in found if m == "sysid" or m.startswith("sysid.")}


def _unit(module: str) -> str | None:
    """The layer unit of a module: its top-level module or subpackage under ``sysid``."""
    parts = module.split(".")
    if len(parts) < 2:
        return None  # the facade, sysid/__init__.py
    candidate = PACKAGE / parts[1]
    if candidate.is_dir() or candidate.with_suffix(".py").is_file():
        return parts[1]
    return None  # a name imported from the facade (``from sysid import __version__``)


def _unit_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        source = _unit(_module_name(path))
        if source is None:
            continue
        for module in _imported_modules(path):
            target = _unit(module)
            if target is not None and target != source:
                graph[source].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    cycles, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt, [*stack, nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


def test_every_unit_of_the_package_has_a_layer():
    graph = _unit_graph()
    units = set(graph) | {t for targets in graph.values() for t in targets}
    missing = sorted(units - set(RANK))
    assert not missing, f"give {missing} a layer in LAYERS and in ARCHITECTURE.md"


def test_no_import_cycle_between_units_of_the_package():
    assert _cycles(_unit_graph()) == []


def test_units_import_only_lower_layers():
    upward = sorted(
        f"{source} imports {target}"
        for source, targets in _unit_graph().items()
        for target in targets
        if RANK.get(target, -1) > RANK.get(source, -1)
        or (RANK.get(target) == RANK.get(source) and target != source)
    )
    assert upward == []


def test_readers_know_nothing_of_preparation_or_models():
    graph = _unit_graph()
    assert not graph["readers"] & {"prep", "ingest", "models", "fit", "validate", "report"}


def test_the_report_does_not_import_fitting():
    assert "fit" not in _unit_graph()["report"]


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")), ids=lambda p: p.name)
def test_no_source_file_is_over_800_lines(path: Path):
    lines = len(path.read_text().splitlines())
    assert lines <= MAX_LINES, f"{path.relative_to(PACKAGE.parent)} has {lines} lines"


def test_the_import_scan_resolves_relative_and_deferred_imports(tmp_path: Path):
    # A self-check of the scanner on the package's own files: the deferred import of the
    # orchestrator in the simulator's fixtures module must be seen.
    imported = _imported_modules(PACKAGE / "sim" / "fixtures.py")
    assert any(m.startswith("sysid.ingest") for m in imported)
