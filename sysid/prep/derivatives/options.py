"""Checks of method options: positive numbers and integers, scalar or per-channel values."""

from __future__ import annotations

from typing import Any

import numpy as np

from sysid.errors import SchemaError


def positive_float(value: Any, name: str, method: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{method}: option {name} must be a number, got {value!r}") from err
    if not np.isfinite(number) or number <= 0.0:
        raise SchemaError(f"{method}: option {name} must be positive and finite, got {value!r}")
    return number


def positive_int(value: Any, name: str, method: str) -> int:
    try:
        number = float(value)
    except (TypeError, ValueError) as err:
        raise SchemaError(f"{method}: option {name} must be an integer, got {value!r}") from err
    if not number.is_integer() or number < 1:
        raise SchemaError(f"{method}: option {name} must be a positive integer, got {value!r}")
    return int(number)


def per_channel(value: Any, n_channels: int, name: str, method: str) -> np.ndarray | None:
    """A scalar or per-channel option as a ``(n_channels,)`` array, or None to estimate."""
    if value is None:
        return None
    if isinstance(value, str) or np.ndim(value) == 0:
        return np.full(n_channels, positive_float(value, name, method))
    items = list(value)
    if len(items) != n_channels:
        raise SchemaError(
            f"{method}: option {name} has {len(items)} values for {n_channels} channels; "
            "give one value, one per channel, or None to estimate it from the data"
        )
    return np.array([positive_float(item, name, method) for item in items])
