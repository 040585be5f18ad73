"""REPRODUCTION.md quotes the generated tables of the studies beyond the paper verbatim (numbers stay true)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PAGE = (ROOT / "REPRODUCTION.md").read_text()


def _rows(name: str) -> list[str]:
    return [line for line in (ROOT / "results" / "paper" / name).read_text().splitlines() if line.startswith("| ")]


@pytest.mark.parametrize("name", ["soft.md", "soft_heldout.md", "adaptive.md"])
def test_each_generated_table_is_quoted(name: str) -> None:
    assert sum(row in PAGE for row in _rows(name)) >= 3, f"REPRODUCTION.md quotes no table of {name}"


def test_the_soft_and_adaptive_tables_are_quoted_whole() -> None:
    soft = _rows("soft.md")
    assert all(row in PAGE for row in soft[:14])  # the scenario-3 table: head, rule, 12 cells
    assert all(row in PAGE for row in _rows("soft_heldout.md"))
    assert all(row in PAGE for row in _rows("adaptive.md"))
    adaptive_table = "\n".join(_rows("adaptive.md"))
    for quoted in ("70.0 [63.3, 75.9]", "74.5 [68.0, 80.0]", "67.0 [60.2, 73.1]"):  # quoted in the findings
        assert quoted in adaptive_table and quoted in PAGE
    readme = (ROOT / "README.md").read_text()
    assert "succeeds in 70.0 % of the runs instead of 24.5 %" in readme and "| 0.5 | adaptive | 70.0" in PAGE


def _realtime() -> dict[tuple[str, str, str], list[str]]:
    """The cells of results/bench_realtime.md by (α, formulation, deadline)."""
    cells = {}
    for line in (ROOT / "results" / "bench_realtime.md").read_text().splitlines():
        if line.startswith("| 0."):
            row = [c.strip() for c in line.strip("|").split("|")]
            cells[(row[0], row[1], row[2])] = row
    return cells


def _span(values: list[str], unit: str = "") -> str:
    numbers = sorted(values, key=float)
    return f"{numbers[0]}–{numbers[-1]}{unit}"


def test_the_real_time_budget_is_quoted_from_its_run() -> None:
    """REPRODUCTION.md and the README row quote results/bench_realtime.md (the budget's maxima, gaps and drops)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text()
    assert "AMD EPYC" in text.splitlines()[0] and "--runs 20 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in text
    cells, alphas = _realtime(), ("0.05", "0.1", "0.3", "0.5")
    soft = [cells[(a, "soft", "20 ms")] for a in alphas]
    hard = [cells[(a, "hard", "20 ms")] for a in alphas]
    fallback = [cells[(a, "fallback", "20 ms")] for a in alphas]
    free_hard = [cells[(a, "hard", "none")] for a in alphas]
    maxima = [r[5].split(" / ")[2] for r in soft + hard + fallback]
    hard_maxima = [r[5].split(" / ")[2] for r in free_hard]
    unanswered = [r[6].replace(" %", "") for r in soft]
    page = " ".join(PAGE.split())
    assert f"took at most {_span(maxima, ' ms')}" in page and f"against {_span(hard_maxima, ' ms')}" in page
    drops = [int(r[8]) for r in soft]
    assert f"drops the payload in {sum(drops)} of 80 runs, both at α = 0.5" in page and drops[:3] == [0, 0, 0]
    differ = [(r[0], r[9].split(" / ")[0], cells[(r[0], "soft", "none")][9].split(" / ")[0]) for r in soft
              if r[9] != cells[(r[0], "soft", "none")][9]]  # fmt: skip
    assert [f"except at α = {a} ({w} against {wo})" in page for a, w, wo in differ] == [True] * len(differ) == [True]
    assert f"leaves {_span(unanswered, ' %')} of the steps unanswered" in page
    assert all(cells[(a, "soft", "none")][6] == "0.00 %" for a in alphas)  # "against none without the budget"
    assert f"replays its plan on {_span([r[6].replace(' %', '') for r in hard], ' %')} of the steps" in page
    assert f"drops {' / '.join(r[8] for r in hard)} times" in page
    assert f"({' / '.join(r[8] for r in fallback)} drops)" in page
    readme = " ".join((ROOT / "README.md").read_text().split())
    ratio = [float(h) / float(s) for h, s in zip(hard_maxima, [r[5].split(" / ")[2] for r in soft], strict=True)]
    row = (
        f"max {_span([r[5].split(' / ')[2] for r in soft], ' ms')}, {_span(unanswered, ' %')} of steps "
        f"unanswered, {sum(drops)} drops in 80 runs | hard game, no deadline: max {_span(hard_maxima, ' ms')}, "
        f"{_span([r[6].replace(' %', '') for r in free_hard], ' %')} | {min(ratio):.1f}–{max(ratio):.1f}× |"
    )
    assert row in readme
