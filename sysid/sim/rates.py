"""Message rates of the simulator's log writers: which rows of a dataset each message takes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sysid.errors import SchemaError

__all__ = ["apply_rates", "select_rows"]


def select_rows(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Rows at `rate_hz`: the first sample at or after each tick (every row when slower).

    Parameters
    ----------
    t_s
        The dataset's times (s), increasing.
    rate_hz
        The message's rate (Hz).
    """
    ticks = np.arange(t_s[0], t_s[-1] + 1e-12, 1.0 / rate_hz)
    return np.unique(np.clip(np.searchsorted(t_s, ticks - 1e-9), 0, len(t_s) - 1))


def apply_rates(
    messages: Sequence[Any], rates_hz: Mapping[str, float] | None, t_s: np.ndarray
) -> None:
    """Set ``index`` (the rows written) of each message named in `rates_hz`.

    Parameters
    ----------
    messages
        The writer's messages, each with a ``name`` and an ``index`` of rows.
    rates_hz
        Message name -> rate (Hz); None or empty keeps every message's rows.
    t_s
        The dataset's times (s).

    Raises
    ------
    SchemaError
        `rates_hz` names a message not written, or a rate that is not positive.
    """
    names = [m.name for m in messages]
    for name, rate in (rates_hz or {}).items():
        if name not in names:
            raise SchemaError(
                f"rates_hz names {name!r}, which is not written for this dataset; use one of "
                f"{', '.join(names)}"
            )
        if not rate > 0:
            raise SchemaError(f"rates_hz[{name!r}] = {rate!r}: a rate must be positive (Hz)")
        next(m for m in messages if m.name == name).index = select_rows(t_s, float(rate))
