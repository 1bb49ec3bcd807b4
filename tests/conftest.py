from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
FIXTURES = REPO / "fixtures"
SHIPPED_DATA = FIXTURES / "real"


def real_log(relative: str) -> Path:
    """A real log by its path under ../shared/data, or its shipped copy under fixtures/real.

    The full set beside the checkout wins; a clone without it uses the subset the project ships
    (the NanoBench flights there are gzip-compressed and trimmed to their flight, so
    ``nanobench/X.csv`` is found as ``nanobench/X.csv.gz``). Skips, naming both places, where
    neither has the log.
    """
    shared = SHARED_DATA / relative
    if shared.exists():
        return shared
    for shipped in (SHIPPED_DATA / relative, SHIPPED_DATA / f"{relative}.gz"):
        if shipped.exists():
            return shipped
    pytest.skip(
        f"{relative} is in neither {SHARED_DATA} nor the shipped subset {SHIPPED_DATA}: "
        "this test needs the larger real sets in ../shared/data"
    )


@pytest.fixture
def shared_data() -> Path:
    """The full real sets beside the checkout (../shared/data); skip where they are absent.

    For tests that need more than the shipped subset (all eighteen NanoBench flights, the
    accuracy benchmark); a test that one real log is enough for takes `real_log` instead.
    """
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"the larger real sets are not at {SHARED_DATA}: this test needs ../shared/data "
            "(fixtures/real ships only a subset)"
        )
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
