"""The training environments of the RL baselines: the v1 vector env, its human mix and a curriculum.

An RL run trains on :class:`hrc_env.envs.vector.PayloadCarryVectorEnv` (``SAME_STEP`` autoreset) with a mix of
batched humans (:class:`hrc_env.humans.MixedHuman`): the paper's noisy virtual-target follower, which never
negotiates, the learned humans, copies of the game expert's human side at network speed, and the game human
itself (``"game"``, :class:`experts.game_human.GameHuman`: one game solve per step, milliseconds instead of
microseconds, so it gets a small block of the batch). The evaluation of
:mod:`training.evaluate` then runs the policy against the game human itself and the virtual-target human, on
held-out seeds.

The curriculum (``curriculum_steps > 0``) widens the scenario distribution with the steps trained, one obstacle
more per ``1/(K+1)`` of the ramp; past the ramp it is the full distribution (0–K obstacles, travel 4–10 m, any
turn of the payload). It starts (``curriculum_start``) from

- ``"near"``: obstacle-free scenarios with near goals (travel 2–4 m), widened linearly;
- ``"approach"``: the final approaches below, a reverse curriculum (Florensa et al., *Reverse Curriculum
  Generation for Reinforcement Learning*, CoRL 2017): the episodes start where the goal is a few steps away, so
  that a new network meets the goal bonus before it has learnt to carry the payload far. The travel widens
  geometrically (each fraction of the ramp multiplies it by the same factor, so the short distances, where the
  goal is found, get as many steps as the long ones), and so does the bound on the payload's turn, up to π (a
  large turn over a short travel swings the robot around the human in place).

Final approaches (``approach_share > 0``): in that share of the updates, drawn per update from the run's seed,
the episodes that start are :data:`APPROACH` scenarios, where both players start at rest a few centimetres to
decimetres from their targets. Beside a partner that reaches its target first and waits there, a cloned robot
can stall short of its own (it has seen few such states, and the expert's actions there are about 0.01 of
``a_max``); these episodes train exactly that last stretch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from gymnasium.vector import AutoresetMode

from hrc_env.config import RewardV1Config, TaskConfig, check_range
from hrc_env.envs.vector import PayloadCarryVectorEnv
from hrc_env.humans import HUMAN_MODELS, MixedHuman
from hrc_env.scenarios import ScenarioSampler

TRAINING_HUMANS = (*HUMAN_MODELS, "game")
"""The human models a run can train with: the batched ones by name, and the game human."""
FULL_TRAVEL, NEAR_TRAVEL = (4.0, 10.0), (2.0, 4.0)
"""The human's start-to-target distance [m] of the full distribution and of the curriculum's first stage."""
CURRICULUM_STARTS = ("near", "approach")
"""Where :attr:`RLEnvConfig.curriculum_start` lets the curriculum start."""
APPROACH_TRAVEL, APPROACH_TURN = (0.01, 0.2), (0.02, 0.12)
"""The final approaches' human start-to-target distance [m] and payload turn [rad] (the robot starts about
``d·turn``, 0.06–0.36 m for d = 3 m, plus the human's offset, from its target)."""


