"""The command line's two consoles: results on stdout, progress and errors on stderr."""

from __future__ import annotations

import os
import sys

from rich.console import Console

__all__ = ["err", "out"]

# Off a terminal (a log file, a pipe) 120 columns, unless COLUMNS says otherwise.
_WIDTH = None if sys.stdout.isatty() or os.environ.get("COLUMNS") else 120
out = Console(highlight=False, soft_wrap=True, width=_WIDTH)
err = Console(stderr=True, highlight=False, soft_wrap=True)
