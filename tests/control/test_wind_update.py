"""`GreyBoxWind.update_wind`: the online wind filter one sample at a time, as a controller
in flight uses it; and adaptive MPC flying a fitted greybox-wind in wind."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from wind_flights import wind_flight  # noqa: E402

from sysid.control import MpcSettings, fly  # noqa: E402
from sysid.models import GreyBoxWind  # noqa: E402
from sysid.models.base import model_inputs  # noqa: E402
from sysid.sim.wind import WindConfig  # noqa: E402
from sysid.vehicles import load_vehicle  # noqa: E402


@pytest.fixture(scope="module")
def fitted(tmp_path_factory) -> tuple[GreyBoxWind, object]:
    folder = tmp_path_factory.mktemp("wind-update")
    still = (0.0, 0.0)  # no air-speed thrust: the grey-box's drag alone meets the wind
    calm, _ = wind_flight(folder, "calm", seed=1, duration_s=12.0, airspeed_thrust=still)
    windy, _ = wind_flight(
        folder, "w8", speed_m_s=8.0, from_deg=30.0, seed=2, duration_s=12.0, airspeed_thrust=still
    )
    return GreyBoxWind().fit([calm]), windy


def test_update_wind_converges_to_a_steady_wind_sample_by_sample(fitted) -> None:
    model, windy = fitted
    model.wind_m_s_ = np.zeros(3)
    s = windy.states()
    u = model_inputs(model, windy)
    dt = windy.dt_s
    t = windy.frame["t"].to_numpy()
    airborne = windy.frame["airborne"].to_numpy() if "airborne" in windy.frame else None
    first = int(np.searchsorted(t, 4.0))  # in the air, the wind blowing
    estimates = []
    for k in range(first, len(s) - 1):
        if airborne is not None and not airborne[k]:
            continue
        accel = (s[k + 1, 3:6] - s[k, 3:6]) / dt
        model.update_wind(s[k], u[k], accel, dt_s=dt, noise_m2_s4=np.full(3, 0.5))
        estimates.append(model.wind_m_s_.copy())
    late = np.array(estimates[len(estimates) // 2 :])
    truth = -8.0 * np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0))])
    np.testing.assert_allclose(late[:, :2].mean(axis=0), truth, atol=1.0)
    assert np.all(np.isfinite(model.wind_cov_m2_s2_))


def test_adaptive_mpc_on_a_fitted_greybox_wind_holds_in_wind(fitted) -> None:
    model, _ = fitted
    vehicle = load_vehicle("generic_x")
    wind = WindConfig.of_speed(8.5, gust_fraction=0.0)
    for disturbance in ("acceleration", "wind"):
        run, frame = fly(
            model, vehicle, "adaptive-mpc", trajectory="hover", duration_s=3.5, wind=wind,
            mpc=MpcSettings(disturbance=disturbance),
        )  # fmt: skip
        assert not run.crashed, run
        assert run.pos_rmse_m < 0.05, run
        assert run.wind_est_rmse_m_s is not None and run.wind_est_rmse_m_s < 1.5, run
