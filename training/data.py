"""Demonstrations as training arrays: (robot observation, expert robot action) pairs with their provenance.

They come from a Minari dataset written by ``hrc dataset`` (:func:`load_demonstrations`) or from DAgger's
labelled rollouts (:meth:`Demonstrations.from_records`), and aggregate with :meth:`Demonstrations.concat`.
The label of ``observations[i]`` is always the *expert's* action at that state, whatever was executed.
"""

from __future__ import annotations

import json
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hrc_env.observation import observation_size
from hrc_env.registration import ENV_ID
from training.episodes import STATUS, EpisodeRecord

LabelFilter = Literal["all", "no_unrecovered", "converged"]
LABEL_FILTERS: tuple[str, ...] = typing.get_args(LabelFilter)
"""Which labels to train on: every one; all but the unrecovered iterates (the default: a fallback action, or
the plan of an iterate a deadline cut short, is still what the expert did); or only converged solves (warm or
after a cold restart)."""


@dataclass
class Demonstrations:
    """Labelled states.

    Attributes:
        observations: ``(n, n_obs)`` float32 robot observations.
        actions: ``(n, 2)`` float32 expert robot actions (normalized, in the unit disc).
        episodes: ``(n,)`` the episode seed of each row (seeds are unique across aggregated sources).
        status: ``(n,)`` solver status of each label (:data:`training.episodes.STATUS`).
        meta: Provenance: ``env_id``, ``env_version``, ``max_obstacles``, ``seeds`` (list of ``[start, stop)``),
            ``alpha_range``, ``sources``.
    """

    observations: np.ndarray
    actions: np.ndarray
    episodes: np.ndarray
    status: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.observations.shape[0]
        if self.observations.ndim != 2 or self.actions.shape != (n, 2):
            raise ValueError(
                f"observations must be (n, n_obs) and actions (n, 2), got {self.observations.shape} and "
                f"{self.actions.shape}"
            )
        if self.episodes.shape != (n,) or self.status.shape != (n,):
            raise ValueError(f"episodes and status must have shape ({n},)")

    def __len__(self) -> int:
        return int(self.observations.shape[0])

    @property
    def obs_dim(self) -> int:
        """Observation length."""
        return int(self.observations.shape[1])

    @classmethod
    def from_records(cls, records: list[EpisodeRecord], meta: dict[str, Any]) -> Demonstrations:
        """The labelled states of rollouts (rows without an expert label are left out)."""
        obs = np.concatenate([r.observations[:-1] for r in records])
        labels = np.concatenate([r.expert_actions for r in records])
        episodes = np.concatenate([np.full(r.steps, r.spec.seed, dtype=np.int64) for r in records])
        status = np.concatenate([r.solver_status for r in records])
        keep = np.isfinite(labels).all(axis=1) & (status != STATUS["none"])
        return cls(obs[keep], labels[keep], episodes[keep], status[keep], dict(meta))

    def select(self, mask: np.ndarray) -> Demonstrations:
        """The rows where ``mask`` holds."""
        return Demonstrations(
            self.observations[mask], self.actions[mask], self.episodes[mask], self.status[mask], dict(self.meta)
        )

    def filter(self, mode: str) -> Demonstrations:
        """Keep the labels of :data:`LABEL_FILTERS` ``mode``."""
        if mode not in LABEL_FILTERS:
            raise ValueError(f"label filter must be one of {LABEL_FILTERS}, got {mode!r}")
        if mode == "all":
            return self
        if mode == "no_unrecovered":
            return self.select(self.status != STATUS["unrecovered"])
        return self.select(np.isin(self.status, (STATUS["converged"], STATUS["cold_restart"])))

    def concat(self, other: Demonstrations) -> Demonstrations:
        """Aggregate (DAgger): rows of both; the metadata lists both seed ranges and sources."""
        if other.obs_dim != self.obs_dim:
            raise ValueError(f"observation dimensions differ: {self.obs_dim} and {other.obs_dim}")
        meta = dict(self.meta)
        meta["seeds"] = list(self.meta.get("seeds", [])) + list(other.meta.get("seeds", []))
        meta["sources"] = list(self.meta.get("sources", [])) + list(other.meta.get("sources", []))
        return Demonstrations(
            np.concatenate([self.observations, other.observations]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.episodes, other.episodes]),
            np.concatenate([self.status, other.status]),
            meta,
        )

    def repeat(self, times: int) -> Demonstrations:
        """Every row ``times`` times (over-weighting a source when aggregated; episodes stay whole in a split)."""
        if not (isinstance(times, int) and times >= 1):
            raise ValueError(f"times must be an integer in [1, inf), got {times!r}")
        if times == 1:
            return self
        return Demonstrations(
            np.tile(self.observations, (times, 1)),
            np.tile(self.actions, (times, 1)),
            np.tile(self.episodes, times),
            np.tile(self.status, times),
            dict(self.meta),
        )

    def split(self, val_fraction: float, seed: int) -> tuple[Demonstrations, Demonstrations]:
        """Split by episode (never inside one: consecutive states are nearly equal) into train and validation."""
        unique = np.unique(self.episodes)
        rng = np.random.default_rng(seed)
        shuffled = rng.permutation(unique)
        n_val = round(val_fraction * unique.size)
        if val_fraction > 0 and unique.size >= 2:
            n_val = min(max(n_val, 1), unique.size - 1)
        val = np.isin(self.episodes, shuffled[:n_val])
        return self.select(~val), self.select(val)


