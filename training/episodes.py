"""Randomised episodes and the closed-loop rollout shared by demonstrations, DAgger and evaluation.

An episode is fully determined by its integer seed and an :class:`EpisodeDistribution`: the seed drives one
``np.random.Generator`` that draws the human model, the obstacle count, the scenario, α and β, and the same
seed is handed to ``env.reset`` (the human's noise). So a seed range names a set of episodes exactly, and
"held-out" means a seed range disjoint from the training ones.

:class:`EpisodeRunner` rolls one episode out in ``hrc_env/PayloadCarry-v0`` with the robot driven by the
expert or by any ``act(obs)`` policy (optionally mixed with the expert, for DAgger), and records per step the
robot's observation, the executed robot action, the expert's robot action at that state (from the exact env
state, not the float32 observation), the human's action, α, β, and the solver's status, iterations and time.
One :class:`~experts.expert.GNEExpert` with ``players="both"`` serves both the robot label and, for the
``"expert"`` human, the human's action: one solve per step.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from experts.safety import SafetyFilter
from hrc_env.config import TaskConfig, check_range
from hrc_env.humans import GoalSeekingHuman, HumanModel, PolicyHuman, VirtualTargetHuman
from hrc_env.metrics import final_state
from hrc_env.protocol import Policy
from hrc_env.registration import ENV_ID
from hrc_env.scenarios import Scenario, ScenarioSampler, paper_scenario, random_scenario

HUMANS = ("expert", "virtual_target", "goal_seeking")
"""Human models an episode can use: the game's own human side, the paper's noisy virtual-target follower, and
a goal-seeker that ignores the robot."""

STATUS = {"none": -1, "converged": 0, "cold_restart": 1, "fallback": 2, "unrecovered": 3, "late_iterate": 4,
          "failed_iterate": 5}  # fmt: skip
"""Per-step solver status codes: no solve this step, a converged (warm) solve, converged only after a cold
restart, the previous plan's next input (a *fallback* action), no converged solve and no plan (the last
iterate was applied, the label is unreliable), a solve cut by the expert's deadline whose iterate's plan
answered the step (``GNEExpert(deadline=..., anytime=True)``; without a deadline it never occurs), or a step of
the soft game whose solves all failed, answered by the plan of its best iterate (``GNEExpert(obstacles="soft"
| "fallback")``; the paper's expert, the datasets', never gives it)."""

REPLAYED = (STATUS["fallback"], STATUS["unrecovered"])
"""Codes of the steps no solve of the step's own game answered: a replayed plan or an unrecovered iterate
(a dataset's ``fallback`` column)."""


def _check_weights(name: str, interval: tuple[float, float] | None, values: tuple[float, ...]) -> None:
    if interval is not None:
        if len(interval) != 2:
            raise ValueError(f"{name} must be a (low, high) pair, got {interval!r}")
        check_range(f"{name}[0]", interval[0], 0.0, 1.0)
        check_range(f"{name}[1]", interval[1], 0.0, 1.0)
        if interval[0] > interval[1]:
            raise ValueError(f"{name} must satisfy low <= high, got {interval!r}")
    for value in values:
        check_range(f"{name}_set entries", value, 0.0, 1.0)


@dataclass(frozen=True)
class EpisodeDistribution:
    """How an episode seed becomes a scenario, weights and a human model.

    Attributes:
        obstacles: ``(min, max)`` obstacle count, drawn uniformly, within ``[0, config.max_obstacles]``.
        alpha: ``(low, high)`` range of α, drawn uniformly per episode (ignored when ``alpha_set`` is given).
        alpha_set: A finite set of α values drawn uniformly instead of the range (empty: use the range).
        beta: ``(low, high)`` range of β; ``None`` (and an empty ``beta_set``) means β = α.
        beta_set: A finite set of β values (empty: use ``beta``).
        humans: ``(name, weight)`` mix of human models in :data:`HUMANS`; weights are normalised.
        noise_std: Acceleration noise of the virtual-target human per axis [m/s²]; ``None`` is the paper's
            ``a_max / 5``.
        paper_scenario: A paper scenario number (1, 2, 3) used for every episode instead of random ones.
        max_steps: Step budget per episode (``None``: the full ``T_f / dt``).
        expert_margin: Obstacle margin δ [m] of the expert that drives, labels and is compared in these
            episodes (:class:`experts.expert.GNEExpert` ``margin``), in ``[0, config.workspace_bound]``; ``0`` is
            the paper's expert. The environment always checks the true obstacles.
        expert_obstacles: The obstacle formulation of the same expert, ``hard`` (the paper's), ``soft`` or
            ``fallback`` (:class:`experts.expert.GNEExpert` ``obstacles``). :meth:`to_dict` leaves it out when it
            is ``"hard"``, so the descriptions (and fingerprints) of existing datasets and checkpoints stay valid.
        config: The task configuration.
    """

    obstacles: tuple[int, int] = (0, 2)
    alpha: tuple[float, float] = (0.05, 0.5)
    alpha_set: tuple[float, ...] = ()
    beta: tuple[float, float] | None = None
    beta_set: tuple[float, ...] = ()
    humans: tuple[tuple[str, float], ...] = (("expert", 0.5), ("virtual_target", 0.5))
    noise_std: float | None = None
    paper_scenario: int | None = None
    max_steps: int | None = None
    expert_margin: float = 0.0
    expert_obstacles: str = "hard"
    config: TaskConfig = field(default_factory=TaskConfig)

    def __post_init__(self) -> None:
        low, high = self.obstacles
        if not 0 <= low <= high <= self.config.max_obstacles:
            raise ValueError(
                f"obstacles must satisfy 0 <= min <= max <= config.max_obstacles={self.config.max_obstacles}, "
                f"got {self.obstacles!r}"
            )
        _check_weights("alpha", self.alpha, self.alpha_set)
        _check_weights("beta", self.beta, self.beta_set)
        if not self.humans:
            raise ValueError(f"humans must name at least one model of {HUMANS}")
        for name, weight in self.humans:
            if name not in HUMANS:
                raise ValueError(f"humans: model must be one of {HUMANS}, got {name!r}")
            if not (math.isfinite(weight) and weight >= 0):
                raise ValueError(f"humans: weight of {name!r} must be in [0, inf), got {weight!r}")
        if sum(weight for _, weight in self.humans) <= 0:
            raise ValueError("humans: the weights must not all be zero")
        if self.noise_std is not None and not (math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"noise_std must be in [0, inf) or None, got {self.noise_std!r}")
        if self.paper_scenario is not None and self.paper_scenario not in (1, 2, 3):
            raise ValueError(f"paper_scenario must be 1, 2, 3 or None, got {self.paper_scenario!r}")
        if self.max_steps is not None and not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be an integer in [1, inf) or None, got {self.max_steps!r}")
        check_range("expert_margin", self.expert_margin, 0.0, self.config.workspace_bound, closed=True)
        if self.expert_obstacles not in ("hard", "soft", "fallback"):  # experts.expert.OBSTACLE_FORMULATIONS
            raise ValueError(
                f"expert_obstacles must be one of ('hard', 'soft', 'fallback'), got {self.expert_obstacles!r}"
            )

    @property
    def alpha_range(self) -> tuple[float, float]:
        """The smallest interval holding every α this distribution draws."""
        values = self.alpha_set or self.alpha
        return float(min(values)), float(max(values))

    def draw(self, seed: int) -> Episode:
        """The episode of ``seed`` (the same seed always gives the same episode)."""
        rng = np.random.default_rng(seed)
        names = [name for name, _ in self.humans]
        weights = np.array([weight for _, weight in self.humans], dtype=float)
        human = names[int(rng.choice(len(names), p=weights / weights.sum()))]
        if self.paper_scenario is not None:
            scenario = paper_scenario(self.paper_scenario, payload_length=self.config.payload_length)
        else:
            count = int(rng.integers(self.obstacles[0], self.obstacles[1] + 1))
            scenario = random_scenario(rng, count, sampler=ScenarioSampler(config=self.config))
        alpha = float(rng.choice(self.alpha_set)) if self.alpha_set else float(rng.uniform(*self.alpha))
        if self.beta_set:
            beta = float(rng.choice(self.beta_set))
        else:
            beta = alpha if self.beta is None else float(rng.uniform(*self.beta))
        return Episode(int(seed), scenario, alpha, beta, human)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description (for dataset and checkpoint metadata)."""
        out = asdict(self)
        out["config"] = repr(self.config)
        if out["expert_obstacles"] == "hard":
            del out["expert_obstacles"]
        return out


@dataclass(frozen=True)
class Episode:
    """One episode: its seed, scenario, weights and human model."""

    seed: int
    scenario: Scenario
    alpha: float
    beta: float
    human: str

    def options(self) -> dict[str, Any]:
        """The ``env.reset`` options that start this episode."""
        return {"scenario": self.scenario, "alpha": self.alpha, "beta": self.beta}

    def record(self, max_obstacles: int) -> dict[str, Any]:
        """The episode as plain arrays (Minari episode ``options``); :func:`scenario_from_record` inverts it."""
        s = self.scenario
        obstacles = np.zeros((max_obstacles, 4))
        obstacles[: s.n_obstacles, :3] = s.obstacles
        obstacles[: s.n_obstacles, 3] = 1.0
        return {
            "alpha": self.alpha,
            "beta": self.beta,
            "human": self.human,
            "scenario": {
                "human_start": np.array(s.human_start),
                "robot_start": np.array(s.robot_start),
                "human_target": np.array(s.human_target),
                "final_heading": s.final_heading,
                "obstacles": obstacles,
                "name": s.name,
            },
        }


def scenario_from_record(record: Mapping[str, Any]) -> Scenario:
    """Rebuild a :class:`Scenario` from the ``scenario`` entry of :meth:`Episode.record`."""
    obstacles = np.asarray(record["obstacles"], dtype=float).reshape(-1, 4)
    return Scenario(
        human_start=np.asarray(record["human_start"]),
        robot_start=np.asarray(record["robot_start"]),
        human_target=np.asarray(record["human_target"]),
        final_heading=float(record["final_heading"]),
        obstacles=obstacles[obstacles[:, 3] > 0.5, :3],
        name=str(record["name"]),
    )


@dataclass
class EpisodeRecord:
    """What one closed-loop episode of ``T`` steps recorded (step ``k`` acts on ``observations[k]``).

    Attributes:
        spec: The episode.
        observations: ``(T+1, n_obs)`` robot observations (float32).
        actions: ``(T, 2)`` executed robot actions (float32).
        expert_actions: ``(T, 2)`` the expert's robot action at each state; NaN where the expert did not solve.
        human_actions: ``(T, 2)`` the human's normalized actions.
        rewards: ``(T,)`` robot rewards.
        terminations: ``(T,)`` terminated flags.
        truncations: ``(T,)`` truncated flags.
        solver_status: ``(T,)`` codes of :data:`STATUS`.
        solver_iterations: ``(T,)`` Newton iterations of the step's solves (retries summed).
        solver_time: ``(T,)`` wall time of the step's solves [s].
        expert_executed: ``(T,)`` whether the executed action was the expert's.
        act_time: ``(T,)`` wall time of the robot controller per action [s] (the solve for the expert).
        metrics: The run metrics (:func:`hrc_env.metrics.episode_metrics`), where the run ended
            (:func:`hrc_env.metrics.final_state`), ``dropped`` and ``success``.
        expert_plans: ``(T, 2, N, 2)`` the expert's plan at each state (:meth:`experts.expert.GNEExpert.plan`:
            human and robot, the next ``N`` normalized inputs, the first being the label); NaN where the expert
            did not solve or had no plan; ``None`` for an expert without ``plan()``.
        human_observations: ``(T, n_obs)`` the human's observation at each step (float32), what
            ``human_actions`` answered; ``None`` unless the run was asked to record them.
    """

    spec: Episode
    observations: np.ndarray
    actions: np.ndarray
    expert_actions: np.ndarray
    human_actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    solver_status: np.ndarray
    solver_iterations: np.ndarray
    solver_time: np.ndarray
    expert_executed: np.ndarray
    act_time: np.ndarray
    metrics: dict[str, float]
    expert_plans: np.ndarray | None = None
    human_observations: np.ndarray | None = None

    @property
    def steps(self) -> int:
        """Number of steps ``T``."""
        return int(self.actions.shape[0])


class EpisodeRunner:
    """Runs episodes of an :class:`EpisodeDistribution` in one reused env with one reused expert.

    Args:
        distribution: Where episodes come from.
        expert: The expert; ``None`` builds a ``GNEExpert("both")`` without a deadline for the distribution's
            config, margin and formulation (slow the first time in a process: the game is compiled once and
            cached).
    """

    def __init__(self, distribution: EpisodeDistribution, expert: Any = None) -> None:
        if expert is None:
            from experts.expert import GNEExpert

            expert = GNEExpert(
                "both", config=distribution.config, margin=distribution.expert_margin,
                obstacles=distribution.expert_obstacles, deadline=None,
            )  # fmt: skip
        self.distribution = distribution
        self.expert = expert
        self._expert_human = PolicyHuman(expert.policies()["human"])
        self.env = gym.make(ENV_ID, config=distribution.config, max_cycles=distribution.max_steps)

    @property
    def game_human(self) -> HumanModel:
        """The game expert's human side (model ``"expert"``), sharing the runner's expert and its solves."""
        return self._expert_human

    def _human(self, name: str) -> HumanModel:
        if name == "expert":
            return self._expert_human
        if name == "virtual_target":
            return VirtualTargetHuman(noise_std=self.distribution.noise_std)
        return GoalSeekingHuman()

    def _solve(self, situation: Any) -> tuple[np.ndarray, int, int, float]:
        """The expert's robot action at ``situation``, with the step's status code, iterations and time."""
        stats = self.expert.stats
        n0, cold0, fallback0 = len(stats.solve_times), stats.cold_restarts, stats.fallbacks
        lost0, late0, failed0 = stats.unrecovered + stats.braked, stats.late_iterates, stats.failed_iterates
        actions = self.expert.act_situation(situation)
        if stats.unrecovered + stats.braked > lost0:  # no plan: a failed iterate, or braking on a deadline
            status = STATUS["unrecovered"]
        elif stats.late_iterates > late0:  # cut by the deadline, answered by its iterate's plan
            status = STATUS["late_iterate"]
        elif stats.failed_iterates > failed0:  # the soft game's solves all failed: its best iterate's plan
            status = STATUS["failed_iterate"]
        elif stats.fallbacks > fallback0:
            status = STATUS["fallback"]
        elif stats.cold_restarts > cold0:
            status = STATUS["cold_restart"]
        else:
            status = STATUS["converged"]
        return actions[1], status, int(sum(stats.iterations[n0:])), float(sum(stats.solve_times[n0:]))

    def run(
        self,
        spec: Episode,
        robot: Policy | None = None,
        *,
        label: bool = True,
        beta_mix: float = 0.0,
        mix_rng: np.random.Generator | None = None,
        safety: SafetyFilter | None = None,
        record_human: bool = False,
        human: HumanModel | None = None,
    ) -> EpisodeRecord:
        """Roll ``spec`` out; the robot is the expert (``robot=None``) or ``robot``.

        Args:
            spec: The episode.
            robot: An ``act(obs)`` policy on the robot's observation; ``None`` drives the robot with the expert.
            label: Solve the expert at every state even when it neither drives the robot nor the human (DAgger).
            beta_mix: Probability per step of executing the expert's action instead of ``robot``'s (DAgger's
                mixture); needs ``mix_rng``.
            mix_rng: The generator of the mixture draws.
            safety: A :class:`~experts.safety.SafetyFilter` (without a wrapped controller) applied to every
                executed robot action, the expert's included; its time counts in ``act_time``.
            record_human: Also record the human's observation at every step (``human_observations``).
            human: Drive the human with this model instead of the episode's (``spec.human``), e.g. to compare a
                learned human with the game human on the same episodes.
        """
        if beta_mix > 0 and mix_rng is None:
            raise ValueError("beta_mix > 0 needs mix_rng")
        env, core = self.env, self.env.unwrapped
        core.human = human if human is not None else self._human(spec.human)  # type: ignore[attr-defined]
        self.expert.reset()
        self.expert.stats.clear()  # per-step numbers are recorded below; keep the lists short
        reset = getattr(robot, "reset", None)
        if callable(reset):
            reset()
        if safety is not None:
            safety.reset()
        obs, _ = env.reset(seed=spec.seed, options=spec.options())
        need_expert = robot is None or label or beta_mix > 0 or (human is None and spec.human == "expert")
        if need_expert and getattr(self.expert, "deadline", None) is not None:
            # a real-time expert starts from a converged first plan, solved before the loop (GNEExpert.prime)
            self.expert.prime_situation(core.situation())  # type: ignore[attr-defined]
        rows: list[tuple[Any, ...]] = []
        plan_of = getattr(self.expert, "plan", None)
        no_plan = np.full((2, int(getattr(self.expert, "horizon", 0)), 2), np.nan)
        plans: list[np.ndarray] = []
        observations = [obs]
        human_observations: list[np.ndarray] = []
        info: dict[str, Any] = {}
        done = False
        while not done:
            if record_human:
                human_observations.append(core.human_observation)  # type: ignore[attr-defined]
            expert_action, status, iterations, solve_time = np.full(2, np.nan), STATUS["none"], 0, 0.0
            if need_expert:
                expert_action, status, iterations, solve_time = self._solve(core.situation())  # type: ignore[attr-defined]
            if plan_of is not None:
                plans.append(plan_of() if need_expert else no_plan)
            action, act_time, executed = self._robot_action(obs, robot, expert_action, solve_time, beta_mix, mix_rng)
            if safety is not None:
                start = time.perf_counter()
                action = safety.filter(obs, action)
                act_time += time.perf_counter() - start
            obs, reward, terminated, truncated, info = env.step(action)
            observations.append(obs)
            rows.append(
                (
                    action,
                    expert_action,
                    info["human_action"],
                    reward,
                    terminated,
                    truncated,
                    status,
                    iterations,
                    solve_time,
                    executed,
                    act_time,
                )
            )
            done = terminated or truncated
        ended = final_state(core.core.trajectory())  # type: ignore[attr-defined]
        record = self._record(spec, observations, rows, {**info["episode"], **ended})
        if plan_of is not None:
            record.expert_plans = np.asarray(plans, dtype=np.float32)
        if record_human:
            record.human_observations = np.asarray(human_observations, dtype=np.float32)
        return record

    @staticmethod
    def _robot_action(
        obs: np.ndarray,
        robot: Policy | None,
        expert_action: np.ndarray,
        solve_time: float,
        beta_mix: float,
        mix_rng: np.random.Generator | None,
    ) -> tuple[np.ndarray, float, bool]:
        """The executed robot action, the controller's time, and whether it was the expert's."""
        if robot is None:
            return expert_action, solve_time, True
        start = time.perf_counter()
        action = np.asarray(robot.act(obs), dtype=float)
        act_time = time.perf_counter() - start
        executed = beta_mix > 0 and mix_rng is not None and mix_rng.random() < beta_mix
        return (expert_action if executed else action), act_time, executed

    def _record(
        self, spec: Episode, observations: list[np.ndarray], rows: list[tuple[Any, ...]], metrics: dict
    ) -> EpisodeRecord:
        cols = list(zip(*rows, strict=True))
        metrics = dict(metrics)
        metrics["dropped"] = float(metrics["max_distance_error"] > self.distribution.config.drop_distance)
        metrics["success"] = float(metrics["collision_free"] and not metrics["dropped"])
        return EpisodeRecord(
            spec=spec,
            observations=np.asarray(observations, dtype=np.float32),
            actions=np.asarray(cols[0], dtype=np.float32),
            expert_actions=np.asarray(cols[1], dtype=np.float32),
            human_actions=np.asarray(cols[2], dtype=np.float32),
            rewards=np.asarray(cols[3], dtype=np.float64),
            terminations=np.asarray(cols[4], dtype=bool),
            truncations=np.asarray(cols[5], dtype=bool),
            solver_status=np.asarray(cols[6], dtype=np.int8),
            solver_iterations=np.asarray(cols[7], dtype=np.int32),
            solver_time=np.asarray(cols[8], dtype=np.float64),
            expert_executed=np.asarray(cols[9], dtype=bool),
            act_time=np.asarray(cols[10], dtype=np.float64),
            metrics=metrics,
        )

    def close(self) -> None:
        """Close the env."""
        self.env.close()
