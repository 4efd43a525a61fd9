"""bench/repeat.py --parts: the pose stage's parts are timed per tick and the wrappers go again."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from guidenav.errors import GuideNavError
from guidenav.eval.benchmarks import tick_parts
from guidenav.eval.benchmarks.tick_parts import TickParts, instrumented
from guidenav.localization.fine import route_measurement


class _Clock:
    """The timers' clock, moved on by the fakes' work: the figures are exact, whatever the load."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def spend(self, seconds: float) -> None:
        self.now += seconds


CLOCK = _Clock()


class _Measurer:
    def __init__(self, pnp_s: float) -> None:
        self.pnp_s = pnp_s

    def _solve(self) -> str:
        CLOCK.spend(0.004)  # matching
        return route_measurement.solve_pnp(self.pnp_s)

    def _heading(self) -> str:
        CLOCK.spend(0.003)
        return "heading"

    def verify(self) -> None:
        return None


def _pipeline(measurer: _Measurer) -> SimpleNamespace:
    extractor = SimpleNamespace(extract=lambda image: CLOCK.spend(0.002))
    fine = SimpleNamespace(measurer=measurer)
    return SimpleNamespace(navigation=SimpleNamespace(fine=fine, extractor=extractor))


def test_parts_are_timed_apart_and_the_wrappers_are_removed(monkeypatch):
    monkeypatch.setattr(tick_parts, "time", SimpleNamespace(perf_counter=CLOCK))
    monkeypatch.setattr(route_measurement, "solve_pnp", lambda seconds: CLOCK.spend(seconds) or "pnp")
    original_pnp = route_measurement.solve_pnp
    measurer = _Measurer(0.006)
    pipeline = _pipeline(measurer)
    extract = pipeline.navigation.extractor.extract
    parts = TickParts()
    with instrumented(pipeline, parts):
        for tick in range(20):
            parts.start_tick()
            pipeline.navigation.extractor.extract(None)
            assert measurer._solve() == "pnp"
            if tick % 10 == 9:  # the heading on the slowest tenth of the ticks
                measurer._heading()
            parts.end_tick(30.0 if tick % 10 == 9 else 15.0)
    assert route_measurement.solve_pnp is original_pnp
    assert pipeline.navigation.extractor.extract is extract
    assert "_solve" not in vars(measurer) and "_heading" not in vars(measurer)
    summary = parts.summary()
    assert summary["ticks"] == 20
    slow, typical = summary["ge_p95"], summary["le_p50"]
    assert slow["heading_calls"] == 1.0 and typical["heading_calls"] == 0.0
    # the PnP's time is not counted as matching
    assert summary["all"]["pnp_ms"] == pytest.approx(6.0)
    assert summary["all"]["matching_ms"] == pytest.approx(4.0)
    assert "ticks >= p95" in tick_parts.table(summary)
    # were the heading free, the slowest ticks would lose its 3 ms; a part that never ran changes nothing
    without = summary["p95_without_ms"]
    assert without["heading"] == pytest.approx(summary["tick_p95_ms"] - 3.0)
    assert without["verify"] == pytest.approx(summary["tick_p95_ms"])


def test_a_route_without_a_metric_path_has_no_parts():
    no_path = SimpleNamespace(navigation=None)
    with pytest.raises(GuideNavError, match="route-frame"), instrumented(no_path, TickParts()):
        pass
