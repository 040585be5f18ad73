"""One PPO run (``hrc ppo``) from its configs.

It builds the actor (a new network or a checkpoint), loads the demonstrations and sets up the env with its
curriculum, then trains or resumes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hrc_env.observation import observation_size
from hrc_env.registration import ENV_ID_V1
from training.labels import check_labels, with_labels
from training.policy import AnyPolicy, PolicyConfig, load_policy, make_policy
from training.rl.envs import Curriculum, RLEnvConfig, make_vector_env, set_game_workers
from training.rl.ppo import PPO, Demonstrations
from training.rl.ppo_config import PPOConfig


@dataclass(frozen=True)
class PPORunConfig:
    """What a PPO run starts from and where it writes (the hyper-parameters and the env are separate)."""

    out: str = "results/rl/ppo"
    """Output folder: ``log.csv``, ``last.pt`` (resumable) and the policy (``policy.pt``, ``.ts``, ``.npz``)."""
    init: str | None = None
    """Start from this policy checkpoint (``.pt``, e.g. a cloned network) instead of a new network."""
    dataset: str | None = None
    """Minari dataset id or directory of expert demonstrations for the demonstration loss (``bc_coef``)."""
    root: str | None = None
    """Minari datasets directory; ``None`` is ``$MINARI_DATASETS_PATH``."""
    labels: tuple[str, ...] = ()
    """Folders of expert-labelled rollouts (``hrc label``, ``hrc dagger``) whose states join the demonstrations."""
    labels_repeat: int = 1
    """How many times each labelled rollout state is aggregated (its weight in the demonstration loss), in
    [1, 1000]."""
    threads: int = 1
    """torch CPU threads, in [1, 256]."""
    game_workers: int = 0
    """Processes that solve the game human's games (``--humans game=…``), in [0, 256]; 0 solves them in the
    training process. The run does not depend on it, so a resumed run may change it."""
    resume: bool = True
    """Continue from ``out/last.pt`` if it exists."""

    def __post_init__(self) -> None:
        if isinstance(self.threads, bool) or not isinstance(self.threads, int) or not 1 <= self.threads <= 256:
            raise ValueError(f"threads must be an integer in [1, 256], got {self.threads!r}")
        workers = self.game_workers
        if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= 256:
            raise ValueError(f"game_workers must be an integer in [0, 256], got {workers!r}")
        check_labels(self.labels, self.labels_repeat)
        if self.init is not None and not Path(self.init).is_file():
            raise FileNotFoundError(f"init: no policy checkpoint at {self.init}")


def initial_actor(run: PPORunConfig, network: PolicyConfig, env: RLEnvConfig, seed: int) -> AnyPolicy:
    """The checkpoint of ``run.init``, or a new network normalised on observations of random actions."""
    if run.init is not None:
        return load_policy(run.init, env_id=ENV_ID_V1)
    torch.manual_seed(seed)
    actor = make_policy(observation_size(3), network, {"env_id": ENV_ID_V1, "trained_by": "ppo"})
    venv = make_vector_env(env, 256)
    rng = np.random.default_rng(seed)
    obs, _ = venv.reset(seed=seed)
    samples = [obs]
    for _ in range(20):
        obs, *_ = venv.step(rng.uniform(-1.0, 1.0, (256, 2)))
        samples.append(obs)
    actor.set_normalization(np.concatenate(samples))
    return actor


def demonstrations(run: PPORunConfig) -> Demonstrations | None:
    """The expert-labelled states of ``run.dataset`` and ``run.labels`` (``None`` without either).

    Only converged labels are kept: a fallback action is what the expert did, not what it would do.
    """
    from training.data import load_demonstrations

    dataset = None if run.dataset is None else load_demonstrations(run.dataset, root=run.root)
    demos = with_labels(dataset, run.labels, run.labels_repeat)
    if demos is None:
        return None
    demos = demos.filter("converged")
    return Demonstrations(demos.observations, demos.actions)


def ppo(run: PPORunConfig, config: PPOConfig, env: RLEnvConfig, network: PolicyConfig) -> list[dict[str, Any]]:
    """Train (or resume) and return the log rows of this invocation."""
    torch.set_num_threads(run.threads)
    actor = initial_actor(run, network, env, config.seed)
    actor.meta["rl_env"] = {"humans": [list(h) for h in env.humans], "obstacles": env.obstacles,
                            "alpha": list(env.alpha), "curriculum_steps": env.curriculum_steps,
                            "curriculum_start": env.curriculum_start,
                            "success_bonus": env.reward.success_bonus, "shaping_gamma": env.reward.gamma,
                            "approach_share": env.approach_share,
                            "obstacle_weights": env.obstacle_weights and list(env.obstacle_weights),
                            "clearance_weight": env.reward.clearance_weight,
                            "clearance_margin": env.reward.clearance_margin}  # fmt: skip
    # the evaluation's episodes: the full distribution, its counts uniform as in the held-out evaluations
    full = replace(env, curriculum_steps=0, obstacle_weights=None)
    workers = run.game_workers
    trainer = PPO(lambda: make_vector_env(env, config.num_envs, game_workers=workers), config, actor, run.out,
                  demonstrations(run), Curriculum(env, config.seed),
                  lambda n: make_vector_env(full, n, game_workers=workers))  # fmt: skip
    if run.resume and trainer.resume():
        set_game_workers(trainer.env, workers)  # the checkpoint's env had its own
    return trainer.train()
