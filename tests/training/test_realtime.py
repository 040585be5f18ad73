"""The held-out real-time benchmark: its rows count what the expert's statistics count, and bad input is named."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hrc_env.config import TaskConfig
from training.episodes import REPLAYED, STATUS, EpisodeRunner
from training.realtime import HELD_OUT, realtime_heldout, realtime_heldout_markdown

# no obstacle slot: the expert builds (and, on a fresh cache, compiles) the obstacle-free games only
SHORT = dataclasses.replace(HELD_OUT, obstacles=(0, 0), max_steps=6, config=TaskConfig(max_obstacles=0))
SEEDS = range(1_000_000, 1_000_003)  # the first held-out seeds: both humans


def test_rows_pool_the_experts_own_counts_per_setting(monkeypatch) -> None:
    seen: list[tuple] = []
    original = EpisodeRunner.run

    def spy(self, spec, robot=None, **kwargs):
        record = original(self, spec, robot, **kwargs)
        e = self.expert
        m = record.metrics
        seen.append((e.obstacles, e.deadline, e.anytime, e.stats.steps, m["success"], m["reached_goal"], m["dropped"]))
        assert len(e.stats.prime_times) == (e.deadline is not None)  # GNEExpert.prime, before the loop
        if e.deadline is not None:  # the first step is the primed one's answer: converged, whatever the budget
            assert record.solver_status[0] == STATUS["converged"]
        # the records' per-step codes name what the expert's statistics count
        codes = record.solver_status[record.solver_status != STATUS["none"]]
        assert (codes == STATUS["late_iterate"]).sum() == e.stats.late_iterates
        assert (codes == STATUS["fallback"]).sum() == e.stats.fallbacks
        assert np.isin(codes, REPLAYED).sum() == e.stats.fallbacks + e.stats.unrecovered + e.stats.braked
        return record

    monkeypatch.setattr(EpisodeRunner, "run", spy)
    # 1 µs: every solve runs out of time, so every step is a deadline hit (answered by an iterate or not)
    settings = [("hard", None, True), ("soft", 1e-6, True), ("soft", 1e-6, False)]
    rows = realtime_heldout(settings, SEEDS, SHORT)
    assert [(r["obstacles"], r["deadline"], r["anytime"]) for r in rows] == settings
    for row, setting in zip(rows, settings, strict=True):
        mine = [s for s in seen if s[:3] == setting]
        assert row["episodes"] == len(mine) == 3 and row["steps"] == sum(s[3] for s in mine) > 0
        assert 0 <= row["step_median"] <= row["step_p99"] <= row["step_max"]
        assert (row["success"], row["goal"], row["drops"]) == tuple(sum(s[i] for s in mine) for i in (4, 5, 6))
    free, iterate, plan = rows
    assert free["deadline_hits"] == free["late_iterates"] == 0 and free["unanswered"] == 0.0
    # every step but each episode's first (primed, before the loop) runs out of its 1 µs
    assert iterate["deadline_hits"] == plan["deadline_hits"] == plan["steps"] - 3 == iterate["steps"] - 3
    # past the primed steps it brakes or replays, never its own game
    assert plan["late_iterates"] == 0 and plan["unanswered"] == pytest.approx(1 - 3 / plan["steps"])
    assert iterate["late_iterates"] > 0 and iterate["unanswered"] < 1.0
    assert iterate["unanswered"] == pytest.approx(1 - (iterate["late_iterates"] + 3) / iterate["steps"])
    table = realtime_heldout_markdown(rows)
    assert table.count("\n") == 5 and "| soft | 0.001 ms | iterate | 3 |" in table
    assert "| hard | none | – | 3 |" in table


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="seeds"):
        realtime_heldout([("hard", None, True)], [], SHORT)
    with pytest.raises(ValueError, match="obstacles must be one of"):
        realtime_heldout([("elastic", None, True)], SEEDS, SHORT)
    with pytest.raises(ValueError, match="anytime must be a bool"):
        realtime_heldout([("hard", 0.02, "yes")], SEEDS, SHORT)
