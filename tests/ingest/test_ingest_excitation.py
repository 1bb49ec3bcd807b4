"""`sysid ingest --select`, the excitation record in the metadata, and `sysid inspect`'s table."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.cli import main
from sysid.errors import IngestError
from sysid.ingest import IngestOptions, ingest_log
from sysid.sim.export import write_log
from tests.prep.test_excitation import hover_then_figure8


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """One hover-then-figure-eight flight as a mavros bag (PWM) and a PX4 db3 (normalised)."""
    folder = tmp_path_factory.mktemp("excitation")
    ds = hover_then_figure8(rate_hz=250.0)
    params = {"vehicle": {"name": "generic_x"}}
    return {
        fmt: write_log(ds, folder / f"flight.{fmt}", fmt=fmt, topics=topics, params=params)
        for fmt, topics in (("bag", "mavros"), ("db3", "px4_ros2"))
    }


def _ingest(path, select):
    # The flight starts in the air: keep it whole, whatever the flight detection decides.
    return ingest_log(path, IngestOptions(keep_ground=True, select=select, deriv="fd"))


def test_select_excited_drops_the_hover_and_keeps_the_manoeuvre(logs):
    result = _ingest(logs["bag"], "excited")
    kept = [(ds.t_s[0], ds.t_s[-1]) for ds in result.datasets]
    assert len(kept) == 1
    start, end = kept[0]
    assert 8.0 <= start <= 11.0 and end >= 21.0  # hover 0-10 s, figure eight 10-22 s
    assert any("0.00-" in line and "not excited" in line for line in result.summary.dropped)
    selection = result.datasets[0].meta.selection
    assert selection["mode"] == "excited"
    assert selection["kept_s"] == [[pytest.approx(start, abs=0.01), pytest.approx(end, abs=0.01)]]


def test_select_all_keeps_everything_and_records_it(logs):
    result = _ingest(logs["bag"], "all")
    (ds,) = result.datasets
    assert ds.t_s[0] < 0.1 and ds.t_s[-1] > 21.9
    assert ds.meta.selection["mode"] == "all"
    exc = ds.meta.excitation
    assert exc is not None and exc.axes == ("thrust", "roll", "pitch", "yaw")
    assert len(exc.t_start_s) == len(exc.scores["roll"]) == len(exc.condition_number)
    assert exc.summary["roll"]["excited_fraction"] > 0.3
    assert not any("not excited" in line for line in result.summary.dropped)


def test_the_timeline_is_the_same_in_pwm_and_in_normalised_commands(logs):
    a = _ingest(logs["bag"], "all").datasets[0].meta.excitation
    b = _ingest(logs["db3"], "all").datasets[0].meta.excitation
    np.testing.assert_allclose(a.t_start_s, b.t_start_s, atol=0.02)
    for axis in a.axes:
        sa, sb = np.array(a.scores[axis], float), np.array(b.scores[axis], float)
        # PWM is rounded to 1 us: 3e-4 RMS of quantisation noise at most.
        np.testing.assert_allclose(sa, sb, rtol=0.05, atol=5e-4)


def test_an_unknown_select_mode_is_a_clear_error(logs):
    with pytest.raises(IngestError, match="--select 'best': use one of all, excited"):
        _ingest(logs["bag"], "best")


def test_inspect_shows_the_excitation_per_axis(logs, capsys):
    assert main(["inspect", str(logs["db3"])]) == 0
    text = capsys.readouterr().out
    assert "excitation" in text
    for axis in ("thrust", "roll", "pitch", "yaw"):
        assert axis in text
    assert "best window" in text


def test_ingest_select_excited_on_the_command_line(logs, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["ingest", str(logs["db3"]), "-o", str(out), "--keep-ground", "--deriv", "fd",
                 "--select", "excited"]) == 0  # fmt: skip
    assert "not excited on any axis" in capsys.readouterr().out
