"""The README's imitation table states what the stored evaluation measured (numbers in the docs stay true)."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _readme_rows() -> dict[str, list[str]]:
    text = (ROOT / "README.md").read_text()
    block = text[text.index("| controller | success [%] (95 % CI) | goal [%]") :]
    rows = {}
    for line in block.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def test_readme_imitation_table_matches_the_stored_evaluation():
    stored = json.loads((ROOT / "results" / "imitation" / "evaluation_test600.json").read_text())
    assert stored["seeds"] == [1_000_000, 1_000_600]
    summary = stored["summary"]
    rows = _readme_rows()
    assert set(rows) == {
        "expert",
        "bc_mixed",
        "bc_deep",
        "bc_mixed+filter",
        "bc_deep+filter",
        "formation+filter",
        "expert+filter",
    }
    for name, cells in rows.items():
        s = summary[name]
        assert s["episodes"] == 600
        success = re.fullmatch(r"([\d.]+) \(([\d.]+)–([\d.]+)\)", cells[0])
        assert success is not None, cells[0]
        assert [float(x) for x in success.groups()] == [
            round(100 * s[k], 1) for k in ("success", "success_low", "success_high")
        ], name
        assert float(cells[1]) == round(100 * s["reached_goal"], 1), name
        assert float(cells[2]) == round(s["mean_distance_error"], 4), name


def test_readme_paired_counts_match_the_stored_evaluation():
    stored = json.loads((ROOT / "results" / "imitation" / "evaluation_test600.json").read_text())
    text = " ".join((ROOT / "README.md").read_text().split())
    mixed = stored["paired_with_expert"]["bc_mixed+filter"]["reached_goal"]
    deep = stored["paired_with_expert"]["bc_deep+filter"]["reached_goal"]
    assert f"{mixed['only_it']} episodes only it finishes, {mixed['only_expert']} only the expert" in text
    assert f"p = {mixed['p_value']:.2f}" in text
    assert f"exactly the expert's goal rate ({deep['only_it']} / {deep['only_expert']})" in text
    summary = stored["summary"]
    ratio = summary["bc_mixed+filter"]["reached_goal"] / summary["expert"]["reached_goal"]
    assert f"reaches {round(100 * ratio)} % of the expert's goal rate" in text
