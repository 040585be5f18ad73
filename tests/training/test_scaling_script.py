"""``scripts/generate_dataset.py --scaling``: the throughput benchmark prints every row and restores the expert."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import experts.expert

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "generate_dataset.py"


def test_the_scaling_benchmark_prints_its_rows_and_restores_the_expert_default(capsys):
    spec = importlib.util.spec_from_file_location("generate_dataset", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    default = experts.expert.EXPERT_SOLVER
    module.scaling(1, warm_cap=0)
    assert experts.expert.EXPERT_SOLVER is default
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| ")]
    assert [r.split("|")[1].strip() for r in rows[1:]] == ["1", "2", "1, warm cap 0", "1, again"]
    steps = {r.split("|")[2].strip() for r in rows[1:]}
    assert len(steps) == 1 and int(steps.pop()) > 0  # the same episode in every row
