"""REPRODUCTION.md quotes the generated tables of the studies beyond the paper verbatim (numbers stay true)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from experts.deadline import LATE_RESERVE, MIN_ATTEMPT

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


def _realtime(name: str = "bench_realtime.md") -> dict[tuple[str, str, str, str], list[str]]:
    """The cells of a scenario-3 table of ``results/<name>`` by (α, formulation, deadline, late answer)."""
    cells = {}
    for line in (ROOT / "results" / name).read_text().splitlines():
        if line.startswith("| 0."):
            row = [c.strip() for c in line.strip("|").split("|")]
            cells[(row[0], row[1], row[2], row[3])] = row
    return cells


def _times(count: str) -> str:
    """``once``, ``twice`` or ``n times``."""
    return {"1": "once", "2": "twice"}.get(count, f"{count} times")


def _span(values: list[str], unit: str = "") -> str:
    """``low–high`` with the unit, or the one value if all are equal."""
    numbers = sorted(values, key=float)
    return f"{numbers[0]}{unit}" if numbers[0] == numbers[-1] else f"{numbers[0]}–{numbers[-1]}{unit}"


TIMES, UNANSWERED, HITS, ITERATES, DROPS, SUCCESS = 6, 7, 8, 9, 10, 11
"""Columns of a row of the scenario-3 table of results/bench_realtime.md."""
HELD_UNANSWERED, HELD_HITS, HELD_ITERATES, HELD_DROPS, HELD_SUCCESS, HELD_GOAL = 6, 7, 8, 9, 11, 12
"""Columns of a row of its held-out table."""


def _held_out(name: str = "bench_realtime.md") -> dict[tuple[str, str], list[str]]:
    """The rows of the held-out table of ``results/<name>`` by (formulation, late answer)."""
    text = (ROOT / "results" / name).read_text().split("## Held-out episodes")[1]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    return {(r[0], r[2]): r for r in rows[1:]}  # after the head (the rule starts "|-")


def _count(row: list[str], share: int, steps: int) -> int:
    """A share of a row's steps (a percentage to two decimals) as a number of steps."""
    return round(float(row[share].replace(" %", "")) * int(row[steps]) / 100)


def _realtime_claims() -> list[str]:
    """What REPRODUCTION.md says about results/bench_realtime.md, built from the page."""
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
    return claims


def test_the_real_time_budget_is_quoted_from_its_run() -> None:
    """REPRODUCTION.md quotes results/bench_realtime.md (maxima, gaps, drops, both late answers)."""
    text = (ROOT / "results" / "bench_realtime.md").read_text()
    assert "AMD EPYC" in text.splitlines()[0] and "--runs 20 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in text
    page = " ".join(PAGE.split())
    for claim in _realtime_claims():
        assert claim in page, claim


