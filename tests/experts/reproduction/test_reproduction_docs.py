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
"""Columns of a row of the scenario-3 table of results/bench_realtime.md."""
HELD_UNANSWERED, HELD_HITS, HELD_DROPS, HELD_SUCCESS, HELD_GOAL = 6, 7, 9, 11, 12
"""Columns of a row of its held-out table."""


def _held_out() -> dict[tuple[str, str], list[str]]:
    """The rows of the held-out table of results/bench_realtime.md by (formulation, late answer)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text().split("## Held-out episodes")[1]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    return {(r[0], r[2]): r for r in rows[1:]}  # after the head (the rule starts "|-")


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
    iterate_maxima = [r[TIMES].split(" / ")[2] for r in soft + hard + fallback]
    hard_maxima = [r[TIMES].split(" / ")[2] for r in free_hard]
    page = " ".join(PAGE.split())
    assert f"took at most {_span(maxima, ' ms')} ({_span(iterate_maxima, ' ms')} with the iterate answer)" in page
    assert f"against {_span(hard_maxima, ' ms')}" in page
    shares = [100 * int(r[ITERATES]) / int(r[HITS]) for r in soft]
    assert f"answers {min(shares):.0f}–{max(shares):.0f} % of its late steps with a feasible iterate" in page
    drops = [int(r[DROPS]) for r in soft]
    assert f"drops the payload in {sum(drops)} of 80 runs, all at α = 0.5" in page and drops[:3] == [0, 0, 0]
    assert f"leaves {_span(col(soft, UNANSWERED), ' %')} of the steps unanswered" in page
    assert all(r[UNANSWERED] == "0.00 %" for r in free_soft)  # "against none without the budget"
    assert f"leaves {_span(col(soft_plan, UNANSWERED), ' %')} of the soft game's steps unanswered" in page
    assert f"drops {' / '.join(col(soft_plan, DROPS))} times" in page
    assert f"leaves {_span(col(hard, UNANSWERED), ' %')} unanswered" in page
    assert f"drops {' / '.join(col(hard, DROPS))} times ({' / '.join(col(hard_plan, DROPS))} with the plan)" in page
    assert (f"`fallback` drops {' / '.join(col(fallback, DROPS))} times ({' / '.join(col(fallback_plan, DROPS))} "
            "with the plan)") in page  # fmt: skip
    held = _held_out()
    late = [held[(f, a)] for f in ("hard", "soft", "fallback") for a in ("iterate", "plan")]
    hit = [100 * int(r[HELD_HITS]) / int(r[4]) for r in late]
    assert f"the budget is hit on {min(hit):.0f}–{max(hit):.0f} % of them" in page
    iterate, plan = late[0::2], late[1::2]

    def held_span(table: list[list[str]], index: int, unit: str = "") -> str:
        return _span([r[index].split(" / ")[0].replace(" %", "") for r in table], unit)

    slowest = [r[5].split(" / ")[2] for r in iterate]
    assert (f"leaves {held_span(iterate, HELD_UNANSWERED, ' %')} of the steps unanswered against "
            f"{held_span(plan, HELD_UNANSWERED, ' %')} with the plan, drops the payload "
            f"{held_span(iterate, HELD_DROPS)} times against {held_span(plan, HELD_DROPS)}, and reaches the goal in "
            f"{held_span(iterate, HELD_GOAL)} episodes against {held_span(plan, HELD_GOAL)} "
            f"({held_span([held[(f, '–')] for f in ('hard', 'soft', 'fallback')], HELD_GOAL)} without the budget); "
            f"its slowest step took {_span(slowest, ' ms')}") in page  # fmt: skip
    # "in every cell of the scenario-3 table the iterate answer leaves fewer steps unanswered, drops no more often
    # and succeeds as often or more than the plan answer"
    pairs = [*zip(soft + hard + fallback, soft_plan + hard_plan + fallback_plan, strict=True)]
    for i, p in pairs:
        assert float(i[UNANSWERED][:-2]) < float(p[UNANSWERED][:-2]) and int(i[DROPS]) <= int(p[DROPS]), i
        assert int(i[SUCCESS].split(" / ")[0]) >= int(p[SUCCESS].split(" / ")[0]), i
    # "on the held-out episodes it leaves fewer unanswered, drops no more often and reaches the goal more often,
    # and succeeds in fewer episodes in two of the three formulations (...)"
    fewer = []
    for i, p in zip(iterate, plan, strict=True):
        assert float(i[HELD_UNANSWERED][:-2]) < float(p[HELD_UNANSWERED][:-2])
        assert int(i[HELD_DROPS]) <= int(p[HELD_DROPS])
        assert int(i[HELD_GOAL].split(" / ")[0]) > int(p[HELD_GOAL].split(" / ")[0])
        ours, theirs = (int(r[HELD_SUCCESS].split(" / ")[0]) for r in (i, p))
        if ours < theirs:
            fewer.append(f"`{i[0]}`: {ours} against {theirs}")
    assert len(fewer) == 2 and f"in two of the three formulations ({', '.join(fewer)})" in page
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
