"""nn-adaptive: conditions share a head, storage keeps the heads, adaptation is per copy."""

from __future__ import annotations

import copy

import numpy as np

from sysid.dataset import FlightDataset
from sysid.models import NNAdaptive, load_model, model_inputs
from sysid.sim.synthetic import synthetic_flight

FAST = {"hidden": [8], "n_basis": 4, "max_epochs": 5, "n_threads": 1}


def tagged(ds: FlightDataset, condition: str | None) -> FlightDataset:
    tags = {} if condition is None else {"condition": condition}
    return FlightDataset(ds.frame, ds.meta.replace(tags=tags))


def test_flights_of_one_condition_share_a_head_and_untagged_flights_have_their_own() -> None:
    a, b, c = (synthetic_flight(n=500, seed=s, flight=f"f{s}")[0] for s in (1, 2, 3))
    model = NNAdaptive(**FAST).fit([tagged(a, "calm"), tagged(b, "calm"), tagged(c, None)])
    assert sorted(model.condition_names_) == ["calm", "f3"]
    assert model.condition_heads_.shape == (2, 5, 6)
    np.testing.assert_array_equal(model.head_, model.pooled_head_)


def test_save_and_load_keep_the_heads_and_adapt_a_copy(tmp_path) -> None:
    flights = [synthetic_flight(n=500, seed=s)[0] for s in (1, 2)]
    model = NNAdaptive(**FAST).fit(flights)
    model.save(tmp_path / "m")
    loaded = load_model(tmp_path / "m")
    assert isinstance(loaded, NNAdaptive)
    np.testing.assert_array_equal(loaded.pooled_head_, model.pooled_head_)
    np.testing.assert_array_equal(loaded.condition_heads_, model.condition_heads_)
    ds = flights[0]
    s, u = ds.states(), model_inputs(loaded, ds)
    np.testing.assert_allclose(loaded.derivative(s, u), model.derivative(s, u), atol=1e-5)
    until = float(ds.frame["t"].iloc[300])
    adapted = copy.deepcopy(loaded).adapt(ds, until_s=until)
    assert not np.array_equal(adapted.head_, loaded.head_)
    np.testing.assert_array_equal(loaded.head_, loaded.pooled_head_)
    a_mat, b_mat = adapted.jacobians(s[:5], u[:5])
    assert a_mat.shape == (5, 12, 12) and b_mat.shape == (5, 12, 4)
    # the adapted head is in the Jacobians too: central differences of the derivative agree
    step = 1e-6
    for j in (3, 7):
        hi, lo = s[:5].copy(), s[:5].copy()
        hi[:, j] += step
        lo[:, j] -= step
        fd = (adapted.derivative(hi, u[:5]) - adapted.derivative(lo, u[:5])) / (2 * step)
        np.testing.assert_allclose(a_mat[:, :, j], fd, rtol=1e-4, atol=1e-4)


def test_the_adversarial_term_changes_the_basis_and_is_off_by_default() -> None:
    flights = [synthetic_flight(n=500, seed=s, flight=f"f{s}")[0] for s in (1, 2, 3)]
    plain = NNAdaptive(**FAST).fit(flights)
    again = NNAdaptive(**FAST, adversarial=0.0).fit(flights)
    adversarial = NNAdaptive(**FAST, adversarial=0.5).fit(flights)
    ds = flights[0]
    s, u = ds.states(), model_inputs(plain, ds)
    np.testing.assert_array_equal(plain.derivative(s, u), again.derivative(s, u))
    assert not np.allclose(adversarial.derivative(s, u), plain.derivative(s, u))
    assert np.isfinite(adversarial.derivative(s, u)).all()
    assert all(np.isfinite(adversarial.training_curve_["train_loss"]))


def test_smoothed_jacobians_are_those_of_the_softplus_basis_and_tend_to_the_exact_ones() -> None:
    # SCP linearises the networks smoothed (sysid.trajopt.solver); phi is a ReLU net too.
    flights = [synthetic_flight(n=500, seed=s)[0] for s in (1, 2)]
    model = NNAdaptive(**FAST).fit(flights)
    ds = flights[0]
    s, u = ds.states()[:40].copy(), model_inputs(model, ds)[:40].copy()
    before = model.derivative(s, u)
    a, b = model.jacobians(s, u)
    errors = []
    for sharpness in (3.0, 1e4):
        a_s, b_s = model.smoothed_jacobians(s, u, sharpness)
        errors.append(max(np.abs(a_s - a).max() / np.abs(a).max(), np.abs(b_s - b).max()))
    assert errors[0] > 1e-3 and errors[1] < 1e-2 * errors[0]  # smooth, then nearly exact
    np.testing.assert_array_equal(model.derivative(s, u), before)

    # Central differences of the smoothed derivative (the flag smoothed_jacobians sets).
    def smoothed_derivative(s_: np.ndarray, u_: np.ndarray) -> np.ndarray:
        model._sharpness = 3.0
        try:
            return model.derivative(s_, u_)
        finally:
            model._sharpness = None

    a_s, b_s = model.smoothed_jacobians(s, u, 3.0)
    step = 1e-6
    for j in (3, 6, 10):
        hi, lo = s.copy(), s.copy()
        hi[:, j] += step
        lo[:, j] -= step
        fd = (smoothed_derivative(hi, u) - smoothed_derivative(lo, u)) / (2 * step)
        np.testing.assert_allclose(a_s[:, :, j], fd, rtol=1e-5, atol=1e-5)
    for k in range(u.shape[1]):
        hi, lo = u.copy(), u.copy()
        hi[:, k] += step
        lo[:, k] -= step
        fd = (smoothed_derivative(s, hi) - smoothed_derivative(s, lo)) / (2 * step)
        np.testing.assert_allclose(b_s[:, :, k], fd, rtol=1e-5, atol=1e-5)