def _default_claims() -> tuple[list[str], str]:
    """What REPRODUCTION.md and the README row say about results/bench_realtime_default.md, built from the page."""
    name = "bench_realtime_default.md"
    cells, held = _realtime(name), _held_out(name)
    default = [cells[(a, "fallback", "none", "–")] for a in ALPHAS]
    budget = [cells[(a, "fallback", "20 ms", "iterate")] for a in ALPHAS]
    paper = [cells[(a, "hard", "none", "–")] for a in ALPHAS]
    held_default, held_budget, held_paper = held[("fallback", "–")], held[("fallback", "iterate")], held[("hard", "–")]

    def col(table: list[list[str]], index: int) -> list[str]:
        return [r[index].replace(" %", "") for r in table]

    def times(table: list[list[str]], which: int) -> list[str]:
        return [r[TIMES].split(" / ")[which] for r in table]

    def success(table: list[list[str]]) -> str:
        return " / ".join(r[SUCCESS].split(" / ")[0] for r in table)

    def held_success(row: list[str]) -> str:
        return row[HELD_SUCCESS].split(" / ")[0]

    # how much longer this machine's steps took than in bench_realtime.md: the hard game's medians, no budget
    fast, fast_held = _realtime(), _held_out()
    slower = [float(n) / float(f) for n, f in zip(times(paper, 0), [fast[(a, "hard", "none", "–")][TIMES].split(
        " / ")[0] for a in ALPHAS], strict=True)]  # fmt: skip
    slower.append(float(held_paper[5].split(" / ")[0]) / float(fast_held[("hard", "–")][5].split(" / ")[0]))
    hits = [100 * int(r[HITS]) / int(r[5]) for r in budget]
    hard_budget = [cells[(a, "hard", "20 ms", "iterate")] for a in ALPHAS]
    held_hard_budget = held[("hard", "iterate")]
    stalls = (ROOT / "results" / name).read_text().split("## Scheduler stalls")[1]
    counts = sorted(int(n) for n in re.findall(r"(\d+) stalls > 1 ms in 30 s", stalls))
    longest = max(re.findall(r"longest (\d+\.\d+) ms", stalls), key=float)
    claims = [
        f"this machine's steps took {min(slower):.1f}–{max(slower):.1f} times as long as in the run above",
        f"drops the payload {' / '.join(col(paper, DROPS))} times and leaves {_span(col(paper, UNANSWERED), ' %')} "
        f"of the steps unanswered. `fallback` drops it {' / '.join(col(default, DROPS))} times and leaves "
        f"{_span(col(default, UNANSWERED), ' %')} unanswered, and succeeds as often: in {success(default)} runs "
        f"against {success(paper)}, and in {held_success(held_default)} held-out episodes against "
        f"{held_success(held_paper)}, {held_default[HELD_DROPS]} drops against {held_paper[HELD_DROPS]}. Its "
        f"slowest steps took {_span(times(default, 2), ' ms')} ({held_default[5].split(' / ')[2]} ms held out)",
        f"{' / '.join(col(default, ITERATES))} of its steps ({held_default[HELD_ITERATES]} held out) are answered by "
        "the plan of the soft game's best iterate",
        f"With the 20 ms budget its slowest step took {_span(times(budget, 2), ' ms')} "
        f"({held_budget[5].split(' / ')[2]} ms held out), and the hard game's {_span(times(hard_budget, 2), ' ms')} "
        f"({held_hard_budget[5].split(' / ')[2]} ms held out): the reserve for the work after a late solve is at "
        f"least {100 * LATE_RESERVE:.0f} % of the budget",
        f"no further attempt starts with less than {100 * MIN_ATTEMPT:.0f} % of the budget left beyond it",
        f"the page's probe saw the scheduler take the CPU away for up to {longest} ms at a time, "
        f"{counts[0]}–{counts[-1]} times in 30 s",
        f"The budget binds on {min(hits):.1f}–{max(hits):.1f} % of the steps "
        f"({100 * int(held_budget[HELD_HITS]) / int(held_budget[4]):.1f} % held out). The late answers, through the "
        f"safety filter, drop the payload {' / '.join(col(budget, DROPS))} times and "
        f"{_times(held_budget[HELD_DROPS])} held out, and succeed in {success(budget)} runs against "
        f"{success(default)} without the budget, and in {held_success(held_budget)} held-out episodes against "
        f"{held_success(held_default)} (goal {held_budget[HELD_GOAL].split(' / ')[0]} against "
        f"{held_default[HELD_GOAL].split(' / ')[0]})",
        f"so {_span(col(budget, UNANSWERED), ' %')} of the steps ({held_budget[HELD_UNANSWERED]} held out) replay a "
        "plan",
        f"the hard game with the budget drops the payload {' / '.join(col(hard_budget, DROPS))} times against "
        f"{' / '.join(col(paper, DROPS))} without",
        f"dropped no payload and left {_span([*col(budget, UNANSWERED), held_budget[HELD_UNANSWERED][:-2]], ' %')} of "
        "its steps unanswered on the slower day above",
    ]
    paper_drops = sum(int(r[DROPS]) for r in paper)
    row = (
        f"| the default (`fallback`, 20 ms budget): max {_span(times(budget, 2), ' ms')} (held-out "
        f"{held_budget[5].split(' / ')[2]} ms), {_span(col(budget, UNANSWERED), ' %')} of steps unanswered, "
        f"{sum(int(r[DROPS]) for r in budget)} drops in {sum(int(r[4]) for r in budget)} runs; held-out: "
        f"{held_budget[HELD_UNANSWERED]}, {held_budget[HELD_DROPS]} drops; without the budget "
        f"(`deadline=None`): {_span(col(default, UNANSWERED), ' %')} unanswered (held-out "
        f"{held_default[HELD_UNANSWERED]}), {sum(int(r[DROPS]) for r in default)} drops (held-out "
        f"{held_default[HELD_DROPS]}) | the paper's expert (hard game, no budget): "
        f"{_span(col(paper, UNANSWERED), ' %')}, {paper_drops} drops; held-out: {held_paper[HELD_UNANSWERED]}, "
        f"{held_paper[HELD_DROPS]} drops | drops {paper_drops} → {sum(int(r[DROPS]) for r in budget)} |"
    )
    return claims, row


