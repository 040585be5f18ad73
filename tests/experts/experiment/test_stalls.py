"""The stall probe: gaps of a clock longer than the threshold, longest first."""

from __future__ import annotations

import itertools

import pytest

from experts.experiment.stalls import StallReport, probe_stalls


def _clock(readings: list[float]):
    """A fake clock that returns ``readings`` in turn, then keeps advancing by 1 µs."""
    tail = itertools.count(readings[-1] + 1e-6, 1e-6)
    values = itertools.chain(readings, tail)
    return lambda: next(values)


def test_the_probe_reports_each_gap_past_the_threshold() -> None:
    # 1 µs ticks with a 4 ms and a 2.5 ms gap, and a 0.5 ms gap under the 1 ms threshold
    readings = [0.0, 1e-6, 2e-6, 0.004002, 0.004003, 0.0065030, 0.0065040, 0.0070040, 0.0070050]
    report = probe_stalls(0.01, 1e-3, clock=_clock(readings))
    assert report.stalls == pytest.approx((0.004, 0.0025))
    assert report.count == 2 and report.longest == pytest.approx(0.004)
    assert report.duration >= 0.01
    assert report.describe() == "2 stalls > 1 ms in 0.01 s (longest 4.00 ms)"


def test_no_stall_on_a_steady_clock() -> None:
    report = probe_stalls(0.001, 1e-4, clock=_clock([0.0]))
    assert report.stalls == () and report.longest == 0.0
    assert report.describe() == "0 stalls > 0.1 ms in 0.001 s"


def test_the_real_clock_runs_for_the_asked_time() -> None:
    report = probe_stalls(0.05, 0.01)
    assert 0.05 <= report.duration < 0.5
    assert all(gap > 0.01 for gap in report.stalls)
    assert isinstance(report, StallReport)


BAD = [(0.0, 1e-3, "seconds"), (float("inf"), 1e-3, "seconds"), (1.0, 0.0, "threshold"), (1.0, 2.0, "threshold")]


@pytest.mark.parametrize(("seconds", "threshold", "field"), BAD)
def test_bad_arguments_name_their_field(seconds: float, threshold: float, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        probe_stalls(seconds, threshold)
