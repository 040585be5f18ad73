"""Every Python example of the README runs as written (from the repository root)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.DOTALL)


def test_the_readme_has_examples():
    assert len(BLOCKS) >= 3


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, capsys):
    cwd = os.getcwd()
    os.chdir(ROOT)  # the examples use paths relative to the repository
    try:
        exec(compile(BLOCKS[index], f"README.md example {index}", "exec"), {"__name__": "__readme__"})
    finally:
        os.chdir(cwd)


SOLVER_BENCHMARKS = ("bench_expert", "bench_linear", "bench_safeguards")


def test_solver_benchmark_numbers_are_those_of_their_results_files():
    """Every number in a README benchmark row of the solver's scripts appears in one of those scripts' results."""
    rows = [line for line in (ROOT / "README.md").read_text().splitlines() if line.startswith("| ")]
    checked = 0
    for row in rows:
        cells = [cell.strip() for cell in row.strip("|").split("|")]
        scripts = set(re.findall(r"(bench_\w+)\.py", cells[0])) & set(SOLVER_BENCHMARKS)
        if not scripts:
            continue
        results = " ".join((ROOT / "results" / f"{name}.md").read_text() for name in sorted(scripts))
        text = " ".join(cells[1:])
        values = [float(v) for v in re.findall(r"\d+\.\d+", text)]
        for number, ratio in re.findall(r"(\d+\.\d+)(×?)", text):
            # a ratio not printed by the script must be the quotient of two of the row's numbers
            derived = ratio and any(f"{a / b:.{len(number.split('.')[1])}f}" == number for a in values for b in values)
            assert number in results or derived, f"{number} of the README row {cells[0]!r} is not in results/"
            checked += 1
    assert checked >= 10
