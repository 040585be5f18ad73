"""Stable-Baselines3 baselines (PPO, SAC) and parameter-sharing PPO for both agents, on the v1 envs.

The algorithms are SB3's, with its defaults unless a field of :class:`SB3Config` says otherwise; the
environments are the native vector envs through :mod:`training.rl.vec_env`'s adapters (one numpy batch instead
of one Python env per sub-environment):

* ``ppo``, ``sac``: the robot learns, the humans are the batched models of :class:`~training.rl.envs.RLEnvConfig`;
* ``marl``: both agents of the batched two-agent env learn, with one PPO policy shared by both (an agent
  one-hot is appended to each observation), on v1's shared reward and each agent's own effort.

Every run logs its episodes' outcomes to ``log.csv`` (a learning curve), applies the curriculum, checkpoints
``model.zip`` (resumable: a rerun continues from it), and can be evaluated with ``hrc evaluate`` like any
policy file (:class:`training.deploy.sb3.SB3Controller`: the deterministic action behind ``act(obs)``).
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.callbacks import BaseCallback

from hrc_env.envs.vector_parallel import PayloadCarryVectorParallelEnv
from training.rl.envs import RLEnvConfig, make_vector_env
from training.rl.vec_env import SB3VecEnv, SharedPolicyVecEnv

ALGORITHMS = ("ppo", "sac", "marl")


@dataclass(frozen=True)
class SB3Config:
    """One SB3 run."""

    algo: Literal["ppo", "sac", "marl"] = "ppo"
    """``ppo`` or ``sac`` for the robot, ``marl`` for parameter-sharing PPO of both agents."""
    total_steps: int = 2_000_000
    """Environment steps (summed over the sub-environments; for ``marl``, over both agents), in [1, 10¹¹]."""
    num_envs: int = 64
    """Sub-environments of the vector env, in [1, 10⁶]."""
    seed: int = 0
    """Seed of the env and the algorithm, in [0, inf)."""
    out: str = "results/rl/sb3"
    """Output folder: ``model.zip``, ``log.csv``."""
    checkpoint_every: int = 200_000
    """Steps between checkpoints of ``model.zip``, in [1, 10¹¹]."""
    threads: int = 1
    """torch CPU threads, in [1, 256]."""

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {ALGORITHMS}, got {self.algo!r}")
        for name, low, high in (("total_steps", 1, 10**11), ("num_envs", 1, 10**6), ("seed", 0, 2**31 - 1),
                                ("checkpoint_every", 1, 10**11), ("threads", 1, 256)):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")


class CurveLogger(BaseCallback):
    """The learning curve, the curriculum and the checkpoints of an SB3 run.

    Every ``max(64·num_envs, 1000)`` steps it writes a row to ``log.csv`` (the outcomes of the episodes that
    ended since the last row) and moves the env to the curriculum's stage.
    """

    OUTCOMES = ("goal_reached", "safe", "collision", "dropped", "steps")

    def __init__(self, config: SB3Config, env_config: RLEnvConfig, venv: Any, path: Path) -> None:
        super().__init__()
        self.config, self.env_config, self.venv, self.path = config, env_config, venv, path
        self.every = max(config.num_envs * 64, 1_000)
        self.episodes: list[dict[str, float]] = []
        self.returns = np.zeros(0)
        self.next_row, self.next_checkpoint = self.every, config.checkpoint_every
        self.start = time.perf_counter()

    def _on_training_start(self) -> None:
        self.returns = np.zeros(self.training_env.num_envs)
        done = self.num_timesteps
        self.next_row = (done // self.every + 1) * self.every
        self.next_checkpoint = (done // self.config.checkpoint_every + 1) * self.config.checkpoint_every

    def _on_step(self) -> bool:
        rewards, dones, infos = self.locals["rewards"], self.locals["dones"], self.locals["infos"]
        self.returns += rewards
        for i in np.flatnonzero(dones):
            metrics = infos[i].get("metrics", {})
            self.episodes.append({"return": float(self.returns[i]), **{k: float(metrics[k]) for k in self.OUTCOMES
                                                                      if k in metrics}})  # fmt: skip
            self.returns[i] = 0.0
        if self.num_timesteps >= self.next_row:
            self._row()
            self.next_row += self.every
            if self.env_config.curriculum_steps:
                self.venv.set_scenarios(self.env_config.sampler(self.num_timesteps))
        if self.num_timesteps >= self.next_checkpoint:
            self.model.save(self.path / "model.zip")
            self.next_checkpoint += self.config.checkpoint_every
        return True

    def _row(self) -> None:
        row: dict[str, float] = {"steps": self.num_timesteps, "wall": time.perf_counter() - self.start,
                                 "episodes": len(self.episodes)}  # fmt: skip
        for key in ("return", *self.OUTCOMES):
            values = [e[key] for e in self.episodes if key in e]
            row[f"episode_{key}"] = float(np.mean(values)) if values else math.nan
        log = self.path / "log.csv"
        new = not log.exists()
        with log.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(row))
            if new:
                writer.writeheader()
            writer.writerow(row)
        self.episodes = []


def make_sb3_env(config: SB3Config, env_config: RLEnvConfig) -> tuple[Any, Any]:
    """The SB3 ``VecEnv`` of a run and the native env under it (for the curriculum)."""
    if config.algo == "marl":
        parallel = PayloadCarryVectorParallelEnv(
            num_envs=config.num_envs, scenario=env_config.sampler(0), alpha=env_config.alpha,
            autoreset_mode=AutoresetMode.SAME_STEP,
        )  # fmt: skip
        return SharedPolicyVecEnv(parallel, agent_indicator=True), parallel
    robots = make_vector_env(env_config, config.num_envs)
    return SB3VecEnv(robots), robots


def train_sb3(config: SB3Config, env_config: RLEnvConfig) -> Path:
    """Train (or continue from ``out/model.zip``) and return the model's path."""
    import torch
    from stable_baselines3 import PPO, SAC

    torch.set_num_threads(config.threads)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    venv, native = make_sb3_env(config, env_config)
    venv.seed(config.seed)
    algorithm = SAC if config.algo == "sac" else PPO
    path = out / "model.zip"
    if path.is_file():
        model = algorithm.load(path, env=venv, seed=config.seed)
    else:
        kwargs: dict[str, Any] = {"seed": config.seed, "verbose": 0, "device": "cpu"}
        if config.algo != "sac":
            kwargs["n_steps"] = max(8, 4096 // venv.num_envs)
            kwargs["batch_size"] = 512
        model = algorithm("MlpPolicy", venv, **kwargs)
    (out / "config.json").write_text(json.dumps({"sb3": asdict(config), "env": asdict(env_config)}))
    remaining = max(0, config.total_steps - model.num_timesteps)
    model.learn(remaining, callback=CurveLogger(config, env_config, native, out), reset_num_timesteps=False)
    model.save(path)
    return path


__all__ = ["ALGORITHMS", "CurveLogger", "SB3Config", "make_sb3_env", "train_sb3"]
