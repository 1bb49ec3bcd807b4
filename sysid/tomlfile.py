"""Reading the project's TOML files (profiles, vehicles, splits, pipelines) with one error form."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from sysid.errors import SysidError


def read_toml(path: Path, error: type[SysidError], what: str) -> dict[str, Any]:
    """The parsed contents of `path`; `error` names the file as ``"{what} {path}"``."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise error(f"{what} {path} is not valid TOML: {err}") from err
