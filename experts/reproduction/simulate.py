"""``hrc simulate``: run a paper scenario for one or more α with the game expert and write the results.

It writes, per α, the trajectory (``.npz``, see :func:`hrc_env.metrics.save_trajectory`), a row of metrics and
solver statistics (CSV and JSON), optionally an mp4, and one paper-style figure with every α. ``--controller
formation`` swaps the expert for the simple :class:`experts.baselines.FormationRobot` baseline.
"""

from __future__ import annotations

import argparse
import csv
import json
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from experts.baselines import FormationRobot
from experts.expert import GNEExpert
from hrc_env import payload_carry_v0
from hrc_env.config import TaskConfig
from hrc_env.envs.parallel import PayloadCarryParallelEnv
from hrc_env.humans import GoalSeekingHuman, HumanModel, VirtualTargetHuman
from hrc_env.metrics import save_trajectory
from hrc_env.plotting import plot_runs
from hrc_env.protocol import Policy
from hrc_env.rendering import write_video
from hrc_env.rollout import rollout_parallel

CONTROLLERS = ("game", "formation")


def _seeded(model: HumanModel, seed: int, config: TaskConfig) -> HumanModel:
    """A human model reset once with its own generator (the parallel env does not reset human models)."""
    model.reset(np.random.default_rng(seed), config)
    return model


def _policies(controller: str, scenario: int, seed: int, config: TaskConfig) -> tuple[dict[str, Policy], Any]:
    """The policy of each agent, and the expert (for its statistics) if there is one."""
    expert = None
    if controller == "game":
        expert = GNEExpert(players="both" if scenario != 3 else "robot", config=config)
        policies: dict[str, Policy] = expert.policies() if scenario != 3 else {"robot": expert}
    else:
        policies = {"robot": FormationRobot(config), "human": _seeded(GoalSeekingHuman(), seed, config)}
    if scenario == 3:
        policies["human"] = _seeded(VirtualTargetHuman(), seed, config)
    return policies, expert


def simulate(args: argparse.Namespace) -> int:
    """Run ``--scenario`` for every ``--alpha`` and write results to ``--out``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = TaskConfig()
    runs, rows = [], []
    for alpha in args.alpha:
        beta = alpha if args.beta is None else args.beta
        mode = "rgb_array" if args.video else None
        env = payload_carry_v0.parallel_env(
            scenario=args.scenario,
            config=config,
            alpha=alpha,
            beta=beta,
            render_mode=mode,
            max_cycles=args.max_steps,
        )
        policies, expert = _policies(args.controller, args.scenario, args.seed, config)
        label = f"α = {alpha:g}"
        frames: list = []
        grab = partial(_grab_frame, env, frames) if args.video else None
        trajectory, metrics = rollout_parallel(env, policies, seed=args.seed, label=label, on_step=grab)
        stem = f"scenario{args.scenario}_alpha{alpha:g}"
        save_trajectory(trajectory, out / f"{stem}.npz")
        if args.video:
            write_video(frames, out / f"{stem}.mp4", fps=float(env.metadata["render_fps"]))
        runs.append(trajectory)
        solver = {f"solver_{k}": v for k, v in expert.stats.summary().items()} if expert is not None else {}
        row = {"scenario": args.scenario, "alpha": alpha, "beta": beta, "controller": args.controller}
        rows.append({**row, **metrics, **solver})
        print(f"{label}: " + ", ".join(f"{k}={v:.4g}" for k, v in {**metrics, **solver}.items()))
    figure = out / f"scenario{args.scenario}.png"
    plot_runs(runs, title=f"Scenario {args.scenario} ({args.controller} controller)", path=figure)
    with open(out / f"scenario{args.scenario}_metrics.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / f"scenario{args.scenario}_metrics.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {figure}")
    return 0


def _grab_frame(env: PayloadCarryParallelEnv, frames: list) -> None:
    frames.append(env.render())


def register(parser: argparse.ArgumentParser) -> None:
    """Add the ``hrc simulate`` arguments to ``parser``."""
    parser.add_argument("--scenario", type=int, choices=(1, 2, 3), default=2)
    parser.add_argument("--alpha", type=float, nargs="+", default=[0.05, 0.5])
    parser.add_argument("--beta", type=float, default=None, help="obstacle weight (default: alpha)")
    parser.add_argument("--controller", choices=CONTROLLERS, default="game")
    parser.add_argument("--seed", type=int, default=0, help="seed of the human noise (scenario 3)")
    parser.add_argument("--max-steps", type=int, default=None, help="step budget (default: T_f / dt)")
    parser.add_argument("--out", default="results/simulate")
    parser.add_argument("--video", action="store_true", help="also write an mp4 per run")
    parser.set_defaults(func=simulate)
