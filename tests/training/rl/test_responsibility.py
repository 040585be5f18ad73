"""The responsibility table: the GNE expert's human does less at α = 0.05 than at 0.5; a MARL policy runs."""

from __future__ import annotations

from training.cli import main
from training.rl.responsibility import markdown, responsibility_rows


def test_the_expert_shows_the_asymmetry_and_a_shared_policy_is_measured_alike(tmp_path):
    out = tmp_path / "marl"
    assert main(["sb3", "--algo", "marl", "--total-steps", "2048", "--num-envs", "8", "--out", str(out)]) == 0
    rows = responsibility_rows(out / "model.zip")
    expert = {r["alpha"]: r for r in rows if r["controller"] == "GNE expert"}
    assert expert[0.05]["human_effort_share"] < expert[0.5]["human_effort_share"]  # the robot carries more at 0.05
    assert expert[0.05]["goal_reached"] == expert[0.5]["goal_reached"] == 1.0
    assert {r["controller"] for r in rows} == {"GNE expert", "MARL (shared PPO)"} and len(rows) == 4
    assert markdown(rows).count("\n") == len(rows) + 1
