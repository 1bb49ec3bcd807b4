"""`sysid --help` stays fast: importing the command line loads none of the heavy modules.

Not timed (speed is measured in bench/cli_startup.py): a fresh interpreter imports `sysid.cli`
and lists what it loaded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import REPO

HEAVY = ("numpy", "pandas", "scipy", "torch", "pyarrow")


def loaded_after(code: str) -> set[str]:
    """The top-level modules a fresh interpreter holds after running `code`."""
    script = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True
    )
    return {name.split(".")[0] for name in json.loads(done.stdout.splitlines()[-1])}


def test_importing_the_command_line_loads_no_numpy_pandas_scipy_or_torch():
    assert loaded_after("import sysid.cli") & set(HEAVY) == set()


def test_the_package_still_gives_its_dataset_names_on_first_use():
    assert "pandas" in loaded_after("from sysid import FlightDataset")
    import sysid

    assert sysid.FlightDataset.__module__ == "sysid.dataset"
    assert {"FlightDataset", "read_datasets", "write_datasets"} <= set(dir(sysid))


def test_help_and_bad_usage_run_without_loading_heavy_modules():
    # the whole command: parse, render the help or the usage error, exit
    for argv in (["--help"], ["fit", "--help"], ["fit", "--bogus"], ["control", "m", "-o", "c.json",
                 "--horizon-steps", "1"]):  # fmt: skip
        code = f"import sys\nfrom sysid.cli import main\nsys.argv[1:] = {argv!r}\nmain()"
        assert loaded_after(code) & set(HEAVY) == set(), argv


def test_a_command_loads_blas_on_one_thread():
    code = (
        "import os, sys\nos.environ.pop('OPENBLAS_NUM_THREADS', None)\n"
        "import sysid.cli\nfrom sysid.cli import main\nmain(['--help'])\n"
        "import numpy\nfrom threadpoolctl import threadpool_info\n"
        "assert {i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'} == {1}"
    )
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    subprocess.run([sys.executable, "-c", code], env={**env, "PYTHONPATH": str(REPO)},
                   check=True, capture_output=True)  # fmt: skip
