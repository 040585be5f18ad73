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
    for number in ("55.5 %", "24.5 %", "69.0 %", "51.0 %"):
        assert number in PAGE
    assert "| 0.5 | adaptive | 55.5 [48.6, 62.2] |" in "\n".join(_rows("adaptive.md"))
