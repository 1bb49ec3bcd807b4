"""The networks' numpy evaluation and analytic Jacobians (`sysid.models.nn_jacobians`) equal
torch's."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.models import BansalNN, DeepNN, HybridModel, model_inputs
from sysid.models.nn_jacobians import kinematics_jacobian, mlp_input_jacobian
from sysid.sim.synthetic import synthetic_flight

# the Jacobians of any weights will do: a few one-step epochs, the grey-box by equation error
FAST = {"max_epochs": 3, "n_threads": 1, "rollout_steps": 0}
FAMILIES = {
    "nn-bansal": lambda: BansalNN(hidden=(12,), **FAST),
    "nn-deep": lambda: DeepNN(hidden=(10, 9, 8), **FAST),
    "hybrid": lambda: HybridModel(hidden=(12,), greybox={"objective": "equation"}, **FAST),
}


@pytest.fixture(scope="module")
def fitted():
    """Each family fitted once, and the held-out flight."""
    train = [synthetic_flight(n=800, seed=s)[0] for s in (1, 2)]
    models = {name: make().fit(train) for name, make in FAMILIES.items()}
    return models, synthetic_flight(n=300, seed=7)[0]


@pytest.mark.parametrize("family", sorted(FAMILIES))
@pytest.mark.parametrize("sharpness", [None, 10.0, 300.0])
def test_analytic_jacobians_equal_autograd(fitted, family, sharpness):
    models, held = fitted
    model = models[family]
    s, u = held.states()[::3].copy(), model_inputs(model, held)[::3].copy()
    if sharpness is None:
        a, b = model.jacobians(s, u)
    else:
        a, b = model.smoothed_jacobians(s, u, sharpness)
    model._sharpness = sharpness  # the autograd reference of the same (smoothed) network
    try:
        a_ref, b_ref = model._autograd_jacobians(s, u)
    finally:
        model._sharpness = None
    if family == "hybrid":  # the reference is the net part alone; add the physics'
        a_phys, b_phys = model.physics_.jacobians(s, u[:, model._physics_index])
        a_ref = a_ref + a_phys
        b_ref = b_ref.copy()
        b_ref[:, :, model._physics_index] += b_phys
    scale = max(np.abs(a_ref).max(), np.abs(b_ref).max())
    np.testing.assert_allclose(a, a_ref, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-10 * scale)
    assert np.abs(b).max() > 0  # the nets' part is there


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_numpy_derivative_equals_the_torch_one(fitted, family):
    import torch

    models, held = fitted
    model = models[family]
    s, u = held.states()[::3].copy(), model_inputs(model, held)[::3].copy()
    with torch.no_grad():
        reference = model._torch_derivative(torch.tensor(s), torch.tensor(u)).numpy()
    base = model._base_derivative(s, u)
    reference = reference if base is None else reference + base
    np.testing.assert_allclose(model.derivative(s, u), reference, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        model.derivative_one(s[5], u[5]), reference[5], rtol=1e-12, atol=1e-12
    )


def test_mlp_jacobian_is_the_finite_difference_of_the_softplus_net():
    rng = np.random.default_rng(0)
    layers = [
        (rng.normal(size=(5, 3)), rng.normal(size=5)),
        (rng.normal(size=(2, 5)), rng.normal(size=2)),
    ]
    nets = [(np.array([0, 2, 3]), layers)]
    x = rng.normal(size=(4, 4))
    beta = 2.0

    def forward(row: np.ndarray) -> np.ndarray:
        h = layers[0][0] @ row[[0, 2, 3]] + layers[0][1]
        return layers[1][0] @ (np.logaddexp(0.0, beta * h) / beta) + layers[1][1]

    jac = mlp_input_jacobian(nets, x, beta)
    eps = 1e-6
    for i in range(len(x)):
        fd = np.column_stack(
            [(forward(x[i] + eps * e) - forward(x[i] - eps * e)) / (2 * eps) for e in np.eye(4)]
        )
        np.testing.assert_allclose(jac[i], fd, atol=1e-8)
    assert np.all(jac[:, :, 1] == 0.0)  # a feature the net does not read


def test_kinematics_jacobian_is_the_finite_difference_of_the_kinematics():
    from sysid.frames import euler_rate_matrix

    rng = np.random.default_rng(1)
    s = rng.normal(scale=0.5, size=(3, 12))

    def kin(row: np.ndarray) -> np.ndarray:
        out = np.zeros(12)
        out[0:3] = row[3:6]
        out[6:9] = euler_rate_matrix(row[6:7], row[7:8])[0] @ row[9:12]
        return out

    jac = kinematics_jacobian(s)
    eps = 1e-6
    for i in range(len(s)):
        fd = np.column_stack(
            [(kin(s[i] + eps * e) - kin(s[i] - eps * e)) / (2 * eps) for e in np.eye(12)]
        )
        np.testing.assert_allclose(jac[i], fd, atol=1e-8)
