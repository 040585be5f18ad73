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
    """``low–high`` with the unit, or the one value if all are equal."""
    numbers = sorted(values, key=float)
    return f"{numbers[0]}{unit}" if numbers[0] == numbers[-1] else f"{numbers[0]}–{numbers[-1]}{unit}"


TIMES, UNANSWERED, HITS, ITERATES, DROPS, SUCCESS = 6, 7, 8, 9, 10, 11
"""Columns of a row of the scenario-3 table of results/bench_realtime.md."""
HELD_UNANSWERED, HELD_HITS, HELD_DROPS, HELD_SUCCESS, HELD_GOAL = 6, 7, 9, 11, 12
"""Columns of a row of its held-out table."""


def _held_out() -> dict[tuple[str, str], list[str]]:
    """The rows of the held-out table of results/bench_realtime.md by (formulation, late answer)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text().split("## Held-out episodes")[1]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    return {(r[0], r[2]): r for r in rows[1:]}  # after the head (the rule starts "|-")


def _count(row: list[str], share: int, steps: int) -> int:
    """A share of a row's steps (a percentage to two decimals) as a number of steps."""
    return round(float(row[share].replace(" %", "")) * int(row[steps]) / 100)


def _realtime_claims() -> tuple[list[str], str]:
    """What REPRODUCTION.md and the README row say about results/bench_realtime.md, built from the page."""
    cells, alphas = _realtime(), ("0.05", "0.1", "0.3", "0.5")

    def rows(formulation: str, late: str) -> list[list[str]]:
        return [cells[(a, formulation, "none" if late == "–" else "20 ms", late)] for a in alphas]

    def col(table: list[list[str]], index: int) -> list[str]:
        return [r[index].replace(" %", "") for r in table]

    def maxima(table: list[list[str]]) -> list[str]:
        return [r[TIMES].split(" / ")[2] for r in table]

    soft, soft_plan = rows("soft", "iterate"), rows("soft", "plan")
    hard, hard_plan = rows("hard", "iterate"), rows("hard", "plan")
    fallback, fallback_plan = rows("fallback", "iterate"), rows("fallback", "plan")
    free_soft, free_hard = rows("soft", "–"), rows("hard", "–")
    assert all(r[UNANSWERED] == "0.00 %" for r in free_soft)  # "against none without the budget"
    iterate, plan = soft + hard + fallback, soft_plan + hard_plan + fallback_plan
    drops = [int(r[DROPS]) for r in soft]
    hits, answered = sum(int(r[HITS]) for r in soft), sum(int(r[ITERATES]) for r in soft)
    claims = [
        f"took at most {_span(maxima(iterate + plan), ' ms')} ({_span(maxima(iterate), ' ms')} with the iterate "
        f"answer), against {_span(maxima(free_hard), ' ms')} for the hard game without one",
        f"The soft game runs out of time on {hits} steps and answers {answered} of them with the iterate's plan. "
        f"It leaves {_span(col(soft, UNANSWERED), ' %')} of the steps unanswered, against none without the budget, "
        f"and drops the payload in {sum(drops)} of 80 runs",
        f"leaves {_span(col(soft_plan, UNANSWERED), ' %')} of the soft game's steps unanswered and drops "
        f"{' / '.join(col(soft_plan, DROPS))} times",
        f"The hard game with the iterate answer leaves {_span(col(hard, UNANSWERED), ' %')} unanswered "
        f"({_span(col(free_hard, UNANSWERED), ' %')} without the budget: failing solves of an infeasible game) and "
        f"drops {' / '.join(col(hard, DROPS))} times ({' / '.join(col(hard_plan, DROPS))} with the plan); "
        f"`fallback` leaves {_span(col(fallback, UNANSWERED), ' %')} unanswered and drops "
        f"{' / '.join(col(fallback, DROPS))} times ({' / '.join(col(fallback_plan, DROPS))} with the plan)",
    ]
    total = {
        name: [
            sum(_count(r, UNANSWERED, 5) for r in table),
            sum(int(r[DROPS]) for r in table),
            sum(int(r[SUCCESS].split(" / ")[0]) for r in table),
        ]
        for name, table in (("iterate", iterate), ("plan", plan))
    }
    claims.append(
        f"Over the 12 cells with the budget the iterate answer leaves {total['iterate'][0]} steps unanswered "
        f"against {total['plan'][0]} with the plan, drops the payload {total['iterate'][1]} times against "
        f"{total['plan'][1]}, and succeeds in {total['iterate'][2]} runs against {total['plan'][2]}"
    )
    held = _held_out()
    late = [held[(f, a)] for f in ("hard", "soft", "fallback") for a in ("iterate", "plan")]
    hit = [100 * int(r[HELD_HITS]) / int(r[4]) for r in late]
    held_iterate, held_plan = late[0::2], late[1::2]

    def held_span(table: list[list[str]], index: int, unit: str = "") -> str:
        return _span([r[index].split(" / ")[0].replace(" %", "") for r in table], unit)

    claims.append(
        f"the budget is hit on {min(hit):.1f}–{max(hit):.1f} % of them. There the iterate answer leaves "
        f"{held_span(held_iterate, HELD_UNANSWERED, ' %')} of the steps unanswered against "
        f"{held_span(held_plan, HELD_UNANSWERED, ' %')} with the plan, drops the payload "
        f"{held_span(held_iterate, HELD_DROPS)} times against {held_span(held_plan, HELD_DROPS)}, succeeds in "
        f"{held_span(held_iterate, HELD_SUCCESS)} episodes against {held_span(held_plan, HELD_SUCCESS)} and reaches "
        f"the goal in {held_span(held_iterate, HELD_GOAL)} against {held_span(held_plan, HELD_GOAL)} "
        f"({held_span([held[(f, '–')] for f in ('hard', 'soft', 'fallback')], HELD_GOAL)} without the budget); "
        f"its slowest step took {_span([r[5].split(' / ')[2] for r in held_iterate], ' ms')}"
    )
    soft_maxima, hard_maxima = maxima(soft), maxima(free_hard)
    ratio = [float(h) / float(m) for h, m in zip(hard_maxima, soft_maxima, strict=True)]
    row = (
        f"late steps answered by the iterate's plan: max {_span(soft_maxima, ' ms')}, "
        f"{_span(col(soft, UNANSWERED), ' %')} of steps unanswered, {sum(drops)} drop{'s' * (sum(drops) != 1)} in 80 "
        f"runs | hard game, no deadline: max {_span(hard_maxima, ' ms')}, {_span(col(free_hard, UNANSWERED), ' %')} "
        f"| {min(ratio):.1f}–{max(ratio):.1f}× |"
    )
    return claims, row


def test_the_real_time_budget_is_quoted_from_its_run() -> None:
    """REPRODUCTION.md and the README row quote results/bench_realtime.md (maxima, gaps, drops, both late answers)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text()
    assert "AMD EPYC" in text.splitlines()[0] and "--runs 20 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in text
    claims, row = _realtime_claims()
    page = " ".join(PAGE.split())
    for claim in claims:
        assert claim in page, claim
    assert row in " ".join((ROOT / "README.md").read_text().split())
