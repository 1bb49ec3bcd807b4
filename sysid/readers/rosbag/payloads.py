"""Format-independent records of the bag readers: connections, raw payloads, errors.

`_Conn` is one connection (ROS1), channel (MCAP) or topic (db3); `_Payloads` holds the raw
messages of one connection as ``(k, length)`` byte matrices grouped by payload length.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from rosbags.interfaces import MessageDefinition

from sysid.errors import IngestError

FORMATS = ("bag1", "db3", "mcap")


class _Conn(NamedTuple):
    """One connection (ROS1), channel (MCAP) or topic (db3), format-independent."""

    topic: str
    msgtype: str
    msgdef: MessageDefinition
    callerid: str
    count: int
    key: Any  # format-specific handle


@dataclass
class _Payloads:
    """Raw messages of one connection: receive times in file order and bytes by length."""

    t_ns: np.ndarray  # (n,) int64
    # payload length -> (message indices (k,), bytes (k, length) uint8)
    groups: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t_ns)

    def message(self, index: int) -> bytes:
        for rows, mat in self.groups.values():
            hit = np.searchsorted(rows, index)
            if hit < len(rows) and rows[hit] == index:
                return mat[hit].tobytes()
        raise IndexError(index)  # pragma: no cover - indices come from t_ns


def _payloads_from_parts(
    t_parts: Sequence[np.ndarray], group_parts: Sequence[dict[int, list[np.ndarray]]]
) -> _Payloads:
    """Join per-chunk pieces: ``group_parts[i][length] = [local indices, bytes]``."""
    t_ns = np.concatenate(t_parts).astype(np.int64) if t_parts else np.empty(0, np.int64)
    base = np.cumsum([0, *[len(t) for t in t_parts]])
    collected: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    for offset, groups in zip(base, group_parts, strict=False):
        for length, (rows, mat) in groups.items():
            rows_list, mats = collected.setdefault(length, ([], []))
            rows_list.append(rows + offset)
            mats.append(mat)
    out = _Payloads(t_ns)
    for length, (rows_list, mats) in collected.items():
        rows = np.concatenate(rows_list)
        mat = mats[0] if len(mats) == 1 else np.concatenate(mats)
        order = np.argsort(rows, kind="stable")
        out.groups[length] = (rows[order], mat[order] if len(mats) > 1 else mat)
    return out


def _payloads_from_messages(messages: Iterable[tuple[int, bytes]]) -> _Payloads:
    """Fallback: a Python iterable of ``(receive time ns, raw bytes)``."""
    times: list[int] = []
    by_length: dict[int, tuple[list[int], list[bytes]]] = {}
    for index, (t_ns, raw) in enumerate(messages):
        times.append(t_ns)
        rows, chunks = by_length.setdefault(len(raw), ([], []))
        rows.append(index)
        chunks.append(bytes(raw))
    out = _Payloads(np.asarray(times, dtype=np.int64))
    for length, (rows, chunks) in by_length.items():
        mat = np.frombuffer(b"".join(chunks), dtype=np.uint8).reshape(len(rows), length)
        out.groups[length] = (np.asarray(rows, dtype=np.int64), mat)
    return out


def _gather_rows(
    src: np.ndarray, starts: np.ndarray, lengths: np.ndarray
) -> dict[int, list[np.ndarray]]:
    """Copy variable-length slices of `src` into one ``(k, length)`` matrix per length.

    A sliding-window view of `src` indexed by the start offsets copies each row in C without
    building a ``(k, length)`` index array.
    """
    groups: dict[int, list[np.ndarray]] = {}
    if len(starts) == 0:
        return groups
    uniques = np.unique(lengths)
    for length in uniques.tolist():
        rows = np.arange(len(starts)) if len(uniques) == 1 else np.flatnonzero(lengths == length)
        if length == 0:
            mat = np.zeros((len(rows), 0), dtype=np.uint8)
        else:
            mat = sliding_window_view(src, length)[starts[rows]]
        groups[length] = [rows, mat]
    return groups


def _u32_at(src: np.ndarray, positions: np.ndarray) -> np.ndarray:
    return sliding_window_view(src, 4)[positions].copy().view("<u4").ravel()


def _u64_at(src: np.ndarray, positions: np.ndarray) -> np.ndarray:
    return sliding_window_view(src, 8)[positions].copy().view("<u8").ravel()


# -- errors ----------------------------------------------------------------------------------


def _corrupt(path: Path, what: object, *, fmt: str) -> IngestError:
    if isinstance(what, IngestError):  # already said (a check inside a wider try): say it once
        return IngestError(str(what))
    hint = {
        "bag1": "if it was cut short, `rosbag reindex` may recover it",
        "mcap": "if it was cut short, `mcap recover` may recover it",
        "db3": "re-record it or check the copy (sqlite3 PRAGMA integrity_check)",
    }[fmt]
    return IngestError(f"{path}: bag is truncated or corrupt ({what}); {hint}")
