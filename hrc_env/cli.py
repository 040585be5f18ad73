"""The ``hrc`` command line: one entry point, thin commands over the packages.

``hrc simulate`` runs a paper scenario for one or more α and writes the trajectories, the paper-style figure,
a metrics table and optionally an mp4 per run.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

from hrc_env import payload_carry_v0
from hrc_env.config import TaskConfig
from hrc_env.controllers import FormationRobot, rollout_parallel
from hrc_env.humans import GoalSeekingHuman, HumanModel, Policy, VirtualTargetHuman
from hrc_env.metrics import save_trajectory
from hrc_env.plotting import plot_runs
from hrc_env.rendering import write_video

CONTROLLERS = ("game", "formation")


class _HumanPolicy:
    """Adapts a :class:`HumanModel` to the parallel env (it sees the human's observation)."""

    def __init__(self, model: HumanModel, seed: int, config: TaskConfig) -> None:
        import numpy as np

        model.reset(np.random.default_rng(seed), config)
        self.model = model

    def act(self, obs):
        return self.model.act(obs)


def _policies(controller: str, scenario: int, seed: int, config: TaskConfig) -> tuple[dict[str, Policy], Any]:
    """The policy of each agent, and the expert (for its statistics) if there is one."""
    expert = None
    if controller == "game":
        from experts.expert import GNEExpert  # experts builds on hrc_env: import it late

        expert = GNEExpert(players="both" if scenario != 3 else "robot", config=config)
        policies: dict[str, Policy] = expert.policies() if scenario != 3 else {"robot": expert}
    else:
        policies = {"robot": FormationRobot(config), "human": _HumanPolicy(GoalSeekingHuman(), seed, config)}
    if scenario == 3:
        policies["human"] = _HumanPolicy(VirtualTargetHuman(), seed, config)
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


def _grab_frame(env: payload_carry_v0.PayloadCarryParallelEnv, frames: list) -> None:
    frames.append(env.render())


def build_parser() -> argparse.ArgumentParser:
    """The ``hrc`` argument parser."""
    parser = argparse.ArgumentParser(prog="hrc", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True)
    sim = commands.add_parser("simulate", help="run a paper scenario and write trajectories and the figure")
    sim.add_argument("--scenario", type=int, choices=(1, 2, 3), default=2)
    sim.add_argument("--alpha", type=float, nargs="+", default=[0.05, 0.5])
    sim.add_argument("--beta", type=float, default=None, help="obstacle weight (default: alpha)")
    sim.add_argument("--controller", choices=CONTROLLERS, default="game")
    sim.add_argument("--seed", type=int, default=0, help="seed of the human noise (scenario 3)")
    sim.add_argument("--max-steps", type=int, default=None, help="step budget (default: T_f / dt)")
    sim.add_argument("--out", default="results/simulate")
    sim.add_argument("--video", action="store_true", help="also write an mp4 per run")
    sim.set_defaults(func=simulate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hrc`` console script."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
