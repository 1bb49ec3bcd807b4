"""Converged means within 1 % of a tight reference solve, on real network windows (issue 25).

A ReLU network fitted on two shipped NanoBench flights tracks windows of the third. On these
windows the stall test at its former tolerance (1e-3) stopped the smoothed SCP 1.6-2.4 % above
the reference while still descending; the default solve now ends within 0.3 %
(ARCHITECTURE.md, "SCP convergence").
"""

from __future__ import annotations

import pytest
from conftest import SHIPPED_DATA

from sysid.ingest import IngestOptions, ingest_log
from sysid.models import BansalNN
from sysid.trajopt import TrackingProblem
from sysid.trajopt.solver import DEFAULT_SMOOTHING, solve_tracking_many
from tests.trajopt.scp_fixtures import one_blas_thread  # noqa: F401 - autouse, module-wide

STEPS = 50
# Windows of the held-out fast figure-eight where the former stall test stopped short.
STARTS = (0, 400, 1700)
# The same SCP from the same starts, two sharper stages, and tolerances 1e4-1e6 times tighter.
REFERENCE = {
    "smoothing": (*DEFAULT_SMOOTHING, 1000.0, 3000.0),
    "max_iter": 400,
    "ftol": 1e-10,
    "stall_tol": 1e-6,
}


def shipped_flight(name: str):
    # The shipped copies, not real_log's full ones: the full files' derivative filter differs
    # at the ends by rounding, which moves the fitted network and the paths of its solves.
    path = SHIPPED_DATA / "nanobench" / f"{name}.csv.gz"
    return ingest_log(path, IngestOptions(deriv="savgol")).datasets


@pytest.fixture(scope="module")
def windows() -> list[TrackingProblem]:
    train = shipped_flight("B2_circle_medium_rep2") + shipped_flight("B6_linear_ramp_rep2")
    held = shipped_flight("B3_figure8_fast_rep1")[0]
    # One-step training only (rollout_steps=0): the convergence does not depend on it.
    model = BansalNN(max_epochs=60, rollout_steps=0, input_lag_s=0.03, n_threads=1).fit(train)
    return [TrackingProblem.from_flight(model, held, start, STEPS) for start in STARTS]


@pytest.fixture(scope="module")
def references(windows) -> list[float]:
    model = windows[0].model
    return [r.cost for r in solve_tracking_many(model, windows, **REFERENCE)]


def test_the_default_solve_of_real_network_windows_is_within_one_percent_of_the_reference(
    windows, references
):
    results = solve_tracking_many(windows[0].model, windows)
    for result, reference in zip(results, references, strict=True):
        assert result.success
        assert result.cost <= 1.01 * reference


def test_the_former_stall_tolerance_stops_short_on_these_windows(windows, references):
    # What the test above guards against: at 1e-3 the solve stops while the cost still falls.
    results = solve_tracking_many(windows[0].model, windows, stall_tol=1e-3)
    gaps = [r.cost / reference - 1.0 for r, reference in zip(results, references, strict=True)]
    assert all(r.success for r in results)  # it says converged...
    assert max(gaps) > 0.015  # ...well above the reference
