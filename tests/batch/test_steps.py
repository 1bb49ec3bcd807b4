"""Step identities: their keys are the cache's and the results' step names, and parse back."""

from __future__ import annotations

import pytest

from sysid.batch import StepId


@pytest.mark.parametrize(
    ("step", "key"),
    [
        (StepId.ingest("circle"), "ingest:circle"),
        (StepId.fit("generic_x", "greybox"), "fit:generic_x/greybox"),
        (StepId.fit("generic_x-rates", "nn-deep"), "fit:generic_x-rates/nn-deep"),
        (StepId.validate("B2_circle_rep1"), "validate:B2_circle_rep1"),
        (StepId.compare("generic_x"), "compare:generic_x"),
        (StepId.report(), "report"),
        (StepId.ingest("odd:name"), "ingest:odd:name"),
    ],
)
def test_step_id_key_is_the_cache_key_and_parses_back(step, key):
    assert step.key == key
    assert StepId.parse(key) == step
    assert StepId.parse(step.key).key == key


def test_unknown_step_kind_is_an_error():
    with pytest.raises(ValueError, match="unknown step kind 'fitt'"):
        StepId.parse("fitt:generic_x/linear")
