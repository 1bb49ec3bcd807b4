"""What the SCP tests' fixtures return: a simulated flight whose plant is the grey-box model.

Each test module wraps these in its own module-scoped fixtures. They are not kept in a
``conftest.py``: a second module named ``conftest`` would shadow the root one that other tests
import (``from conftest import ...``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from threadpoolctl import threadpool_limits

from sysid.dataset import FlightDataset
from sysid.models import GreyBox
from sysid.sim import NoiseConfig, simulate
from sysid.sim.truth import greybox_parameters

Flight = tuple[FlightDataset, dict[str, Any]]


def simulated_flight() -> Flight:
    """The flight and the simulator's parameters."""
    # No motor lag and no noise: the simulator's plant is exactly the grey-box's 12-state model
    # (up to its RK4 steps and 500 Hz controller against the model's 100 Hz forward Euler).
    sim = simulate(
        trajectory="figure8", duration_s=4.0, noise=NoiseConfig.zero(), motor_lag=False, seed=3
    )
    return sim.dataset, sim.params


def true_model_of(flight: Flight) -> GreyBox:
    """The grey-box model of the simulator's plant."""
    return GreyBox.from_params(**greybox_parameters(flight[1]))


def heavy_model_of(flight: Flight) -> GreyBox:
    """The plant's model with a 20 % heavier vehicle."""
    # from_params divides the thrust map by the mass (thrust_coef_ is mass-normalised) and
    # multiplies the moment gains by it (m / J), so only the specific thrust is 20 % low.
    params = dict(flight[1])
    params["mass_kg"] = 1.2 * params["mass_kg"]
    return GreyBox.from_params(**greybox_parameters(params))


@pytest.fixture(scope="module", autouse=True)
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread, as the command line runs SCP (sysid/cli/__init__.py): on its small
    matrices two threads on a busy machine made a reference solve 30 times slower."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield
