"""Behaviour cloning into a stable-baselines3 PPO actor, then PPO fine-tuning on ``hrc_env/PayloadCarry-v0``.

    python scripts/bc_to_ppo.py --dataset hrc/payload-carry/expert-v0 --timesteps 20000 --out results/ppo

Steps: load the demonstrations, build a PPO whose actor's *mean* action is cloned from them (small initial
``log_std``, actions in [-1, 1]), save it, reload it with ``PPO.load`` (what a user would do), evaluate it in
closed loop, fine-tune it with ``model.learn``, and evaluate again on the same held-out seeds.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO

from hrc_env import ENV_ID
from training.data import load_demonstrations
from training.episodes import EpisodeDistribution, EpisodeRunner
from training.sb3 import SB3Policy, bc_ppo


def closed_loop(model: PPO, episodes: int, seed: int) -> dict[str, float]:
    runner = EpisodeRunner(EpisodeDistribution(humans=(("virtual_target", 1.0),)))
    records = [runner.run(runner.distribution.draw(seed + k), SB3Policy(model), label=False) for k in range(episodes)]
    keys = ("success", "reached_goal", "mean_distance_error", "robot_effort")
    return {k: float(np.mean([r.metrics[k] for r in records])) for k in keys}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="hrc/payload-carry/expert-v0")
    parser.add_argument("--root", default=None, help="Minari datasets directory")
    parser.add_argument("--out", default="results/ppo")
    parser.add_argument("--bc-epochs", type=int, default=100)
    parser.add_argument("--timesteps", type=int, default=20000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demos = load_demonstrations(args.dataset, root=args.root).filter("no_unrecovered")
    env = gym.make(ENV_ID, human="virtual_target", alpha=(0.05, 0.5))
    # A small learning rate and few epochs per update: the critic starts untrained, large early updates would
    # wash out the cloned actor before the value estimates are any good.
    model = bc_ppo(env, demos, epochs=args.bc_epochs, seed=args.seed, learning_rate=3e-5, n_epochs=5)
    model.save(out / "ppo_bc")
    model = PPO.load(out / "ppo_bc", env=env)
    report = {"bc": closed_loop(model, args.eval_episodes, 9_000_000)}
    model.learn(total_timesteps=args.timesteps, progress_bar=False)
    model.save(out / "ppo_finetuned")
    report["bc+ppo"] = closed_loop(model, args.eval_episodes, 9_000_000)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
