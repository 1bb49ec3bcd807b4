"""``sysid simulate``: a flight of the reference simulator, written as a log plus its truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape

from sysid.cli.console import out
from sysid.cli.options import names


def simulate(
    output: Annotated[Path, typer.Option("-o", "--output", help="the log to write")],
    trajectory: Annotated[
        str,
        typer.Option(
            help="hover, circle, figure8, sine_xy, sine_yz, sine_xz, random_waypoints, chirp, "
            "rate-steps (with --gains: hover, then a rate doublet on --axis)"
        ),
    ] = "circle",
    duration: Annotated[
        float, typer.Option(help="flight length in s, ground time included")
    ] = 20.0,
    wind: Annotated[
        float, typer.Option(help="mean wind speed in m/s (one flight: one speed)")
    ] = 0.0,
    wind_profile: Annotated[
        str,
        typer.Option(
            help="steady (gusts of 20% of the speed), sinusoidal (speed + 0.28 speed sin t) "
            "or dryden (turbulence)"
        ),
    ] = "steady",
    wind_from_deg: Annotated[
        float, typer.Option(help="where the wind comes from, degrees clockwise from north")
    ] = 0.0,
    airspeed_thrust: Annotated[
        str,
        typer.Option(
            help="G_H,G_A: thrust change per m/s of horizontal and axial air speed (body); "
            "0,0 is off"
        ),
    ] = "0,0",
    fmt: Annotated[
        str, typer.Option("--format", help="csv, ulog, bag, db3, mcap or dataflash")
    ] = "csv",
    topics: Annotated[str, typer.Option(help="bag topics: mavros or px4_ros2")] = "mavros",
    dataflash_layout: Annotated[
        str,
        typer.Option(
            help="DataFlash messages: 4.5 (ArduPilot 4.5) or copter-3.2 (ArduCopter 3.2: "
            "TimeMS, EKF1, RCOU Ch1.., EV without time; motors at 9.5 Hz)"
        ),
    ] = "4.5",
    vehicle: Annotated[
        str,
        typer.Option(
            help="vehicle name, TOML file, or a file `sysid export` wrote (.sdf gz-sim, .json "
            "ArduPilot SITL), read with that format's semantics"
        ),
    ] = "generic_x",
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    takeoff_land: Annotated[bool, typer.Option(help="start and end on the ground")] = True,
    motor_lag: Annotated[bool, typer.Option(help="first-order motor lag")] = True,
    noise: Annotated[bool, typer.Option(help="sensor noise")] = True,
    defects: Annotated[
        list[str] | None,
        typer.Option(
            "--defects",
            help="write real-log junk on purpose (comma-separated or repeated): junk-tail "
            "(non-unit quaternions, a NaN, an inf and a repeated stamp at the end), zero-imu-acc",
        ),
    ] = None,
    pwm_range: Annotated[
        str | None,
        typer.Option(
            help="mavros bags and CSV: the PWM span LO,HI (us) the flown commands cover, "
            "e.g. 780,1390 (CSV: the motors are written in PWM)"
        ),
    ] = None,
    spin_min: Annotated[
        float | None,
        typer.Option(help="ESC: ArduPilot MOT_SPIN_MIN, normalised command where thrust starts"),
    ] = None,
    spin_max: Annotated[
        float | None,
        typer.Option(help="ESC: MOT_SPIN_MAX, where thrust saturates (default 0.95)"),
    ] = None,
    thrust_expo: Annotated[
        float | None,
        typer.Option(help="ESC: MOT_THST_EXPO in [-1, 1] (thrust (1-e) t + e t^2; < 0 concave)"),
    ] = None,
    rate_hz: Annotated[
        float | None,
        typer.Option(help="log rate in Hz (CSV; default 100), a divisor of 1000"),
    ] = None,
    csv_frames: Annotated[
        str, typer.Option(help="CSV frames: ned-frd, or zup-flu (z-up world, FLU body)")
    ] = "ned-frd",
    scalar_last: Annotated[bool, typer.Option(help="CSV: quaternion columns qx qy qz qw")] = False,
    pwm_ends: Annotated[
        str | None,
        typer.Option(help="CSV: PWM LO,HI (us) of the command range's ends, e.g. 300,1900"),
    ] = None,
    declared_range: Annotated[
        str | None,
        typer.Option(help="CSV: motor command range LO,HI the mapping declares, e.g. 0,2000"),
    ] = None,
    vbat: Annotated[bool, typer.Option(help="CSV: write the battery-voltage column")] = True,
    thrust_setpoint: Annotated[
        str,
        typer.Option(
            help="CSV: thrust_sp logs the requested thrust, or the throttle (the motors' mean "
            "command over the declared range, as a vehicle without thrust linearisation)"
        ),
    ] = "thrust",
    start_airborne: Annotated[
        bool, typer.Option(help="start hovering at the trajectory's start, never land")
    ] = False,
    altitude: Annotated[
        float | None, typer.Option(help="flight altitude in m (default: the trajectory's)")
    ] = None,
    flights: Annotated[
        int, typer.Option(help="take-offs and landings in the log, each its own flight")
    ] = 1,
    yaw_amplitude_rad: Annotated[
        float,
        typer.Option(help="circle, figure8: a yaw sine of this amplitude in rad (excites yaw)"),
    ] = 0.0,
    yaw_period_s: Annotated[float, typer.Option(help="period of the yaw sine in s")] = 4.0,
    axis: Annotated[
        str | None,
        typer.Option(
            help="chirp: roll, pitch, yaw (added to the body-rate setpoint) or thrust (to the "
            "collective), as ArduPilot's SystemID mode; rate-steps: the axis stepped (roll)"
        ),
    ] = None,
    gains: Annotated[
        Path | None,
        typer.Option(
            help="fly the body rates with an autopilot's rate loop: a PX4 .params or ArduPilot "
            ".parm (from `sysid tune`)"
        ),
    ] = None,
    step_deg_s: Annotated[
        float | None,
        typer.Option("--step-deg-s", help="rate-steps: the step of the rate setpoint (20 deg/s)"),
    ] = None,
    chirp_band: Annotated[
        str | None, typer.Option(help="chirp: LO,HI sweep band in Hz (default 0.5,40)")
    ] = None,
    chirp_magnitude: Annotated[
        float | None,
        typer.Option(help="chirp: SID_MAGNITUDE, deg/s (rate axes) or throttle 0-1 (thrust)"),
    ] = None,
) -> None:
    """Simulate a flight with the reference simulator and write it as a log plus its truth."""
    from sysid.sim.csv_writer import CsvLayout
    from sysid.sim.defects import Defects
    from sysid.sim.export import SimulateRequest, simulate_log

    trajectory_params: dict[str, Any] = {}
    if altitude is not None:
        trajectory_params["altitude_m"] = altitude
    if flights != 1:
        trajectory_params["flights"] = flights
    if yaw_amplitude_rad:
        trajectory_params.update(yaw_amplitude_rad=yaw_amplitude_rad, yaw_period_s=yaw_period_s)
    chirp_options = {
        "--axis": axis,
        "--chirp-band": chirp_band,
        "--chirp-magnitude": chirp_magnitude,
    }
    given = [name for name, value in chirp_options.items() if value is not None]
    if trajectory == "rate-steps":
        given = [g for g in given if g != "--axis"]
    if given and trajectory != "chirp":
        raise typer.BadParameter(f"{', '.join(given)} apply to --trajectory chirp only")
    if step_deg_s is not None and trajectory != "rate-steps":
        raise typer.BadParameter("--step-deg-s applies to --trajectory rate-steps only")
    if trajectory == "rate-steps" and gains is None:
        raise typer.BadParameter(
            "--trajectory rate-steps flies an autopilot's rate loop: give --gains FILE "
            "(write one with `sysid tune MODEL_DIR --autopilot px4 -o gains.params`)"
        )
    rate_steps = None
    if trajectory == "rate-steps":
        rate_steps = (axis or "roll", 20.0 if step_deg_s is None else step_deg_s)
    elif axis is not None:
        trajectory_params["axis"] = axis
    if chirp_band is not None:
        trajectory_params["band_hz"] = _two_floats(chirp_band, "--chirp-band")
    if chirp_magnitude is not None:
        trajectory_params["magnitude"] = chirp_magnitude

    layout = CsvLayout(
        frames=csv_frames,
        scalar_last=scalar_last,
        declared_range=None
        if declared_range is None
        else _two_floats(declared_range, "--declared-range"),
        vbat=vbat,
        thrust_setpoint=thrust_setpoint,
        pwm_ends_us=None if pwm_ends is None else _two_floats(pwm_ends, "--pwm-ends"),
    )
    path = simulate_log(
        SimulateRequest(
            output=output,
            trajectory=trajectory,
            duration_s=duration,
            vehicle=vehicle,
            wind_m_s=wind,
            wind_profile=wind_profile,
            wind_from_deg=wind_from_deg,
            airspeed_thrust_gain_s_m=_two_floats(airspeed_thrust, "--airspeed-thrust"),
            fmt=fmt,
            topics=topics,
            dataflash_layout=dataflash_layout,
            seed=seed,
            takeoff_land=takeoff_land and not start_airborne,
            motor_lag=motor_lag,
            noise=noise,
            defects=Defects.parse(names(defects, "--defects"), pwm_range),
            trajectory_params=trajectory_params,
            rate_hz=rate_hz,
            csv_layout=None if layout.canonical else layout,
            spin_min=spin_min,
            spin_max=spin_max,
            thrust_expo=thrust_expo,
            gains=gains,
            rate_steps=rate_steps,
        )  # fmt: skip
    )
    out.print(f"wrote {escape(str(path))} and its ground truth {escape(str(path))}.sim.json")
    if rate_steps is not None:
        import json

        measured = json.loads(Path(f"{path}.sim.json").read_text())["rate_loop"]["measured"]
        out.print(
            f"{rate_steps[0]} step of {rate_steps[1]:g} deg/s: rise time (10-90 %) "
            f"{1e3 * measured['rise_time_s']:.0f} ms, overshoot {measured['overshoot_pct']:.1f} %"
        )


def _two_floats(text: str, option: str) -> tuple[float, float]:
    try:
        first, second = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"{option} takes two numbers, e.g. 0.02,0.05; got {text!r}"
        ) from None
    return first, second
