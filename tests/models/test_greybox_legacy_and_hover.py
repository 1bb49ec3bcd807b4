"""Model folders written before a hyperparameter existed load with the value that reproduces
their fit, and a wrench grey-box's hover input cancels the output-error fit's moment offset."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from sysid.models import ALL_MODELS, load_model
from sysid.models.greybox import _predict
from sysid.sim.synthetic import synthetic_flight
from tests.tune.helpers import truth_greybox


@pytest.fixture
def tiny_network():
    flight = synthetic_flight(n=400, seed=1)[0]
    return ALL_MODELS["nn-bansal"](max_epochs=1, rollout_steps=0, n_threads=1).fit([flight])


def _drop_hyperparameter(folder, key: str) -> None:
    path = folder / "model.json"
    record = json.loads(path.read_text())
    del record["hyperparameters"][key]
    path.write_text(json.dumps(record))


def test_a_greybox_folder_from_before_the_output_error_fit_says_equation_error(tmp_path):
    truth_greybox().save(tmp_path / "old")
    _drop_hyperparameter(tmp_path / "old", "objective")
    assert load_model(tmp_path / "old").objective == "equation"
    assert ALL_MODELS["greybox"]().objective == "output"


def test_a_network_folder_from_before_multi_step_training_says_none(tmp_path, tiny_network):
    tiny_network.save(tmp_path / "old")
    _drop_hyperparameter(tmp_path / "old", "rollout_steps")
    assert load_model(tmp_path / "old").rollout_steps == 0
    assert ALL_MODELS["nn-bansal"]().rollout_steps == 25


def test_the_wrench_hover_input_cancels_the_moment_offset():
    grey = truth_greybox().params_
    p = replace(grey, moment_offset=np.array([0.5, -0.4, 0.2]), collective_gain=1.0)
    columns = ("thrust", "tau_x", "tau_y", "tau_z")
    u = _predict.hover_input(p, "wrench_si", columns)
    s = np.zeros((1, 12))
    alpha = _predict.derivative(p, "wrench_si", columns, s, u[None])[0, 9:12]
    np.testing.assert_allclose(alpha, 0.0, atol=1e-12)
