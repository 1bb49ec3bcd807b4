"""The command line's two consoles: results on stdout, progress and errors on stderr."""

from __future__ import annotations

import sys

from rich.console import Console

__all__ = ["err", "out"]

out = Console(highlight=False, soft_wrap=True, width=None if sys.stdout.isatty() else 120)
err = Console(stderr=True, highlight=False, soft_wrap=True)