def _open_minari(source: str | Path, root: str | Path | None) -> Any:
    """A ``MinariDataset`` from a directory (the dataset's or its ``data/``) or a local dataset id."""
    import minari
    from minari.dataset.minari_dataset import MinariDataset

    from training.dataset import datasets_root

    path = Path(source)
    if path.is_dir():
        data = path / "data" if (path / "data").is_dir() else path
        if not (data / "metadata.json").exists():
            raise FileNotFoundError(f"dataset: {path} is a directory but not a Minari dataset (no metadata.json)")
        return MinariDataset(data)
    with datasets_root(root):
        try:
            return minari.load_dataset(str(source), download=False)
        except (FileNotFoundError, ValueError) as error:
            raise FileNotFoundError(
                f"dataset: {str(source)!r} is neither a directory nor a local Minari dataset id "
                f"(looked in {root or 'MINARI_DATASETS_PATH / ~/.minari/datasets'}); "
                "generate it with `hrc dataset --dataset-id ...`"
            ) from error


def load_demonstrations(source: str | Path, *, root: str | Path | None = None, env_id: str = ENV_ID) -> Demonstrations:
    """Read the demonstrations of a Minari dataset written by ``hrc dataset``.

    Args:
        source: A local Minari dataset id, or the dataset's directory.
        root: Minari datasets directory for an id (default: ``$MINARI_DATASETS_PATH``).
        env_id: The env the caller trains for; the dataset must come from it.

    Raises:
        FileNotFoundError: no such dataset.
        ValueError: the dataset is for another env (id or version) or has the wrong observation size.
    """
    dataset = _open_minari(source, root)
    meta = dataset.storage.metadata
    found = meta.get("hrc_env_id", dataset.spec.env_spec.id if dataset.spec.env_spec else None)
    if found != env_id:
        raise ValueError(f"dataset {source}: recorded in env {found!r}, expected {env_id!r}")
    K = int(meta.get("hrc_max_obstacles", 3))
    obs_dim = int(np.prod(dataset.observation_space.shape))
    if obs_dim != observation_size(K):
        raise ValueError(f"dataset {source}: observations have {obs_dim} entries, expected {observation_size(K)}")
    obs, labels, episodes, status = [], [], [], []
    seeds = [int(m["seed"]) for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]
    for episode, seed in zip(dataset.iterate_episodes(), seeds, strict=True):
        obs.append(np.asarray(episode.observations[:-1], dtype=np.float32))
        labels.append(np.asarray(episode.infos["expert_action"][1:], dtype=np.float32))
        status.append(np.asarray(episode.infos["solver_status"][1:], dtype=np.int8))
        episodes.append(np.full(len(episode), seed, dtype=np.int64))
    try:
        generator = json.loads(meta.get("hrc_generator", "{}"))
    except (TypeError, ValueError):
        generator = {}
    info = {
        "expert_margin": float(generator.get("distribution", {}).get("expert_margin", 0.0)),
        "env_id": found,
        "env_version": int(meta.get("hrc_env_version", 0)),
        "max_obstacles": K,
        "seeds": [list(meta.get("hrc_seeds", [min(seeds), max(seeds) + 1]))],
        "alpha_range": list(meta.get("hrc_alpha_range", [0.0, 1.0])),
        "sources": [str(meta.get("dataset_id", source))],
    }
    demos = Demonstrations(
        np.concatenate(obs), np.concatenate(labels), np.concatenate(episodes), np.concatenate(status), info
    )
    return demos.select(np.isfinite(demos.actions).all(axis=1))