@dataclass(frozen=True)
class RLEnvConfig:
    """The episodes an RL run trains on."""

    humans: tuple[tuple[str, float], ...] = (("virtual_target", 0.5), ("learned", 0.5))
    """Mix of batched human models (names of ``hrc_env.humans.HUMAN_MODELS``, or ``"game"`` for the game human)
    and their shares of the batch."""
    obstacles: int = 3
    """Largest obstacle count, in [0, 3]: counts are drawn in [0, obstacles] (uniformly, or by
    ``obstacle_weights``)."""
    alpha: tuple[float, float] = (0.05, 0.5)
    """(low, high) range of α, drawn uniformly per episode."""
    curriculum_steps: int = 0
    """Environment steps over which the scenarios widen from obstacle-free near goals to the full
    distribution, in [0, 10¹¹]; 0 is no curriculum."""
    success_bonus: float | None = None
    """The reward's bonus for reaching the goal (:class:`~hrc_env.config.RewardV1Config`), in [0, 10⁴];
    ``None`` is v1's default. A larger one weighs reaching the goal against the failure penalty's caution."""
    curriculum_start: Literal["near", "approach"] = "near"
    """Where the curriculum starts: obstacle-free near goals, or obstacle-free final approaches (a reverse
    curriculum; the module docstring)."""
    approach_share: float = 0.0
    """Share of the updates whose starting episodes are final approaches (both players near their targets,
    :data:`APPROACH_TRAVEL`, :data:`APPROACH_TURN`), in [0, 1], drawn per update from the run's seed; 0 never."""
    shaping_gamma: float | None = None
    """The discount of the reward's progress shaping, in (0, 1]; ``None`` is v1's default (0.99). With the
    learner's own discount the shaping telescopes exactly, and so pays a robot that stalls ``(1 − γ)·D`` per
    step as much as one that carries the payload to the goal (its value is ``D`` either way); 1.0 pays
    progress only, at the price of a small bias of the discounted objective."""
    obstacle_weights: tuple[float, ...] | None = None
    """Relative weights of the obstacle counts 0, 1, …, obstacles (one each, in [0, inf)), e.g. ``1 1 1 3`` to
    train on three obstacles half of the time; ``None`` is uniform. A curriculum's stages and the final
    approaches keep the weights of the counts they allow."""
    clearance_weight: float | None = None
    """Weight of the reward's obstacle-clearance cost (:class:`~hrc_env.config.RewardV1Config`
    ``clearance_weight``), in [0, 100]; ``None`` is v1's default (0, no such cost)."""
    clearance_margin: float | None = None
    """Payload clearance [m] below which that cost is paid, in (0, 1]; ``None`` is v1's default (0.1 m)."""

    def __post_init__(self) -> None:
        if not self.humans:
            raise ValueError(f"humans must name at least one model of {sorted(TRAINING_HUMANS)}")
        for name, weight in self.humans:
            if name not in TRAINING_HUMANS:
                raise ValueError(f"humans: model must be one of {sorted(TRAINING_HUMANS)}, got {name!r}")
            if not (math.isfinite(weight) and weight >= 0):
                raise ValueError(f"humans: weight of {name!r} must be in [0, inf), got {weight!r}")
        if isinstance(self.obstacles, bool) or not isinstance(self.obstacles, int) or not 0 <= self.obstacles <= 3:
            raise ValueError(f"obstacles must be an integer in [0, 3], got {self.obstacles!r}")
        check_range("alpha[0]", self.alpha[0], 0.0, 1.0)
        check_range("alpha[1]", self.alpha[1], 0.0, 1.0)
        if self.alpha[0] > self.alpha[1]:
            raise ValueError(f"alpha must satisfy low <= high, got {self.alpha!r}")
        if not isinstance(self.curriculum_steps, int) or not 0 <= self.curriculum_steps <= 10**11:
            raise ValueError(f"curriculum_steps must be an integer in [0, 1e11], got {self.curriculum_steps!r}")
        if self.curriculum_start not in CURRICULUM_STARTS:
            raise ValueError(f"curriculum_start must be one of {CURRICULUM_STARTS}, got {self.curriculum_start!r}")
        check_range("approach_share", self.approach_share, 0.0, 1.0, closed=True)
        self._check_reward_overrides()
        if self.obstacle_weights is not None:
            self._check_obstacle_weights(self.obstacle_weights)

    def _check_reward_overrides(self) -> None:
        if self.success_bonus is not None:
            check_range("success_bonus", self.success_bonus, 0.0, 1e4, closed=True)
        if self.shaping_gamma is not None and not 0.0 < self.shaping_gamma <= 1.0:
            raise ValueError(f"shaping_gamma must be in (0, 1] or None, got {self.shaping_gamma!r}")
        if self.clearance_weight is not None:
            check_range("clearance_weight", self.clearance_weight, 0.0, 100.0, closed=True)
        if self.clearance_margin is not None and not 0.0 < self.clearance_margin <= 1.0:
            raise ValueError(f"clearance_margin must be in (0, 1] m or None, got {self.clearance_margin!r}")

    def _check_obstacle_weights(self, weights: tuple[float, ...]) -> None:
        if len(weights) != self.obstacles + 1:
            raise ValueError(
                f"obstacle_weights must have obstacles + 1 = {self.obstacles + 1} entries (counts 0 to "
                f"{self.obstacles}), got {weights!r}"
            )
        if not all(math.isfinite(w) and w >= 0 for w in weights) or sum(weights) <= 0:
            raise ValueError(f"obstacle_weights must be in [0, inf) and not all 0, got {weights!r}")
        if self.curriculum_steps > 0 and weights[0] <= 0:
            raise ValueError(
                f"obstacle_weights[0] must be in (0, inf) with a curriculum (its first stage has no obstacles), "
                f"got {weights!r}"
            )

    @property
    def reward(self) -> RewardV1Config:
        """The reward weights of the runs (v1's defaults where a field is ``None``)."""
        overrides: dict[str, float] = {}
        if self.success_bonus is not None:
            overrides["success_bonus"] = self.success_bonus
        if self.shaping_gamma is not None:
            overrides["gamma"] = self.shaping_gamma
        if self.clearance_weight is not None:
            overrides["clearance_weight"] = self.clearance_weight
        if self.clearance_margin is not None:
            overrides["clearance_margin"] = self.clearance_margin
        return RewardV1Config(**overrides)

    def sampler(self, steps: int, config: TaskConfig | None = None) -> ScenarioSampler:
        """The scenario distribution after ``steps`` environment steps of training."""
        config = config or TaskConfig()
        if self.curriculum_steps == 0 or steps >= self.curriculum_steps:
            return ScenarioSampler(travel=FULL_TRAVEL, max_count=self.obstacles, config=config,
                                   count_weights=self.obstacle_weights)  # fmt: skip
        progress = steps / self.curriculum_steps
        count = min(self.obstacles, int(progress * (self.obstacles + 1)))
        if self.curriculum_start == "approach":
            low, high = (a ** (1 - progress) * b**progress for a, b in zip(APPROACH_TRAVEL, FULL_TRAVEL, strict=True))
            turn = (APPROACH_TURN[0] * (1 - progress), APPROACH_TURN[1] ** (1 - progress) * math.pi**progress)
            return ScenarioSampler(travel=(low, high), heading_change=turn, max_count=count, config=config,
                                   count_weights=self.obstacle_weights)  # fmt: skip
        low = NEAR_TRAVEL[0] + progress * (FULL_TRAVEL[0] - NEAR_TRAVEL[0])
        high = NEAR_TRAVEL[1] + progress * (FULL_TRAVEL[1] - NEAR_TRAVEL[1])
        return ScenarioSampler(travel=(low, high), max_count=count, config=config,
                               count_weights=self.obstacle_weights)  # fmt: skip

    def approach_sampler(self, config: TaskConfig | None = None) -> ScenarioSampler:
        """The final approaches: :data:`APPROACH_TRAVEL`, :data:`APPROACH_TURN`, the full distribution's counts."""
        return ScenarioSampler(travel=APPROACH_TRAVEL, heading_change=APPROACH_TURN, max_count=self.obstacles,
                               config=config or TaskConfig(), count_weights=self.obstacle_weights)  # fmt: skip

    def approach(self, seed: int, update: int) -> bool:
        """Whether the episodes that start after update ``update`` of a run with ``seed`` are final approaches."""
        if self.approach_share == 0:
            return False
        return bool(np.random.default_rng([seed, update]).random() < self.approach_share)


