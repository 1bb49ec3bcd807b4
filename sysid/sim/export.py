"""Write a flight in any log format sysid reads; `sysid simulate` and the fixtures use this."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sysid.dataset import FlightDataset
from sysid.errors import SysidError
from sysid.sim.csv_writer import CsvLayout, pwm_ends
from sysid.sim.defects import Defects, inject_defects, writer_pwm_range

LOG_FORMATS = ("csv", "ulog", "bag", "db3", "mcap", "dataflash")
# DataFlash message layouts: ArduPilot 4.5's (`sysid.sim.dataflash_writer`) or ArduCopter
# 3.2's (`sysid.sim.dataflash_copter32`: TimeMS, EKF1, RCOU Ch1.., EV without time).
DATAFLASH_LAYOUTS = ("4.5", "copter-3.2")
# Realistic per-stream rates for logs written from a high-rate simulation (PX4 and mavros
# defaults); CSV keeps the dataset's own rate, as a motion-capture export would.
MAVROS_RATES_HZ = {
    "pose": 100.0,
    "velocity": 100.0,
    "imu": 250.0,
    "actuator_control": 250.0,
    "rc_out": 100.0,
    "attitude_target": 50.0,
    "battery": 10.0,
}
PX4_ROS2_RATES_HZ = {
    "odometry": 100.0,
    "actuator_motors": 250.0,
    "thrust_setpoint": 250.0,
    "torque_setpoint": 250.0,
    "battery": 10.0,
}


def _check_dataflash_layout(layout: str, fmt: str) -> None:
    if layout not in DATAFLASH_LAYOUTS:
        raise SysidError(
            f"unknown DataFlash layout {layout!r}; use one of {', '.join(DATAFLASH_LAYOUTS)}"
        )
    if layout != "4.5" and fmt != "dataflash":
        raise SysidError(f"a DataFlash layout applies to --format dataflash only, not {fmt}")


def write_log(
    dataset: FlightDataset,
    path: str | os.PathLike[str],
    *,
    fmt: str,
    topics: str = "mavros",
    realistic_rates: bool = False,
    params: dict[str, Any] | None = None,
    pwm_range_us: tuple[float, float] | None = None,
    landed: np.ndarray | None = None,
    csv_layout: CsvLayout | None = None,
    dataflash_layout: str = "4.5",
) -> Path:
    """Write `dataset` as a CSV, ULog or bag at `path`, with the ground truth as a sidecar.

    Parameters
    ----------
    dataset
        The flight to write (canonical NED/FRD), possibly with defects (`inject_defects`).
    path
        The output file (or rosbag2 folder).
    fmt
        One of `LOG_FORMATS`.
    topics
        Bag topic set: ``mavros`` or ``px4_ros2``.
    realistic_rates
        Write each stream at its stack's usual rate instead of every dataset sample.
    params
        The ground truth, written as the ``.sim.json`` sidecar; None for none.
    pwm_range_us
        mavros bags only: the PWM range of ``/mavros/rc/out``, us (None: 1000-2000).
    landed
        ``(n,)`` bool ground contact (the simulator's ``~airborne``): the log's landed state in
        every format that has one (ULog, DataFlash, both bag topic sets); a CSV export has none,
        as a motion-capture export has none. None writes none.
    csv_layout
        CSV only: frames, quaternion order, PWM and declared range, battery column
        (`CsvLayout`); None for the canonical CSV.
    dataflash_layout
        DataFlash only: one of `DATAFLASH_LAYOUTS`, ArduPilot 4.5's messages (default) or
        ArduCopter 3.2's (realistic rates: motors at 9.5 Hz, attitude at 24 Hz).

    Returns
    -------
    Path
        The path written.
    """
    from sysid.sim.sidecar import write_sidecar

    path = Path(path)
    if pwm_range_us is not None and (fmt not in ("bag", "db3", "mcap") or topics != "mavros"):
        raise SysidError(
            f"a PWM range (--pwm-range) is written to mavros bags only (and to CSV), not to {fmt} "
            f"({topics}); use --format bag, db3 or mcap with --topics mavros"
        )
    if fmt == "csv":
        from sysid.sim.csv_writer import write_csv

        return write_csv(dataset, path, params=params, layout=csv_layout)
    if fmt == "ulog":
        from sysid.sim.ulog_writer import PX4_DEFAULT_RATES_HZ, write_ulog

        rates = None
        if realistic_rates:
            columns = set(dataset.frame.columns)
            written = {"vehicle_local_position", "vehicle_attitude", "vehicle_angular_velocity"}
            written |= {"sensor_combined"} if "acc_x" in columns else set()
            written |= {"battery_status"} if "vbat" in columns else set()
            written |= {
                "motors": {"actuator_motors"},
                "wrench_normalised": {"vehicle_thrust_setpoint", "vehicle_torque_setpoint"},
                "attitude_thrust": {"vehicle_attitude_setpoint", "vehicle_rates_setpoint"},
            }.get(dataset.control_kind, set())
            rates = {k: v for k, v in PX4_DEFAULT_RATES_HZ.items() if k in written}
        return write_ulog(dataset, path, rates_hz=rates, params=params, landed=landed)
    _check_dataflash_layout(dataflash_layout, fmt)
    if fmt == "dataflash" and dataflash_layout == "copter-3.2":
        from sysid.sim.dataflash_copter32 import COPTER_3_2_RATES_HZ, write_dataflash_copter32

        rates = None
        if realistic_rates:
            rates = dict(COPTER_3_2_RATES_HZ)
            if dataset.control_kind != "motors":
                rates.pop("RCOU")
            if "vbat" not in dataset.frame.columns:
                rates.pop("CURR")
        return write_dataflash_copter32(dataset, path, rates_hz=rates, params=params, landed=landed)
    if fmt == "dataflash":
        from sysid.sim.dataflash_writer import ARDUPILOT_DEFAULT_RATES_HZ, write_dataflash

        rates = ARDUPILOT_DEFAULT_RATES_HZ if realistic_rates else None
        if rates is not None:
            columns = set(dataset.frame.columns)
            unwritten = {"IMU"} if "acc_x" not in columns else set()
            unwritten |= {"BAT"} if "vbat" not in columns else set()
            unwritten |= {"RCOU"} if dataset.control_kind != "motors" else set()
            # A SystemID flight: the mode logs attitude and rates at its loop rate
            # (ArduCopter's mode_systemid.cpp); the motors at that rate too, so that their
            # moments reach the chirp's band.
            if dataset.meta.system_id is not None:
                unwritten |= {"ATT", "RATE", "IMU", "RCOU"}
            rates = {k: v for k, v in rates.items() if k not in unwritten}
        return write_dataflash(dataset, path, rates_hz=rates, params=params, landed=landed)
    if fmt in ("bag", "db3", "mcap"):
        from sysid.sim.bag_writer import write_bag

        rates = None
        if realistic_rates:
            rates = MAVROS_RATES_HZ if topics == "mavros" else PX4_ROS2_RATES_HZ
        written = write_bag(
            dataset,
            path,
            fmt="bag1" if fmt == "bag" else fmt,
            topics=topics,
            rates_hz=rates,
            overwrite=True,
            pwm_range_us=pwm_range_us,
            landed=landed,
        )
        if params is not None:
            write_sidecar(params, written)
        return written
    raise SysidError(f"unknown log format {fmt!r}; use one of {', '.join(LOG_FORMATS)}")


@dataclass
class SimulateRequest:
    """What `sysid simulate` asks for."""

    output: Path
    trajectory: str = "circle"
    duration_s: float = 20.0
    vehicle: str = "generic_x"
    wind_m_s: float = 0.0
    wind_profile: str = "steady"
    wind_from_deg: float = 0.0
    airspeed_thrust_gain_s_m: tuple[float, float] = (0.0, 0.0)
    fmt: str = "csv"
    topics: str = "mavros"
    seed: int = 0
    takeoff_land: bool = True
    motor_lag: bool = True
    noise: bool = True
    trajectory_params: dict[str, Any] = field(default_factory=dict)
    defects: Defects = field(default_factory=Defects)  # sysid.sim.defects
    # The log's rate (CSV: the simulation's output rate; other formats: the fastest stream's
    # simulation rate); None for 100 Hz (CSV) or 250 Hz.
    rate_hz: float | None = None
    # CSV only: frames, quaternion order, PWM span (defects.pwm_range_us for CSV), declared
    # range and battery column; None for the canonical CSV.
    csv_layout: CsvLayout | None = None
    # DataFlash only: the message layouts (`DATAFLASH_LAYOUTS`), ArduPilot 4.5's or 3.2's.
    dataflash_layout: str = "4.5"
    # ArduPilot's MOT_SPIN_MIN, MOT_SPIN_MAX, MOT_THST_EXPO (sysid.vehicles.esc); all None:
    # the vehicle's own thrust map; one set: ArduPilot's defaults (0.15, 0.65) for the rest.
    spin_min: float | None = None
    spin_max: float | None = None
    thrust_expo: float | None = None
    # An autopilot's gains file flying the body rates (`sysid.sim.rate_loop`), and for the
    # rate-steps trajectory (hover, then a rate doublet) its axis and step (deg/s).
    gains: Path | None = None
    rate_steps: tuple[str, float] | None = None

    def esc(self) -> tuple[float, float, float | None] | None:
        """``(spin_min, thrust_expo, spin_max)`` for `SimConfig.esc`; None for none set."""
        from sysid.vehicles.esc import EXPO_DEFAULT, SPIN_MIN_DEFAULT

        if self.spin_min is None and self.spin_max is None and self.thrust_expo is None:
            return None
        return (
            SPIN_MIN_DEFAULT if self.spin_min is None else self.spin_min,
            EXPO_DEFAULT if self.thrust_expo is None else self.thrust_expo,
            self.spin_max,
        )


def pwm_command_step(request: SimulateRequest) -> float:
    """The command step of 1 us PWM where the log carries PWM (mavros rc/out, DataFlash
    RCOU), so that the motors fly the integer PWM the log holds; else 0 (continuous).

    Parameters
    ----------
    request
        The simulation and its log format.
    """
    from sysid.sim.bag_writer import PWM_MAX_US, PWM_MIN_US
    from sysid.vehicles import load_vehicle

    pwm_log = request.fmt == "dataflash" or (
        request.fmt in ("bag", "db3", "mcap") and request.topics == "mavros"
    )
    # A PWM range given as a defect is fitted to the flown commands after the flight.
    if not pwm_log or request.defects.pwm_range_us is not None:
        return 0.0
    vehicle = load_vehicle(request.vehicle)
    return (vehicle.command_max - vehicle.command_min) / (PWM_MAX_US - PWM_MIN_US)


def _rate_loop(request: SimulateRequest) -> tuple[dict[str, Any], Any]:
    """`SimConfig` fields for a gains file (the loop's rate, an internal rate it divides)
    and the rate-steps schedule, or nothing."""
    if request.gains is None:
        return {}, None
    from sysid.autopilot import read_gains
    from sysid.sim.rate_loop import RateLoopSpec, RateSteps

    tuned = read_gains(request.gains)
    loop_hz = tuned.setup.loop_rate_hz
    internal_hz = float(math.lcm(1000, round(loop_hz)))
    if loop_hz != round(loop_hz) or internal_hz > 8000:
        raise SysidError(
            f"{request.gains}: the loop rate {loop_hz:g} Hz needs a simulation step finer than "
            "8 kHz; use a rate that divides 8000 (400 Hz, 500 Hz, 1000 Hz...)"
        )
    steps = None
    if request.rate_steps is not None:
        axis, step = request.rate_steps
        steps = RateSteps(axis, step)
        if axis not in ("roll", "pitch", "yaw"):
            raise SysidError(f"rate-steps --axis {axis!r}: use roll, pitch or yaw")
        least_s = steps.start_s + 2 * steps.hold_s + 0.5
        if request.duration_s < least_s:
            raise SysidError(
                f"rate-steps hovers {steps.start_s:g} s, then steps for 2 x {steps.hold_s:g} s: "
                f"give --duration {least_s:g} or more (got {request.duration_s:g})"
            )
    config = {"rate_loop": RateLoopSpec(tuned, steps), "controller_rate_hz": loop_hz,
              "internal_rate_hz": internal_hz}  # fmt: skip
    return config, steps


def simulate_log(request: SimulateRequest) -> Path:
    """Simulate a flight and write it as a log with its ground-truth sidecar."""
    from sysid.sim import NoiseConfig, SimConfig, simulate
    from sysid.sim.wind import WindConfig

    if request.fmt not in LOG_FORMATS:
        raise SysidError(f"unknown log format {request.fmt!r}; use one of {', '.join(LOG_FORMATS)}")
    _check_dataflash_layout(request.dataflash_layout, request.fmt)  # before the flight
    # Bags and ULogs carry streams at their own rates: simulate fast and let the writer pick.
    rate_hz = request.rate_hz or (100.0 if request.fmt == "csv" else 250.0)
    layout = request.csv_layout
    if request.fmt == "csv" and request.defects.pwm_range_us is not None:
        layout = replace(layout or CsvLayout(), pwm_span_us=request.defects.pwm_range_us)
    elif layout is not None and request.fmt != "csv":
        raise SysidError(f"a CSV layout applies to --format csv only, not {request.fmt}")
    rates, steps = _rate_loop(request)
    if steps is not None and request.rate_hz is None:
        rate_hz = 1000.0  # a step's rise time in tens of ms needs fine samples
    config = SimConfig(
        vehicle=request.vehicle,
        trajectory="hover" if steps is not None else request.trajectory,
        trajectory_params=dict(request.trajectory_params),
        takeoff_land=request.takeoff_land and steps is None,
        ground_strike=request.defects.ground_strike,
        duration_s=request.duration_s,
        rate_hz=rate_hz,
        motor_lag=request.motor_lag,
        wind=WindConfig.of_speed(
            request.wind_m_s,
            from_heading_rad=math.radians(request.wind_from_deg),
            profile=request.wind_profile,
        )
        if request.wind_m_s
        else WindConfig(profile=request.wind_profile),
        airspeed_thrust_gain_s_m=tuple(request.airspeed_thrust_gain_s_m),
        noise=NoiseConfig() if request.noise else NoiseConfig.zero(),
        command_step=pwm_command_step(request),
        esc=request.esc(),
        seed=request.seed,
        flight=request.output.stem if request.output.suffix else request.output.name,
        **rates,
    )
    result = simulate(config)
    defects = request.defects
    dataset, params = result.dataset, result.params
    if steps is not None:
        from sysid.autopilot import step_metrics
        from sysid.sim.rate_loop import rate_step_response

        t, y = rate_step_response(result.truth.frame, steps)
        measured = step_metrics(t, y, steps.step_deg_s)
        params["rate_loop"]["measured"] = {
            "rise_time_s": measured.rise_time_s,
            "overshoot_pct": measured.overshoot_pct,
            "settling_time_s": measured.settling_time_s,
        }
    pwm_range_us = None
    if defects.pwm_range_us is not None and request.fmt != "csv":
        pwm_range_us = writer_pwm_range(dataset, defects.pwm_range_us)
    # where the log's commands sit: the PWM of the vehicle's command range's two ends, so
    # that a comparison with the truth can map a model's commands back
    ends = pwm_range_us
    if request.fmt == "csv" and layout is not None:
        ends = pwm_ends(dataset, layout)
    if ends is not None:
        params = {**params, "log_command_range": [float(v) for v in ends]}
    if defects.any:
        dataset = inject_defects(dataset, defects)
        params = {**params, "defects": defects.to_dict()}
    return write_log(
        dataset,
        request.output,
        fmt=request.fmt,
        topics=request.topics,
        # Junk at the tail must reach every stream: every sample, not ticks that may skip it.
        realistic_rates=request.fmt != "csv" and not defects.junk_tail,
        params=params,
        pwm_range_us=pwm_range_us,
        landed=~result.truth.frame["airborne"].to_numpy(dtype=bool),
        csv_layout=layout,
        dataflash_layout=request.dataflash_layout,
    )


# The calm training flights under which MPC flies every network family in wind (README,
# "Flying the networks"): chirps (axis -> magnitude, deg/s on the rate axes, throttle on
# thrust) over 0.2-5 Hz, whose 120 deg/s tilt the vehicle past the 0.34 rad a 12.1 m/s wind
# holds, and a figure eight with a yaw sine.
CALM_CHIRPS = {"roll": 120.0, "pitch": 120.0, "yaw": 20.0, "thrust": 0.05}


def calm_training_requests(folder: Path, duration_s: float) -> list[SimulateRequest]:
    """The CSV logs of the calm training flights (`CALM_CHIRPS` and a yawing figure eight).

    Parameters
    ----------
    folder
        Where the logs are written.
    duration_s
        Length of each flight (s).
    """
    requests = [
        SimulateRequest(
            output=Path(folder) / f"chirp_{axis}.csv",
            trajectory="chirp",
            duration_s=duration_s,
            seed=1,
            trajectory_params={"axis": axis, "band_hz": (0.2, 5.0), "magnitude": magnitude},
        )  # fmt: skip
        for axis, magnitude in CALM_CHIRPS.items()
    ]
    requests.append(
        SimulateRequest(
            output=Path(folder) / "figure8.csv",
            trajectory="figure8",
            duration_s=duration_s,
            seed=1,
            trajectory_params={"yaw_amplitude_rad": 1.0, "yaw_period_s": 4.0},
        )  # fmt: skip
    )
    return requests
