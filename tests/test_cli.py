"""The command line: options become typed arguments; bad usage exits 2 and names the option."""

from __future__ import annotations

from pathlib import Path

from conftest import FIXTURES

from sysid.cli import main
from sysid.dataset import read_datasets


def test_ingest_tags_each_flight_with_its_conditions(tmp_path: Path):
    out = tmp_path / "circle.parquet"
    args = ["ingest", str(FIXTURES / "circle.csv"), "-o", str(out), "--deriv", "fd"]
    assert main([*args, "--tag", "wind_m_s=4.2", "--tag", "condition=calm"]) == 0
    (ds,) = read_datasets(out)
    assert ds.meta.tags == {"wind_m_s": "4.2", "condition": "calm"}
    assert ds.meta.condition == "calm"


def test_a_flight_without_a_condition_tag_is_its_own_condition(tmp_path: Path):
    out = tmp_path / "circle.parquet"
    assert main(["ingest", str(FIXTURES / "circle.csv"), "-o", str(out), "--deriv", "fd"]) == 0
    (ds,) = read_datasets(out)
    assert ds.meta.tags == {} and ds.meta.condition == "circle"


def test_a_tag_without_a_value_is_bad_usage(tmp_path: Path, capsys):
    out = tmp_path / "x.parquet"
    code = main(["ingest", str(FIXTURES / "circle.csv"), "-o", str(out), "--tag", "calm"])
    assert code == 2
    assert "--tag" in capsys.readouterr().err
    assert not out.exists()


def test_the_validate_window_budget_default_is_the_library_default():
    import inspect

    from sysid.cli.validate import validate
    from sysid.validate.scp import DEFAULT_MAX_WINDOWS

    assert inspect.signature(validate).parameters["max_windows"].default == DEFAULT_MAX_WINDOWS


def _cli_imports() -> dict[str, set[str]]:
    """Each module of ``sysid/cli`` -> the ``sysid.cli`` modules it imports (any import, in a
    function or not; ``from sysid.cli import x`` is the module ``x`` where there is one)."""
    import ast

    folder = Path(__file__).resolve().parents[1] / "sysid" / "cli"
    graph: dict[str, set[str]] = {}
    for path in folder.glob("*.py"):
        name = "sysid.cli" if path.stem == "__init__" else f"sysid.cli.{path.stem}"
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names if a.name.startswith("sysid.cli")}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sysid.cli"):
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    found.add(sub if (folder / f"{alias.name}.py").is_file() else node.module)
        graph[name] = found - {name}
    return graph


def test_no_command_module_imports_the_cli_package_or_a_module_that_imports_it_back():
    graph = _cli_imports()
    assert not [m for m, found in graph.items() if m != "sysid.cli" and "sysid.cli" in found]

    def reaches(start: str, target: str, seen: set[str]) -> bool:
        for nxt in graph.get(start, ()):
            if nxt == target or (nxt not in seen and reaches(nxt, target, seen | {nxt})):
                return True
        return False

    assert [m for m in graph if reaches(m, m, set())] == []


def test_the_app_module_stays_small():
    path = Path(__file__).resolve().parents[1] / "sysid" / "cli" / "__init__.py"
    assert len(path.read_text().splitlines()) <= 200
