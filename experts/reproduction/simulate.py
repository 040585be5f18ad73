"""``hrc simulate``: run a paper scenario for one or more α with the game expert and write the results.

It writes, per α, the trajectory (``.npz``, see :func:`hrc_env.metrics.save_trajectory`), a row of metrics and
solver statistics (CSV and JSON), optionally an mp4, and one paper-style figure with every α
(:func:`simulate`, configured by :class:`SimulateConfig`). ``controller="formation"`` swaps the expert for the
simple :class:`experts.baselines.FormationRobot` baseline.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from experts.baselines import FormationRobot
from experts.expert import OBSTACLE_FORMULATIONS, GNEExpert
from hrc_env import payload_carry_v0
from hrc_env.config import TaskConfig, check_range
from hrc_env.envs.parallel import PayloadCarryParallelEnv
from hrc_env.humans import GoalSeekingHuman, HumanModel, VirtualTargetHuman
from hrc_env.metrics import save_trajectory
from hrc_env.plotting import plot_runs
from hrc_env.protocol import Policy
from hrc_env.rendering import write_video
from hrc_env.rollout import rollout_parallel

CONTROLLERS = ("game", "formation")


@dataclass(frozen=True)
class SimulateConfig:
    """One ``hrc simulate`` run: a paper scenario for each α, with the game expert or the baseline."""

    scenario: Literal[1, 2, 3] = 2
    """Paper scenario: 1 without, 2 with the obstacle (both players play the game), 3 with the noisy
    virtual-target human."""
    alpha: tuple[float, ...] = (0.05, 0.5)
    """Band responsibility weights α, one run each, each in (0, 1)."""
    beta: float | None = None
    """Obstacle responsibility weight β in (0, 1); ``None`` means β = α."""
    controller: Literal["game", "formation"] = "game"
    """The robot (and, in scenarios 1–2, the human): the GNE expert, or the non-game formation baseline."""
    obstacles: Literal["hard", "soft", "fallback"] = "hard"
    """The expert's obstacle formulation: the paper's hard constraint, the soft game, or soft as the fallback."""
    adapt: bool = False
    """Scenario 3: the robot estimates the human's responsibility online instead of trusting the nominal α."""
    seed: int = 0
    """Seed of the human's acceleration noise (scenario 3), in [0, inf)."""
    max_steps: int | None = None
    """Step budget per run, in [1, inf); ``None`` is the full episode (T_f / dt)."""
    out: str = "results/simulate"
    """Output folder."""
    video: bool = False
    """Also write an mp4 per run."""

    def __post_init__(self) -> None:
        if self.scenario not in (1, 2, 3):
            raise ValueError(f"scenario must be 1, 2 or 3, got {self.scenario!r}")
        if not self.alpha:
            raise ValueError("alpha must hold at least one value in (0, 1)")
        for value in self.alpha:
            check_range("alpha", value, 0.0, 1.0)
        if self.beta is not None:
            check_range("beta", self.beta, 0.0, 1.0)
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer in [0, inf), got {self.seed!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise ValueError(f"max_steps must be an integer in [1, inf) or None, got {self.max_steps!r}")
        if self.obstacles not in OBSTACLE_FORMULATIONS:
            raise ValueError(f"obstacles must be one of {OBSTACLE_FORMULATIONS}, got {self.obstacles!r}")
        if self.adapt and (self.scenario != 3 or self.controller != "game"):
            raise ValueError(
                "adapt needs scenario 3 and the game controller (the robot estimates a human it does not drive)"
            )


def _seeded(model: HumanModel, seed: int, config: TaskConfig) -> HumanModel:
    """A human model reset once with its own generator (the parallel env does not reset human models)."""
    model.reset(np.random.default_rng(seed), config)
    return model


def _policies(run: SimulateConfig, config: TaskConfig) -> tuple[dict[str, Policy], Any]:
    """The policy of each agent, and the expert (for its statistics) if there is one."""
    controller, scenario, seed = run.controller, run.scenario, run.seed
    expert = None
    if controller == "game":
        players = "both" if scenario != 3 else "robot"
        expert = GNEExpert(players=players, config=config, obstacles=run.obstacles, deadline=None, adapt=run.adapt)
        policies: dict[str, Policy] = expert.policies() if scenario != 3 else {"robot": expert}
    else:
        policies = {"robot": FormationRobot(config), "human": _seeded(GoalSeekingHuman(), seed, config)}
    if scenario == 3:
        policies["human"] = _seeded(VirtualTargetHuman(), seed, config)
    return policies, expert


def simulate(config: SimulateConfig) -> Path:
    """Run ``config.scenario`` for every α and write the results to ``config.out``.

    Returns:
        The path of the figure.
    """
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    task = TaskConfig()
    runs, rows = [], []
    for alpha in config.alpha:
        beta = alpha if config.beta is None else config.beta
        env = payload_carry_v0.parallel_env(
            scenario=config.scenario,
            config=task,
            alpha=alpha,
            beta=beta,
            render_mode="rgb_array" if config.video else None,
            max_cycles=config.max_steps,
        )
        policies, expert = _policies(config, task)
        label = f"α = {alpha:g}"
        frames: list = []
        grab = partial(_grab_frame, env, frames) if config.video else None
        trajectory, metrics = rollout_parallel(env, policies, seed=config.seed, label=label, on_step=grab)
        stem = f"scenario{config.scenario}_alpha{alpha:g}"
        save_trajectory(trajectory, out / f"{stem}.npz")
        if config.video:
            write_video(frames, out / f"{stem}.mp4", fps=float(env.metadata["render_fps"]))
        runs.append(trajectory)
        solver = {f"solver_{k}": v for k, v in expert.stats.summary().items()} if expert is not None else {}
        row = {"scenario": config.scenario, "alpha": alpha, "beta": beta, "controller": config.controller}
        rows.append({**row, **metrics, **solver})
        print(f"{label}: " + ", ".join(f"{k}={v:.4g}" for k, v in {**metrics, **solver}.items()))
    figure = out / f"scenario{config.scenario}.png"
    plot_runs(runs, title=f"Scenario {config.scenario} ({config.controller} controller)", path=figure)
    with open(out / f"scenario{config.scenario}_metrics.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / f"scenario{config.scenario}_metrics.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {figure}")
    return figure


def _grab_frame(env: PayloadCarryParallelEnv, frames: list) -> None:
    frames.append(env.render())