def make_vector_env(config: RLEnvConfig, num_envs: int, steps: int = 0, game_workers: int = 0) -> PayloadCarryVectorEnv:
    """The vector env of ``config`` (``SAME_STEP`` autoreset), at the curriculum stage of ``steps``.

    ``game_workers`` processes solve the game human's games (:class:`experts.game_human.GameHuman`), if the mix
    has it; the episodes do not depend on it.
    """
    if isinstance(game_workers, bool) or not isinstance(game_workers, int) or not 0 <= game_workers <= 256:
        raise ValueError(f"game_workers must be an integer in [0, 256], got {game_workers!r}")
    return PayloadCarryVectorEnv(
        num_envs=num_envs,
        scenario=config.sampler(steps),
        human=MixedHuman([(_human(name, game_workers), weight) for name, weight in config.humans]),
        alpha=config.alpha,
        reward=config.reward,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )


def _human(name: str, game_workers: int) -> Any:
    """A batched human of :data:`TRAINING_HUMANS` (a name, or the game human built here)."""
    if name == "game":
        from experts.game_human import GameHuman

        return GameHuman(workers=game_workers)
    return name


def partner_onehot(env: PayloadCarryVectorEnv) -> np.ndarray:
    """Which human model drives each sub-environment of ``env``: ``(num_envs, models)`` one-hot rows, float32.

    The models are the blocks of a :class:`~hrc_env.humans.MixedHuman` in the order of its mix (a fixed
    assignment, so the rows never change); any other human is one model, a column of ones. For a critic that
    knows the partner (``PPOConfig.critic_partner``).
    """
    human, n = env.human, env.num_envs
    blocks = human.blocks if isinstance(human, MixedHuman) else [np.arange(n)]
    out = np.zeros((n, len(blocks)), np.float32)
    for column, block in enumerate(blocks):
        out[block, column] = 1.0
    return out


def set_game_workers(env: PayloadCarryVectorEnv, workers: int) -> None:
    """Give the game human of ``env`` (e.g. a resumed run's, unpickled from its checkpoint) ``workers`` processes."""
    human = env.human
    for model in getattr(human, "models", [human]):
        if callable(getattr(model, "set_workers", None)):
            model.set_workers(workers)


class Curriculum:
    """The ``on_update`` hook of a PPO run: the scenarios of the episodes that start next.

    They are the curriculum stage of the steps trained, or, in the updates drawn for them, the final approaches
    (:attr:`RLEnvConfig.approach_share`).

    Args:
        config: The run's episodes.
        seed: The run's seed, which draws the updates of final approaches.
    """

    def __init__(self, config: RLEnvConfig, seed: int = 0) -> None:
        self.config, self.seed = config, seed

    def __call__(self, row: dict[str, float], run: Any) -> None:
        """Set the scenario distribution of the episodes that start next in ``run.env``."""
        if self.config.approach(self.seed, int(row["update"])):
            run.env.set_scenarios(self.config.approach_sampler())
        elif self.config.curriculum_steps or self.config.approach_share:
            run.env.set_scenarios(self.config.sampler(int(row["steps"])))
