"""Episode parameters shared by both environments: scenario source and responsibility weights."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from hrc_env.config import TaskConfig, check_range
from hrc_env.scenarios import Scenario, ScenarioSampler, paper_scenario

ScenarioSource = Scenario | int | Callable[[np.random.Generator], Scenario] | None
"""A fixed :class:`Scenario`, a paper scenario number, a sampler ``rng -> Scenario``, or ``None`` (random)."""

WeightOrRange = float | tuple[float, float]
"""A fixed weight in (0, 1), or a ``(low, high)`` range sampled uniformly per episode."""


RESET_OPTIONS = ("scenario", "alpha", "beta")
"""The keys ``reset(options=...)`` accepts."""


def check_weight_spec(name: str, spec: WeightOrRange | None, *, optional: bool = False) -> WeightOrRange | None:
    """Validate a weight or a weight range; ``None`` only when ``optional`` (it means "same as α" for β)."""
    if spec is None:
        if optional:
            return None
        raise TypeError(f"{name} must be a weight in (0, 1) or a (low, high) range, got None")
    if np.isscalar(spec) or isinstance(spec, (int, float)):
        check_range(name, spec, 0.0, 1.0)  # type: ignore[arg-type]
        return float(spec)  # type: ignore[arg-type]
    if isinstance(spec, (str, bytes, dict)) or not hasattr(spec, "__len__") or len(spec) != 2:
        raise TypeError(f"{name} must be a weight in (0, 1) or a (low, high) range, got {spec!r}")
    low, high = spec
    check_range(f"{name}[0]", low, 0.0, 1.0)
    check_range(f"{name}[1]", high, 0.0, 1.0)
    if low > high:
        raise ValueError(f"{name} range must satisfy low <= high, got ({low}, {high})")
    return (float(low), float(high))


def draw_weight(spec: WeightOrRange, rng: np.random.Generator) -> float:
    """A fixed weight, or one drawn uniformly from its range."""
    if isinstance(spec, tuple):
        return float(rng.uniform(*spec))
    return float(spec)


class EpisodeSampler:
    """Chooses each episode's scenario and weights from the constructor arguments and ``reset`` options.

    Args:
        config: The task configuration (the default random sampler uses it).
        scenario: See :data:`ScenarioSource`.
        alpha: Band weight α; see :data:`WeightOrRange`.
        beta: Obstacle weight β; ``None`` means β = α.
    """

    def __init__(
        self, config: TaskConfig, scenario: ScenarioSource, alpha: WeightOrRange, beta: WeightOrRange | None
    ) -> None:
        self.config = config
        self.scenario = self._source(scenario)
        self.alpha = check_weight_spec("alpha", alpha)
        self.beta = check_weight_spec("beta", beta, optional=True)

    def _source(self, scenario: ScenarioSource) -> Scenario | Callable[[np.random.Generator], Scenario]:
        if scenario is None:
            return ScenarioSampler(config=self.config)
        if isinstance(scenario, (int, np.integer)) and not isinstance(scenario, bool):
            return paper_scenario(int(scenario), payload_length=self.config.payload_length)
        if isinstance(scenario, Scenario) or callable(scenario):
            return scenario
        raise ValueError(f"scenario must be a Scenario, 1, 2, 3, a callable rng -> Scenario or None, got {scenario!r}")

    def draw(self, rng: np.random.Generator, options: dict[str, Any] | None) -> tuple[Scenario, float, float]:
        """This episode's scenario, α and β; ``options`` may override ``scenario``, ``alpha`` and ``beta``."""
        options = options or {}
        if not isinstance(options, dict):
            raise TypeError(f"options must be a dict with keys in {RESET_OPTIONS}, got {type(options).__name__}")
        if unknown := sorted(set(options) - set(RESET_OPTIONS)):
            raise ValueError(f"options: unknown keys {unknown}; reset accepts {RESET_OPTIONS}")
        source = self._source(options["scenario"]) if "scenario" in options else self.scenario
        scenario = source if isinstance(source, Scenario) else source(rng)
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario sampler must return a Scenario, got {type(scenario).__name__}")
        # The constructor's specs are checked already; only an override needs checking.
        alpha_spec = check_weight_spec("alpha", options["alpha"]) if "alpha" in options else self.alpha
        beta_spec = check_weight_spec("beta", options["beta"], optional=True) if "beta" in options else self.beta
        alpha = draw_weight(alpha_spec, rng)  # type: ignore[arg-type]
        beta = alpha if beta_spec is None else draw_weight(beta_spec, rng)
        return scenario, alpha, beta
