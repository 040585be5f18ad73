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


def test_the_slow_cpu_budget_is_quoted_from_its_run() -> None:
    """The deadline's failure on a slower CPU: REPRODUCTION.md and the README quote bench_realtime_epyc.md."""
    text = (ROOT / "results" / "bench_realtime_epyc.md").read_text()
    assert "AMD EPYC" in text.splitlines()[0] and "--runs 20 --alphas 0.05 0.1 0.3 0.5 --deadline 0.02" in text
    cells = {}
    for line in text.splitlines():
        if line.startswith("| 0."):
            row = [c.strip() for c in line.strip("|").split("|")]
            cells[(row[0], row[1], row[2])] = row
    soft = {alpha: cells[(alpha, "soft", "20 ms")] for alpha in ("0.3", "0.5")}
    free = {alpha: cells[(alpha, "soft", "none")] for alpha in ("0.3", "0.5")}
    page = " ".join(PAGE.split())
    assert f"{soft['0.3'][6].replace(' %', '')} % and {soft['0.5'][6].replace(' %', '')} % of the steps" in page
    assert f"the payload drops in {soft['0.3'][8]} and {soft['0.5'][8]} of the 20 runs" in page
    assert all(free[a][6] == "0.00 %" and free[a][8] == "0" for a in free)  # "answers every step and drops none"
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert f"{soft['0.5'][8]} drops in 20 runs at α = 0.5, none without it" in readme
    # the budget is harmless below α = 0.3 on that CPU and harmful from it on
    assert cells[("0.1", "soft", "20 ms")][8] == "0" and int(soft["0.3"][8]) > 0
