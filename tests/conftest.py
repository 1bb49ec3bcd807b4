from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
FIXTURES = REPO / "fixtures"


@pytest.fixture
def shared_data() -> Path:
    """The real logs beside the checkout (../shared/data); skip where they are absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real logs not found at {SHARED_DATA}: these tests need ../shared/data")
    return SHARED_DATA


def analytic_flight(t_s, *, n_motors: int = 4):
    """A smooth flight known in closed form at any time: circle, climbing wobble, turning yaw.

    Returns a dict of canonical columns (NED/FRD) with exact velocities and body rates.
    """
    import numpy as np

    from sysid.frames import euler_rate_matrix, euler_to_quat

    t = np.asarray(t_s, dtype=float)
    radius_m, omega = 1.5, 0.8
    pos = np.column_stack(
        [radius_m * np.cos(omega * t), radius_m * np.sin(omega * t), -1.0 - 0.2 * np.sin(0.5 * t)]
    )
    vel = np.column_stack(
        [
            -radius_m * omega * np.sin(omega * t),
            radius_m * omega * np.cos(omega * t),
            -0.1 * np.cos(0.5 * t),
        ]
    )
    euler = np.column_stack([0.1 * np.sin(1.3 * t), 0.1 * np.cos(0.9 * t), 0.3 * t])
    euler_dot = np.column_stack(
        [0.13 * np.cos(1.3 * t), -0.09 * np.sin(0.9 * t), np.full_like(t, 0.3)]
    )
    rate_matrix = euler_rate_matrix(euler[:, 0], euler[:, 1])
    rates = np.linalg.solve(rate_matrix, euler_dot[:, :, None])[:, :, 0]
    out = {"t": t}
    for i, name in enumerate(("x", "y", "z")):
        out[name] = pos[:, i]
        out["v" + name] = vel[:, i]
    for i, name in enumerate(("roll", "pitch", "yaw")):
        out[name] = euler[:, i]
    q = euler_to_quat(euler)
    for i, name in enumerate(("qw", "qx", "qy", "qz")):
        out[name] = q[:, i]
    for i, name in enumerate(("wx", "wy", "wz")):
        out[name] = rates[:, i]
    for k in range(n_motors):
        out[f"m{k + 1}"] = 0.55 + 0.1 * np.sin(2.0 * t + k)
    out["vbat"] = 16.8 - 0.01 * t
    return out


def flight_dataset(duration_s: float = 10.0, rate_hz: float = 100.0, **meta):
    """A valid `FlightDataset` of `analytic_flight` on a uniform grid."""
    import numpy as np
    import pandas as pd

    from sysid.dataset import FlightDataset

    t = np.arange(int(round(duration_s * rate_hz)) + 1) / rate_hz
    frame = pd.DataFrame(analytic_flight(t))
    base = {
        "flight": "analytic",
        "vehicle": "generic_x",
        "controls": {
            "kind": "motors",
            "columns": ["m1", "m2", "m3", "m4"],
            "unit": "normalised",
            "range": [[0.0, 1.0]] * 4,
        },
    }
    base.update(meta)
    return FlightDataset(frame, base)
