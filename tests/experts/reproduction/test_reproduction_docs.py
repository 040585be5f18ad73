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


def _realtime() -> dict[tuple[str, str, str, str], list[str]]:
    """The cells of results/bench_realtime.md by (α, formulation, deadline, late answer)."""
    cells = {}
    for line in (ROOT / "results" / "bench_realtime.md").read_text().splitlines():
        if line.startswith("| 0."):
            row = [c.strip() for c in line.strip("|").split("|")]
            cells[(row[0], row[1], row[2], row[3])] = row
    return cells


def _span(values: list[str], unit: str = "") -> str:
    numbers = sorted(values, key=float)
    return f"{numbers[0]}–{numbers[-1]}{unit}"


TIMES, UNANSWERED, HITS, ITERATES, DROPS, SUCCESS = 6, 7, 8, 9, 10, 11
"""Columns of a row of results/bench_realtime.md."""


def test_the_real_time_budget_is_quoted_from_its_run() -> None:
    """REPRODUCTION.md and the README row quote results/bench_realtime.md (maxima, gaps, drops, both late answers)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text()
    assert "AMD EPYC" in text.splitlines()[0] and "--runs 20 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in text
    cells, alphas = _realtime(), ("0.05", "0.1", "0.3", "0.5")

    def rows(formulation: str, late: str) -> list[list[str]]:
        return [cells[(a, formulation, "none" if late == "–" else "20 ms", late)] for a in alphas]

    def col(table: list[list[str]], index: int) -> list[str]:
        return [r[index].replace(" %", "") for r in table]

    soft, soft_plan = rows("soft", "iterate"), rows("soft", "plan")
    hard, hard_plan = rows("hard", "iterate"), rows("hard", "plan")
    fallback, fallback_plan = rows("fallback", "iterate"), rows("fallback", "plan")
    free_soft, free_hard = rows("soft", "–"), rows("hard", "–")
    late = soft + soft_plan + hard + hard_plan + fallback + fallback_plan
    maxima = [r[TIMES].split(" / ")[2] for r in late]
    hard_maxima = [r[TIMES].split(" / ")[2] for r in free_hard]
    page = " ".join(PAGE.split())
    assert f"took at most {_span(maxima, ' ms')}" in page and f"against {_span(hard_maxima, ' ms')}" in page
    shares = [100 * int(r[ITERATES]) / int(r[HITS]) for r in soft]
    assert f"answers {min(shares):.0f}–{max(shares):.0f} % of its late steps with a feasible iterate" in page
    drops = [int(r[DROPS]) for r in soft]
    assert f"drops the payload in {sum(drops)} of 80 runs, at α = 0.5" in page and drops[:3] == [0, 0, 0]
    assert f"leaves {_span(col(soft, UNANSWERED), ' %')} of the steps unanswered" in page
    assert all(r[UNANSWERED] == "0.00 %" for r in free_soft)  # "against none without the budget"
    assert col(soft, SUCCESS) == col(free_soft, SUCCESS)  # "its successes are those without it at every α"
    assert f"leaves {_span(col(soft_plan, UNANSWERED), ' %')} of the soft game's steps unanswered" in page
    assert f"drops {' / '.join(col(soft_plan, DROPS))} times" in page
    worse = [(p[SUCCESS].split(" / ")[0], i[SUCCESS].split(" / ")[0]) for p, i in zip(soft_plan, soft, strict=True)
             if p[SUCCESS] != i[SUCCESS]]  # fmt: skip
    assert (f"succeeds less often at three α ({', '.join(p for p, _ in worse[:-1])} and {worse[-1][0]} runs against "
            f"{', '.join(i for _, i in worse[:-1])} and {worse[-1][1]})") in page and len(worse) == 3  # fmt: skip
    assert f"leaves {_span(col(hard, UNANSWERED), ' %')} unanswered" in page
    assert f"drops {' / '.join(col(hard, DROPS))} times ({' / '.join(col(hard_plan, DROPS))} with the plan)" in page
    assert (f"({' / '.join(col(fallback, DROPS))} drops, {' / '.join(col(fallback_plan, DROPS))} with the plan)"
            in page)  # fmt: skip
    for iterate, plan in zip(soft + hard + fallback, soft_plan + hard_plan + fallback_plan, strict=True):
        # "in every cell the iterate answer leaves fewer steps unanswered, drops no more often, succeeds as often"
        assert float(iterate[UNANSWERED][:-2]) < float(plan[UNANSWERED][:-2]), iterate
        assert int(iterate[DROPS]) <= int(plan[DROPS]) and int(iterate[SUCCESS][:2]) >= int(plan[SUCCESS][:2])
    readme = " ".join((ROOT / "README.md").read_text().split())
    soft_maxima = [r[TIMES].split(" / ")[2] for r in soft]
    ratio = [float(h) / float(m) for h, m in zip(hard_maxima, soft_maxima, strict=True)]
    row = (
        f"late steps answered by a feasible iterate: max {_span(soft_maxima, ' ms')}, "
        f"{_span(col(soft, UNANSWERED), ' %')} of steps unanswered, {sum(drops)} drop{'s' * (sum(drops) != 1)} in 80 "
        f"runs | hard game, no deadline: max {_span(hard_maxima, ' ms')}, {_span(col(free_hard, UNANSWERED), ' %')} "
        f"| {min(ratio):.1f}–{max(ratio):.1f}× |"
    )
    assert row in readme
