"""Defects of real logs, written on purpose into simulated ones, for the ingest tests.

Real logs that nobody here shaped carry a few kinds of junk that ingest must survive
(ARCHITECTURE.md, "Errors": a recoverable defect is a warning, not an error):

``junk-tail``
    At the end of the log: the last `TAIL_QUATERNIONS` attitude quaternions (and attitude
    setpoints, for ``attitude_thrust``) scaled to norm `Defects.tail_norm` (0.985: a controller
    switching off), ``x`` NaN at sample ``n - 10`` and ``wx`` inf at ``n - 15``, and the stamp of
    sample ``n - 20`` equal to the one before (a repeated time stamp). Every stream then carries
    every dataset sample (the writers' realistic per-topic rates would pick ticks that may skip
    the junk).
``zero-imu-acc``
    The IMU's linear acceleration left at zero in every sample (``acc_x..acc_z = 0``), as
    mavros bags with a ``sensor_msgs/Imu`` whose ``linear_acceleration`` is never filled.
``ground-strike``
    Not written into the samples but flown: the flight ends in a dive into the ground at
    flight thrust and a bounce before the motors stop (`sysid.sim.SimConfig.ground_strike`),
    as hard landings and crashes at the end of aggressive runs do.
PWM range (``pwm_range_us``)
    mavros bags only: ``/mavros/rc/out`` holds commands that span exactly this PWM range
    (``(780, 1390)``: the flight's lowest command, motors idle, at 780 and its highest at
    1390), instead of the nominal 1000-2000 that the mavros profile declares.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import SysidError

__all__ = ["DEFECT_NAMES", "Defects", "inject_defects", "parse_pwm_range", "writer_pwm_range"]

DEFECT_NAMES = ("junk-tail", "zero-imu-acc", "ground-strike")
TAIL_QUATERNIONS = 2
TAIL_NAN_SAMPLE = 10  # from the end
TAIL_INF_SAMPLE = 15
TAIL_REPEAT_SAMPLE = 20


@dataclass(frozen=True)
class Defects:
    """Which defects to write into a simulated log (module docstring).

    Attributes
    ----------
    junk_tail
        Non-unit quaternions, a NaN, an inf and a repeated stamp at the end of the log.
    tail_norm
        Norm of the junk quaternions (0.985: within the ingest tolerance; 0.5: beyond it).
    zero_imu_acc
        The IMU's linear acceleration all zero.
    pwm_range_us
        ``(lo, hi)`` PWM, us, that a mavros bag's motor commands span; None: the nominal
        mapping of the command range onto 1000-2000.
    ground_strike
        The flight ends in a strike and a bounce (flown by the simulator).
    """

    junk_tail: bool = False
    tail_norm: float = 0.985
    zero_imu_acc: bool = False
    pwm_range_us: tuple[float, float] | None = None
    ground_strike: bool = False

    @classmethod
    def parse(cls, names: Sequence[str], pwm_range: str | None = None) -> Defects:
        """Defects from ``--defects NAME`` (repeatable) and ``--pwm-range LO,HI``.

        Parameters
        ----------
        names
            Defect names, of `DEFECT_NAMES`.
        pwm_range
            ``"LO,HI"`` in us, or None.

        Returns
        -------
        Defects
            The parsed request.
        """
        unknown = sorted(set(names) - set(DEFECT_NAMES))
        if unknown:
            raise SysidError(
                f"unknown defect(s) {', '.join(unknown)}; use {', '.join(DEFECT_NAMES)}"
            )
        return cls(
            junk_tail="junk-tail" in names,
            zero_imu_acc="zero-imu-acc" in names,
            pwm_range_us=None if pwm_range is None else parse_pwm_range(pwm_range),
            ground_strike="ground-strike" in names,
        )

    @property
    def any(self) -> bool:
        """Whether any defect is asked for."""
        return (
            self.junk_tail
            or self.zero_imu_acc
            or self.pwm_range_us is not None
            or self.ground_strike
        )

    def to_dict(self) -> dict[str, object]:
        """The request as JSON, for the sidecar."""
        return asdict(self)


def parse_pwm_range(text: str) -> tuple[float, float]:
    """``"780,1390"`` -> ``(780.0, 1390.0)``; an error names the option and the fix."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise SysidError(f"--pwm-range {text!r}: give two numbers, LO,HI (us)") from None
    if not 0 <= lo < hi <= 65535:
        raise SysidError(f"--pwm-range {text!r}: need 0 <= LO < HI <= 65535 (us)")
    return lo, hi


