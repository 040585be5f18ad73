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
