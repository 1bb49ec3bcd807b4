"""A benchmark run as ``python bench/NAME.py`` puts bench/ first on the path, so a script named
like an installed module (``control.py`` and python-control, say) hides that module from every
sibling benchmark that imports sysid."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench"


def test_no_benchmark_is_named_like_an_importable_module(tmp_path) -> None:
    scripts = sorted(p.stem for p in BENCH.glob("*.py"))
    assert "accuracy" in scripts, f"no benchmarks found in {BENCH}"
    # a fresh interpreter outside the checkout: the path a user's installed packages give
    probe = (
        "import importlib.util, json, sys; "
        "print(json.dumps([n for n in sys.argv[1:] if importlib.util.find_spec(n)]))"
    )
    found = subprocess.run(
        [sys.executable, "-P", "-c", probe, *scripts],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    shadowing = json.loads(found.stdout)
    assert not shadowing, f"rename bench/{shadowing[0]}.py: it hides the module {shadowing[0]!r}"
