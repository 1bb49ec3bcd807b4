"""The report draws each flight's excitation timeline from the metadata, and only from it."""

from __future__ import annotations

import json

import numpy as np

from sysid.dataset import FlightDataset
from sysid.prep.excitation import excitation_timeline, regressor
from sysid.report import figures
from sysid.report.render import FigureSet, _excitation
from sysid.sim.synthetic import synthetic_flight
from sysid.vehicles import load_vehicle


def _with_excitation(ds: FlightDataset, segment_s: list[float]) -> FlightDataset:
    columns = {c: ds.frame[c].to_numpy() for c in ds.frame.columns}
    reg = regressor(columns, ds.meta.controls.to_json(), load_vehicle("generic_x").to_dict())
    timeline = excitation_timeline(ds.frame["t"].to_numpy(), *reg)
    selection = {"mode": "excited", "kept_s": [segment_s], "segment_s": segment_s}
    meta = ds.meta.replace(excitation=timeline.to_dict(), selection=selection)
    return FlightDataset(ds.frame, meta)


def test_the_data_section_has_one_excitation_figure_per_scored_flight():
    ds, _, _ = synthetic_flight(n=1000, seed=3)
    scored = _with_excitation(ds, [0.0, 9.99])
    piece = FlightDataset(scored.frame.iloc[:500].reset_index(drop=True), scored.meta)
    figs = FigureSet()
    items = _excitation([scored, piece, ds], figs)  # a piece of the same segment, one unscored
    assert len(items) == 1 and items[0]["mode"] == "excited"
    figure = json.loads(figs.items[0]["json"])
    names = [trace.get("name") for trace in figure["data"]]
    assert {"thrust", "roll", "pitch", "yaw"} <= set(names)
    assert any(name and name.endswith("threshold") for name in names)


def test_no_excitation_record_no_figure():
    ds, _, _ = synthetic_flight(n=300, seed=4)
    assert _excitation([ds], FigureSet()) == []


def test_the_figure_draws_the_recorded_scores_unchanged():
    ds, _, _ = synthetic_flight(n=1000, seed=5)
    exc = _with_excitation(ds, [0.0, 9.99]).meta.excitation
    fig = figures.excitation_timeline(exc)
    roll = next(trace for trace in fig.data if trace.name == "roll")
    np.testing.assert_allclose(roll.y, np.asarray(exc.scores["roll"], dtype=np.float32))
