"""``scripts/bench_realtime.py``: a tiny run of one formulation and one setting prints its rows, its command and
the stall probes.

The hard game keeps it cheap: its kernels are the ones the rest of the suite compiles too.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "bench_realtime.py"


def test_a_selected_formulation_and_setting_give_one_row_per_alpha_and_one_held_out_row(monkeypatch, tmp_path):
    spec = importlib.util.spec_from_file_location("bench_realtime", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path / "bench.md"
    argv = ["bench_realtime.py", "--runs", "1", "--alphas", "0.05", "0.5", "--max-steps", "3", "--heldout", "1",
            "--formulations", "hard", "--settings", "iterate", "--stall-probe", "0.2", "--out", str(out)]  # fmt: skip
    monkeypatch.setattr(sys, "argv", argv)
    module.main()
    text = out.read_text()
    assert "--formulations hard --settings iterate --stall-probe 0.2" in text  # the command that reproduces the page
    stalls = text.split("## Scheduler stalls")[1]
    assert stalls.count("in 0.2 s") == 2 and "before the episodes" in stalls and "after them" in stalls
    scenario, held = text.split("## Held-out episodes")
    rows = [line.split("|")[1:-1] for line in scenario.splitlines() if line.startswith("| 0.")]
    assert [(r[0].strip(), r[1].strip(), r[2].strip(), r[3].strip()) for r in rows] == [
        ("0.05", "hard", "20 ms", "iterate"), ("0.5", "hard", "20 ms", "iterate")]  # fmt: skip
    assert all(r[5].strip() == "3" for r in rows)  # --max-steps
    held_rows = [line.split("|")[1:-1] for line in held.splitlines() if line.startswith("| hard")]
    assert len(held_rows) == 1 and held_rows[0][3].strip() == "1"  # one formulation, one setting, one episode
