"""Smoke runs of the RL commands on tiny budgets: each writes its curve and a model that ``hrc evaluate`` reads."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from training.cli import main
from training.deploy import load_controller

ENV = ["--humans", "goal_seeking=1", "--obstacles", "1"]


def rows(path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.open()))


@pytest.mark.parametrize(("algo", "steps"), [("ppo", 4_096), ("sac", 1_100), ("marl", 4_096)])
def test_sb3_runs_log_a_curve_and_resume(tmp_path, algo, steps):
    out = tmp_path / algo
    args = ["sb3", "--algo", algo, "--total-steps", str(steps), "--num-envs", "8", "--out", str(out), *ENV]
    assert main(args) == 0
    assert (out / "model.zip").is_file() and rows(out / "log.csv")
    controller = load_controller(out / "model.zip")  # a model evaluates like any policy file (marl: as the robot)
    action = controller.act(np.zeros(28, np.float32))
    assert action.shape == (2,) and np.all(np.isfinite(action)) and controller.obs_dim == 28
    assert controller.meta["shared_by_both_agents"] == (algo == "marl")
    before = len(rows(out / "log.csv"))
    assert main([*args[:4], str(2 * steps), *args[5:]]) == 0  # continues from model.zip to the new budget
    assert len(rows(out / "log.csv")) > before


def test_ppo_command_trains_resumes_and_exports(tmp_path):
    out = tmp_path / "ppo"
    args = ["ppo", "--total-steps", "1024", "--num-envs", "16", "--rollout-steps", "16", "--minibatches", "4",
            "--hidden", "16", "16", "--critic-hidden", "16", "--checkpoint-every", "1",
            "--out", str(out), *ENV]  # fmt: skip
    assert main(args) == 0
    assert [int(r["update"]) for r in rows(out / "log.csv")] == [1, 2, 3, 4]
    assert main([*args[:2], "2048", *args[3:]]) == 2  # another budget is another config: refused, not mixed
    policy = load_controller(out / "policy.npz", env_id="hrc_env/PayloadCarry-v1")
    assert policy.meta["rl"]["update"] == 4 and policy.meta["rl_env"]["humans"] == [["goal_seeking", 1.0]]