ALPHAS = ("0.05", "0.1", "0.3", "0.5")


def test_the_default_expert_is_benchmarked_against_the_papers():
    """results/bench_realtime_default.md, 200 runs per α and 600 held-out episodes, is what the README row and
    REPRODUCTION.md say; the default's numbers in the expert's docstring come from it too."""
    text = (ROOT / "results" / "bench_realtime_default.md").read_text()
    first = text.splitlines()[0]
    assert "AMD EPYC" in first and "--runs 200 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in first
    assert "--heldout 600 --formulations hard fallback --settings none iterate" in first
    cells = _realtime("bench_realtime_default.md")
    assert len(cells) == 16 and all(r[4] == "200" for r in cells.values())
    claims, row = _default_claims()
    page = " ".join(PAGE.split())
    for claim in claims:
        assert claim in page, claim
    assert row in " ".join((ROOT / "README.md").read_text().split())
    docstring = " ".join((ROOT / "experts" / "expert.py").read_text().split())
    realtime = [r[TIMES].split(" / ")[2] for a, r in cells.items() if a[1:3] == ("fallback", "20 ms")]
    held_out = _held_out("bench_realtime_default.md")
    realtime.append(held_out[("fallback", "iterate")][5].split(" / ")[2])
    hard = [r[TIMES].split(" / ")[2] for a, r in cells.items() if a[1:3] == ("hard", "20 ms")]
    hard.append(held_out[("hard", "iterate")][5].split(" / ")[2])
    deadline_doc = " ".join((ROOT / "experts" / "deadline.py").read_text().split())
    slowest = f"slowest step of the real-time expert took {max(realtime, key=float)} ms"
    assert f"{slowest} (the hard game's {max(hard, key=float)} ms)" in deadline_doc  # REALTIME_DEADLINE's docstring
    # the module docstring's defaults: GNEExpert() is the fallback game with the 20 ms budget
    paper_drops = sum(int(cells[(a, "hard", "none", "–")][DROPS]) for a in ALPHAS)
    budget = [r for a, r in cells.items() if a[1:] == ("fallback", "20 ms", "iterate")]
    held = held_out[("fallback", "iterate")]
    unanswered = _span([r[UNANSWERED].replace(" %", "") for r in budget] + [held[HELD_UNANSWERED].replace(" %", "")],
                       " %")  # fmt: skip
    drops = sum(int(r[DROPS]) for r in budget) + int(held[HELD_DROPS])
    assert f"left {unanswered} of the steps unanswered and dropped {'no' if drops == 0 else drops} payload" in docstring
    assert f"where the hard game without a budget dropped {paper_drops} in scenario 3" in docstring
    assert f"its slowest step took {_span(realtime, ' ms')}" in docstring
