"""The ``act(obs)`` protocol shared by every controller of the project.

Human models, the game expert, the safety filter and the learned policies all map one agent's observation
(:mod:`hrc_env.observation`) to a normalized action in the unit disc; anything with such an ``act`` plugs in
wherever a controller is expected. A controller that keeps state across the steps of an episode (a warm
start, a filter's counters) also has ``reset()``, which the rollouts call before every episode.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to a normalized action: experts, learned policies, human models."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The normalized action for ``obs``."""
        ...


def reset_if_stateful(controller: object) -> None:
    """Call ``controller.reset()`` if it has one (the start of an episode)."""
    reset = getattr(controller, "reset", None)
    if callable(reset):
        reset()
