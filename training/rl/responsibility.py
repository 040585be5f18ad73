"""Does a learned two-agent policy take the game's responsibility split? Paths and efforts at two α.

The non-normalized GNE makes α decide who avoids: at α = 0.05 the robot carries the obstacle avoidance and
the human walks nearly straight, at α = 0.5 they share it. :func:`responsibility_rows` runs paper scenario 2
at each α with both players driven by the GNE expert and by a parameter-sharing policy of ``hrc sb3 --algo
marl`` (one network for both agents, the agent's one-hot appended to its observation), and reports each
player's path length and mean effort: the asymmetry is the change of the human's share between the two α.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from experts.expert import GNEExpert
from hrc_env import payload_carry_v1
from hrc_env.config import AGENTS
from hrc_env.rollout import rollout_parallel


class SharedAgent:
    """One agent's ``act(obs)`` of a parameter-sharing SB3 policy (the agent's one-hot appended)."""

    def __init__(self, model: Any, agent: int) -> None:
        self.model, self.indicator = model, np.eye(len(AGENTS), dtype=np.float32)[agent]

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The agent's deterministic action."""
        x = np.concatenate([np.asarray(obs, dtype=np.float32), self.indicator])
        action, _ = self.model.predict(x, deterministic=True)
        return np.asarray(action, dtype=np.float64)


def shared_policies(path: str | Path) -> dict[str, SharedAgent]:
    """Both agents' controllers of a ``marl`` run's ``model.zip``."""
    from stable_baselines3 import PPO

    model = PPO.load(path, device="cpu")
    return {name: SharedAgent(model, i) for i, name in enumerate(AGENTS)}


def responsibility_rows(marl: str | Path | None, alphas: tuple[float, ...] = (0.05, 0.5)) -> list[dict[str, Any]]:
    """Scenario 2 at each α with the GNE expert (and the MARL policy of ``marl``, if given).

    Returns:
        One row per controller and α: ``human_path_length``, ``robot_path_length`` [m], ``human_effort``,
        ``robot_effort`` [m/s²], the human's share of the total effort, and the outcome flags.
    """
    controllers: dict[str, Any] = {"GNE expert": None}
    if marl is not None:
        controllers["MARL (shared PPO)"] = shared_policies(marl)
    rows = []
    for name, policies in controllers.items():
        for alpha in alphas:
            env = payload_carry_v1.parallel_env(scenario=2, alpha=alpha)
            agents = GNEExpert.paper("both").policies() if policies is None else policies
            _, metrics = rollout_parallel(env, agents, seed=0)
            total = metrics["human_effort"] + metrics["robot_effort"]
            rows.append({
                "controller": name, "alpha": alpha,
                **{k: metrics[k] for k in ("human_path_length", "robot_path_length", "human_effort", "robot_effort",
                                           "goal_reached", "safe")},
                "human_effort_share": metrics["human_effort"] / total if total > 0 else float("nan"),
            })  # fmt: skip
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table."""
    lines = [
        "| controller | α | human path [m] | robot path [m] | human effort [m/s²] | robot effort [m/s²] "
        "| human share | goal | safe |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['alpha']:g} | {r['human_path_length']:.2f} | {r['robot_path_length']:.2f} | "
            f"{r['human_effort']:.2f} | {r['robot_effort']:.2f} | {r['human_effort_share']:.2f} | "
            f"{r['goal_reached']:.0f} | {r['safe']:.0f} |"
        )
    return "\n".join(lines)
