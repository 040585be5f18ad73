"""The baseline sweep: every method's command line parses, runs resume, logs are collected into curves."""

from __future__ import annotations

import csv

import pytest

from training.cli import build_parser
from training.rl.baselines import BASELINES, argv, collect, run_baselines


@pytest.mark.parametrize("method", sorted(BASELINES))
def test_every_method_is_a_valid_command_line(method, tmp_path):
    words = argv(method, 3, tmp_path, init="net.pt", dataset="hrc/x/y-v0")
    args = build_parser(words[0], words[1:]).parse_args(words[1:])
    assert args.seed == 3 and args.out == str(tmp_path / method / "seed3")
    if method == "bc_ppo":
        assert args.init == "net.pt" and args.dataset == "hrc/x/y-v0"
    if method.startswith("ppo_"):  # the longer scratch recipe, with or without final approaches
        assert (args.total_steps, args.curriculum_steps, args.success_bonus) == (12_000_000, 8_000_000, 300.0)
        assert args.final_log_std == -3.0 and args.approach_share == (0.25 if method == "ppo_approach" else 0.0)


def test_a_sweep_runs_every_seed_and_collects_the_curves(tmp_path):
    calls = []

    def fake_main(words):  # a run writes its log, as hrc does
        calls.append(words)
        out = tmp_path / "runs" / words[words.index("--out") + 1].split("runs/")[1]
        out.mkdir(parents=True, exist_ok=True)
        with (out / "log.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["steps", "episode_safe"])
            writer.writerows([[1000, 0.1], [2000, 0.5]])
        return 0

    runs = run_baselines(["ppo", "sb3_sac"], [0, 1], tmp_path / "runs", main=fake_main)
    assert len(calls) == 4 and [len(v) for v in runs.values()] == [2, 2]
    figure = collect(runs, tmp_path / "results")
    assert figure.is_file() and (tmp_path / "results" / "sb3_sac" / "seed1.csv").is_file()
    with pytest.raises(ValueError, match="method must be one of"):
        argv("dqn", 0, tmp_path, "", "")


def test_collecting_one_method_keeps_the_curves_of_the_others(tmp_path, monkeypatch):
    from training.rl import baselines

    for method in ("ppo", "sb3_sac"):
        run = tmp_path / "runs" / method / "seed0"
        run.mkdir(parents=True)
        (run / "log.csv").write_text("steps,episode_safe\n1000,0.1\n2000,0.5\n")
    drawn = []
    monkeypatch.setattr(baselines, "plot_curves", lambda runs, keys, path: drawn.append(sorted(runs)) or path)
    collect({"ppo": [tmp_path / "runs" / "ppo" / "seed0"]}, tmp_path / "results")
    collect({"sb3_sac": [tmp_path / "runs" / "sb3_sac" / "seed0"]}, tmp_path / "results")
    assert drawn == [["ppo"], ["ppo", "sb3_sac"]]
