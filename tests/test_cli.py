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


def test_the_app_module_stays_small():
    path = Path(__file__).resolve().parents[1] / "sysid" / "cli" / "__init__.py"
    assert len(path.read_text().splitlines()) <= 200


def test_ingest_to_a_file_that_is_not_parquet_is_bad_usage_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "x.csv"
    code = main(["ingest", str(FIXTURES / "circle.csv"), "-o", str(out)])
    assert code == 2
    assert "x.parquet" in capsys.readouterr().err
    assert not out.exists()
