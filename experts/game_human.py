"""The game expert's human side as a batched human model, so that RL can train beside the game human itself.

The learned humans of :mod:`hrc_env.humans` stand in for the game human at network speed, but they are
different partners: the expert's own robot reaches the goal far less often beside them than beside the game
human (``results/human/fidelity.md``). :class:`GameHuman` drives each sub-environment's human with a
:class:`~experts.expert.GNEExpert` of its own (``players="human"``): the same receding-horizon game as the
``"expert"`` human of :mod:`training.episodes`, warm-started from that sub-environment's previous step and reset
when its episode restarts. It costs one game solve per sub-environment and step (milliseconds, against
microseconds for a learned human), so a training mix gives it a small block of the batch
(:class:`hrc_env.humans.MixedHuman`).

Without a deadline (the default) the human's actions depend only on the observations, so a run is as
reproducible as with the other models.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hrc_env.config import TaskConfig
from hrc_env.humans import BatchHuman

__all__ = ["COUNTS", "GameHuman"]

COUNTS = ("steps", "solves", "failures", "fallbacks", "unrecovered")
"""The :class:`~experts.expert.ExpertStats` counts that :meth:`GameHuman.stats` sums."""


class GameHuman(BatchHuman):
    """``B`` game humans, one :class:`~experts.expert.GNEExpert` per sub-environment.

    Args:
        **expert: Keyword arguments of every sub-environment's :class:`~experts.expert.GNEExpert` (e.g.
            ``obstacles="soft"``); ``players`` is ``"human"`` and ``config`` is the vector env's task.
    """

    def __init__(self, **expert: Any) -> None:
        if "players" in expert or "config" in expert:
            raise ValueError("GameHuman sets players ('human') and config (the env's task) itself")
        self.expert_options = expert
        self.experts: list[Any] = []
        self._totals = dict.fromkeys(COUNTS, 0)

    def bind(self, num_envs: int, config: TaskConfig) -> None:
        """Build one expert per sub-environment (the games are built and compiled once, and shared)."""
        from experts.expert import GNEExpert

        super().bind(num_envs, config)
        self.experts = [GNEExpert("human", config=config, **self.expert_options) for _ in range(num_envs)]
        self._totals = dict.fromkeys(COUNTS, 0)

    def reset_batch(self, mask: np.ndarray) -> None:
        """Forget the warm starts of the sub-environments that start an episode.

        Their experts' statistics are added to :meth:`stats`'s totals and cleared, so that a long run keeps no
        per-solve lists.
        """
        for i in np.flatnonzero(mask):
            expert = self.experts[i]
            expert.reset()
            for key in COUNTS:
                self._totals[key] += len(expert.stats.solve_times) if key == "solves" else getattr(expert.stats, key)
            expert.stats.clear()

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Each sub-environment's game-human action (the game is deterministic: ``rng`` is not used)."""
        if len(obs) != len(self.experts):
            raise ValueError(f"obs must hold {len(self.experts)} human observations (bind's num_envs), got {len(obs)}")
        out = np.empty((len(obs), 2))
        for i, (expert, row) in enumerate(zip(self.experts, obs, strict=True)):
            out[i] = expert.act(row)
        return out

    def stats(self) -> dict[str, int]:
        """Control steps, solves and steps without a converged solve, summed over every expert and episode."""
        totals = dict(self._totals)
        for expert in self.experts:
            for key in COUNTS:
                totals[key] += len(expert.stats.solve_times) if key == "solves" else getattr(expert.stats, key)
        return totals
