"""``hrc label``: the expert's labels on the states a controller visits.

A controller (a policy export, ``.ts`` / ``.npz`` / ``.onnx``) is rolled out in closed loop on a range of
episode seeds; at every step the game expert solves from the exact env state (one warm-started solve per step,
shared with the game human when it is the episode's human) and its robot action is recorded beside the
observation. These are DAgger's data (:mod:`training.dagger` aggregates them and retrains) and the
demonstration states of PPO's demonstration loss (``hrc ppo --labels DIR``): the states a fine-tuned robot
reaches with its partner, where the expert's demonstrations of its own rollouts are sparse.

Episodes are stored in shards of ``OUT/rollouts`` (one file per shard, skipped when present), so a killed run
resumes where it stopped; the folder records the settings that wrote it and refuses to be resumed with others.
:func:`load_labels` reads a folder back as :class:`training.data.Demonstrations`, ``hrc dagger`` iteration
folders included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment.runner import Job, ResultStore, RunnerConfig, run_jobs
from experts.safety import SafetyFilter, SafetyFilterConfig
from hrc_env.registration import ENV_ID
from training.data import Demonstrations
from training.dataset import shared_runner
from training.episodes import EpisodeDistribution, EpisodeRecord

ROLLOUTS = "rollouts"
"""The sub-folder of a label folder that holds the shards."""


@dataclass(frozen=True)
class LabelConfig:
    """Which controller to roll out, on which seeds, and where the labelled episodes go."""

    policy: str
    """The controller rolled out: a policy export (``.ts``, ``.npz``, ``.onnx``)."""
    out: str = "results/labels"
    """Output folder (the shards in ``OUT/rollouts``)."""
    episodes: int = 500
    """Episodes, in [1, 10⁷]."""
    seed: int = 5_000_000
    """First episode seed; episode ``k`` uses ``seed + k`` (keep it away from the evaluation seeds)."""
    beta_mix: float = 0.0
    """Probability of executing the expert's action instead of the controller's at each step, in [0, 1]."""
    episodes_per_shard: int = 20
    """Episodes per parallel job (and per file), in [1, 10⁶]."""

    def __post_init__(self) -> None:
        for name, low, high in (("episodes", 1, 10**7), ("episodes_per_shard", 1, 10**6), ("seed", 0, 2**62)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        if not (math.isfinite(self.beta_mix) and 0.0 <= self.beta_mix <= 1.0):
            raise ValueError(f"beta_mix must be in [0, 1], got {self.beta_mix!r}")
        if not Path(self.policy).is_file():
            raise FileNotFoundError(f"policy: no policy export at {self.policy}")

    def shards(self) -> list[range]:
        """The seeds of each shard."""
        seeds, n = range(self.seed, self.seed + self.episodes), self.episodes_per_shard
        return [seeds[i : i + n] for i in range(0, self.episodes, n)]


@lru_cache(maxsize=4)
def cached_controller(path: str) -> Any:
    """The ``act(obs)`` of a policy file, loaded once per process (single-threaded torch: one per worker)."""
    import torch

    from training.deploy import load_controller

    torch.set_num_threads(1)
    return load_controller(path, env_id=ENV_ID)


def rollout_shard(
    policy: str,
    distribution: EpisodeDistribution,
    seeds: range,
    beta_mix: float,
    safety: dict[str, Any] | None = None,
) -> list[EpisodeRecord]:
    """Rollouts of ``policy`` with expert labels on ``seeds`` (the job of one shard), behind a filter of ``safety``."""
    runner = shared_runner(distribution)
    learner = cached_controller(policy)
    shield = None if safety is None else SafetyFilter(None, SafetyFilterConfig(**safety), distribution.config)
    return [
        # The mixture generator depends on the seed only: the same episodes whatever the worker.
        runner.run(
            distribution.draw(seed),
            learner,
            label=True,
            beta_mix=beta_mix,
            mix_rng=np.random.default_rng([seed, 0xDA66E5]),
            safety=shield,
        )
        for seed in seeds
    ]


def check_labels(folders: tuple[str, ...], repeat: int) -> None:
    """Validate the ``labels`` and ``labels_repeat`` fields of a training config.

    Raises:
        ValueError: ``repeat`` is not an integer in [1, 1000].
        FileNotFoundError: a folder does not exist.
    """
    if isinstance(repeat, bool) or not isinstance(repeat, int) or not 1 <= repeat <= 1000:
        raise ValueError(f"labels_repeat must be an integer in [1, 1000], got {repeat!r}")
    for folder in folders:
        if not Path(folder).is_dir():
            raise FileNotFoundError(f"labels: no folder {folder}")


def with_labels(demos: Demonstrations | None, folders: tuple[str, ...], repeat: int) -> Demonstrations | None:
    """``demos`` with the labelled states of ``folders``, each repeated ``repeat`` times (``None``: neither)."""
    parts = ([] if demos is None else [demos]) + [load_labels(folder).repeat(repeat) for folder in folders]
    if not parts:
        return None
    out = parts[0]
    for part in parts[1:]:
        out = out.concat(part)
    return out


def label_rollouts(
    config: LabelConfig,
    distribution: EpisodeDistribution,
    runner: RunnerConfig | None = None,
    safety: dict[str, Any] | None = None,
    progress: bool = True,
) -> list[EpisodeRecord]:
    """Roll out (or resume) ``config.policy`` with expert labels; returns the episodes in seed order.

    Args:
        config: The controller, seeds and output.
        distribution: Where the episodes come from (their humans, obstacles and α).
        runner: Parallel backend.
        safety: Roll out behind a safety filter of these settings (:class:`experts.safety.SafetyFilterConfig`
            as a dict; ``None``: bare).
        progress: A progress bar.

    Raises:
        ValueError: ``config.out`` holds episodes of other settings.
    """
    policy = str(Path(config.policy).resolve())
    store = ResultStore(Path(config.out) / ROLLOUTS)
    store.claim({"policy": policy, "beta_mix": config.beta_mix, "episodes_per_shard": config.episodes_per_shard,
                 "seed": config.seed, "distribution": distribution.to_dict(), "safety": safety})  # fmt: skip
    jobs = [
        Job(f"rollout{i:05d}", {"policy": policy, "distribution": distribution, "seeds": seeds,
                                "beta_mix": config.beta_mix, "safety": safety})
        for i, seeds in enumerate(config.shards())
    ]  # fmt: skip
    bar = "labelled rollouts" if progress else False
    results = run_jobs(rollout_shard, jobs, store, progress=bar, **(runner or RunnerConfig()).kwargs())
    return [record for key in sorted(results) for record in results[key]]


def load_labels(folder: str | Path) -> Demonstrations:
    """The expert-labelled states of every shard under ``folder`` (an ``hrc label`` or ``hrc dagger`` output).

    Rows without a converged or fallback label are left out (:meth:`Demonstrations.from_records`).

    Raises:
        FileNotFoundError: no shards under ``folder``.
    """
    records = load_records(folder)
    seeds = np.array([r.spec.seed for r in records])
    return Demonstrations.from_records(records, {"seeds": [[int(seeds.min()), int(seeds.max()) + 1]],
                                                 "sources": [str(folder)]})  # fmt: skip


def load_records(folder: str | Path) -> list[EpisodeRecord]:
    """The labelled episodes of every shard under ``folder``, in shard order.

    Raises:
        FileNotFoundError: no shards under ``folder``.
    """
    root = Path(folder)
    paths = sorted(root.glob(f"**/{ROLLOUTS}/rollout*.pkl"))
    if not paths:
        raise FileNotFoundError(f"labels: no labelled rollouts under {root} (write them with `hrc label`)")
    return [r for path in paths for r in ResultStore(path.parent).load(path.stem)]


def outcomes(records: list[EpisodeRecord]) -> dict[str, float]:
    """Closed-loop rates of the rolled-out controller and how far its actions were from the expert's labels.

    Returns:
        ``episodes``, ``success``, ``reached_goal``, ``collided``, ``dropped`` (fractions of the episodes) and
        ``action_error`` / ``action_error_p90``: the mean and 90th percentile over the labelled steps of
        ``‖a − a*‖`` (normalized actions, so 1 is a full ``a_max``), executed against labelled action.
    """
    errors = np.concatenate([np.linalg.norm(r.actions - r.expert_actions, axis=1) for r in records])
    errors = errors[np.isfinite(errors)]
    rates = {key: float(np.mean([r.metrics[key] for r in records])) for key in ("success", "reached_goal",
                                                                                 "collided", "dropped")}  # fmt: skip
    return {"episodes": float(len(records)), **rates, "action_error": float(errors.mean()),
            "action_error_p90": float(np.percentile(errors, 90))}  # fmt: skip


def outcomes_markdown(rows: dict[str, dict[str, float]]) -> str:
    """The table of :func:`outcomes` per controller (rates in %, action errors in units of ``a_max``)."""
    lines = ["| controller | episodes | success [%] | goal [%] | collided [%] | dropped [%] | ‖a − a*‖ mean / p90 |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, row in rows.items():
        rates = " | ".join(f"{100 * row[key]:.1f}" for key in ("success", "reached_goal", "collided", "dropped"))
        lines.append(f"| {name} | {row['episodes']:.0f} | {rates} | {row['action_error']:.3f} / "
                     f"{row['action_error_p90']:.3f} |")  # fmt: skip
    return "\n".join(lines) + "\n"
