"""A SystemID flight's injected signal and settings: the ``sid_input`` column and the
metadata's ``system_id`` (ArduCopter's SIDD and SIDS messages, `sysid.readers.dataflash`).

ArduCopter logs SIDD only while its SystemID mode runs, so the signal is padded with zeros
over the rest of the log (no injection there) before alignment, which would otherwise cut
the dataset to the mode's span. The axis comes from SIDS ``Ax`` (ArduCopter's ``SID_AXIS``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sysid.readers.mapping import MappedLog

SID_GROUP = "extra.sid_input"
# ArduCopter's SID_AXIS (ArduCopter/mode_systemid.cpp, ArduPilot commit
# 00f3ec237e2db3f269db47af51b47d85eddb4419): value -> (axis, injection, unit of the samples).
SID_AXES: dict[int, tuple[str, str, str]] = {
    1: ("roll", "angle", "deg"), 2: ("pitch", "angle", "deg"), 3: ("yaw", "angle_rate", "deg/s"),
    4: ("roll", "angle_recover", "deg"), 5: ("pitch", "angle_recover", "deg"),
    6: ("yaw", "angle_rate_recover", "deg/s"),
    7: ("roll", "rate", "deg/s"), 8: ("pitch", "rate", "deg/s"), 9: ("yaw", "rate", "deg/s"),
    10: ("roll", "mixer", "mixer"), 11: ("pitch", "mixer", "mixer"),
    12: ("yaw", "mixer", "mixer"), 13: ("thrust", "mixer_thrust", "throttle"),
}  # fmt: skip


def pad_injection(mapped: MappedLog) -> MappedLog:
    """`mapped` with the injected signal (if any) read as 0 outside its logged span.

    Parameters
    ----------
    mapped
        A mapped log; its ``extra.sid_input`` signal, if present, is padded at its own median
        step to the span of the other signals.
    """
    signals = list(mapped.signals)
    k = next((i for i, s in enumerate(signals) if s.group == SID_GROUP and len(s.t_ns) > 1), None)
    others = [s for s in signals if s.group != SID_GROUP and len(s.t_ns)]
    if k is None or not others:
        return mapped
    sid = signals[k]
    step = int(np.median(np.diff(sid.t_ns)))
    lo = min(int(s.t_ns[0]) for s in others)
    hi = max(int(s.t_ns[-1]) for s in others)
    before = np.arange(int(sid.t_ns[0]) - step, lo - step, -step, dtype=np.int64)[::-1]
    after = np.arange(int(sid.t_ns[-1]) + step, hi + step, step, dtype=np.int64)
    width = sid.values.shape[1]
    signals[k] = dataclasses.replace(
        sid,
        t_ns=np.concatenate([before, sid.t_ns, after]),
        values=np.vstack(
            [np.zeros((len(before), width)), sid.values, np.zeros((len(after), width))]
        ),
    )
    origin = min(lo, int(sid.t_ns[0]))
    note = (
        f"{sid.stream} (sid_input): the injected signal is logged "
        f"{(sid.t_ns[0] - origin) * 1e-9:.2f}-{(sid.t_ns[-1] - origin) * 1e-9:.2f} s only "
        "(while the SystemID mode ran); read as 0 outside"
    )
    return dataclasses.replace(mapped, signals=signals, warnings=[*mapped.warnings, note])


def system_id_meta(
    settings: Sequence[Mapping[str, float]] | None, origin_ns: int, span_s: tuple[float, float]
) -> dict[str, Any] | None:
    """The metadata's ``system_id`` of the SIDS record that starts inside or before a dataset.

    Parameters
    ----------
    settings
        The reader's ``info["system_id"]``: SIDS records as dicts with ``t_ns``.
    origin_ns
        The alignment's origin (the dataset's ``t = 0``).
    span_s
        The dataset's first and last ``t`` (s).
    """
    if not settings:
        return None
    starts = [((float(r["t_ns"]) - origin_ns) * 1e-9, r) for r in settings]
    before = [(t, r) for t, r in starts if t <= span_s[1]]
    start_s, record = before[-1] if before else starts[0]
    axis, injection, unit = SID_AXES.get(int(record.get("Ax", 0)), ("other", "", ""))
    return {
        "axis": axis,
        "ardupilot_axis": int(record.get("Ax", 0)),
        "injection": injection,
        "band_hz": [record.get("FSt"), record.get("FSp")],
        "magnitude": record.get("Mag"),
        "unit": unit,
        "record_s": record.get("TR"),
        "fade_in_s": record.get("TFin"),
        "fade_out_s": record.get("TFout"),
        "const_freq_s": record.get("TC"),
        "delay_s": None,  # ArduCopter's 1 s SYSTEM_ID_DELAY is not logged
        "start_s": start_s,
        "source": "SIDS",
    }