def inject_defects(dataset: FlightDataset, defects: Defects) -> FlightDataset:
    """A copy of `dataset` with the sample-level defects of `defects`; the input is unchanged.

    Parameters
    ----------
    dataset
        A simulated flight (NED/FRD), at least 30 samples for ``junk_tail``.
    defects
        What to inject (`pwm_range_us` is the bag writer's, not the dataset's).

    Returns
    -------
    FlightDataset
        The flight with the defects. It is no longer a valid dataset (a repeated ``t``,
        non-unit quaternions): it is meant for the log writers only, and is built without the
        dataset checks.
    """
    frame = dataset.frame.copy()
    n = len(frame)
    if defects.junk_tail:
        if n < 2 * TAIL_REPEAT_SAMPLE:
            raise SysidError(f"junk-tail needs at least {2 * TAIL_REPEAT_SAMPLE} samples, got {n}")
        groups = [["qw", "qx", "qy", "qz"]]
        if {"qsp_w", "qsp_x", "qsp_y", "qsp_z"} <= set(frame.columns):
            groups.append(["qsp_w", "qsp_x", "qsp_y", "qsp_z"])
        tail = frame.index[-TAIL_QUATERNIONS:]
        for columns in groups:
            frame.loc[tail, columns] = frame.loc[tail, columns].to_numpy() * defects.tail_norm
        frame.loc[frame.index[n - TAIL_NAN_SAMPLE], "x"] = np.nan
        frame.loc[frame.index[n - TAIL_INF_SAMPLE], "wx"] = np.inf
        t = frame["t"].to_numpy().copy()
        t[n - TAIL_REPEAT_SAMPLE] = t[n - TAIL_REPEAT_SAMPLE - 1]
        frame["t"] = t
    if defects.zero_imu_acc:
        for column in ("acc_x", "acc_y", "acc_z"):
            frame[column] = 0.0
    out = FlightDataset.__new__(FlightDataset)  # not the constructor: it refuses the defects
    out.frame = frame
    out.meta = dataset.meta.replace(defects=defects.to_dict())
    return out


def writer_pwm_range(dataset: FlightDataset, span_us: tuple[float, float]) -> tuple[float, float]:
    """The PWM range onto which the bag writer maps the command range, for a given data span.

    The bag writer maps the declared command range ``[lo, hi]`` affinely onto a PWM range;
    this picks that range so that the flight's own commands span exactly `span_us`.

    Parameters
    ----------
    dataset
        A ``motors`` flight with ``meta.controls.range``.
    span_us
        ``(lowest, highest)`` PWM, us, that the written commands should span.

    Returns
    -------
    tuple[float, float]
        The PWM, us, of the command range's two ends.
    """
    if dataset.control_kind != "motors":
        raise SysidError(f"--pwm-range needs a motors flight, not {dataset.control_kind}")
    rng = np.asarray(dataset.meta.controls.range, dtype=float).reshape(-1, 2)[0]
    u = dataset.controls()
    u_lo, u_hi = float(np.nanmin(u)), float(np.nanmax(u))
    if not u_hi > u_lo:
        raise SysidError("--pwm-range needs commands that vary; this flight's are constant")
    scale = (span_us[1] - span_us[0]) / (u_hi - u_lo)  # us per command unit
    return span_us[0] + scale * (rng[0] - u_lo), span_us[0] + scale * (rng[1] - u_lo)
