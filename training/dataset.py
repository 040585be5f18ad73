"""``hrc dataset``: expert demonstrations over randomised scenarios, as a Minari dataset.

Generation is sharded: a shard is a fixed block of episode seeds and one job of
:func:`experts.experiment.runner.run_jobs`, which runs shards in a process pool (default), serially, or on Ray,
and stores each finished shard at once in its own file of a work directory. A killed run therefore resumes where
it stopped, with no episode lost or generated twice; the same seeds give the same data whatever the backend or the
worker count (episodes depend only on their seed, see :mod:`training.episodes`). When every shard is done the
episodes are assembled, in seed order, into a Minari dataset (HDF5 storage) that
``minari.load_dataset(dataset_id)`` reads offline from ``$MINARI_DATASETS_PATH`` (or ``~/.minari/datasets``).
The dataset is assembled in a hidden directory beside its final place and renamed into place when complete
(:func:`write_minari`), so a run killed at any moment, in the shards or in the assembly, leaves nothing that blocks
a rerun, and the rerun gives the episodes of an uninterrupted run.

Layout of one Minari episode of ``T`` steps: ``observations`` ``(T+1, n_obs)`` robot observations;
``actions`` ``(T, 2)`` the executed robot actions (the expert's); ``rewards``, ``terminations``,
``truncations``; ``infos`` with ``T+1`` rows (Minari's convention: row 0 belongs to ``reset``, row ``k+1`` to
the step from ``observations[k]``): ``expert_action``, ``human_action``, ``alpha``, ``beta``,
``solver_status`` (:data:`training.episodes.STATUS`, -1 in row 0), ``solver_iterations``, ``solver_time``,
``solver_failed`` (the step's solve did not converge at the first try), ``fallback`` (no solve of the step's
game answered it: the previous plan's next input, or an unrecovered iterate; a deadline's iterate plan,
``solver_status`` 4, is not one), ``expert_executed``,
``act_time`` and ``expert_plan`` ``(T+1, 2, N, 2)``: the expert's whole plan at the step (human and robot,
their next ``N`` normalized inputs, the first being the label; NaN in row 0 and where there was none), for
supervising more than the first action. Failed solves and fallbacks are flagged there, never dropped. Each
episode's Minari ``seed`` is its episode seed and its ``options`` hold the scenario, α, β and the human model.
The dataset metadata holds the generator's config (``hrc_generator``), the code version, the env id and
version, and the seed range.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
import time
import uuid
import warnings
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from experts.experiment.integrity import pid_alive
from experts.experiment.runner import Job, ResultStore, run_jobs
from experts.experiment.version import code_label
from hrc_env.registration import ENV_ID
from training.episodes import REPLAYED, STATUS, EpisodeDistribution, EpisodeRecord, EpisodeRunner

DEFAULT_DATASET_ID = "hrc/payload-carry/expert-v0"
"""Minari id of the default demonstrations (``namespace/env/name-vN``)."""


def env_version(env_id: str = ENV_ID) -> int:
    """The version number of a Gymnasium id ``name-vN``."""
    try:
        return int(env_id.rsplit("-v", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"env id must end in -vN, got {env_id!r}") from None


@dataclass(frozen=True)
class StorageConfig:
    """Where ``hrc dataset`` keeps its shards and writes the dataset (the data do not depend on it)."""

    work_dir: str | None = None
    """Shard store, for resuming; ``None`` is ``$HRC_WORK_DIR/<dataset id>`` (``HRC_WORK_DIR`` defaults to
    ``~/.cache/hrc_game/datasets``)."""
    root: str | None = None
    """Minari datasets directory; ``None`` is ``$MINARI_DATASETS_PATH`` (or ``~/.minari/datasets``)."""
    force: bool = False
    """Replace an existing dataset with the same id."""


@dataclass(frozen=True)
class DatasetConfig:
    """What to generate: the episodes (seed range and distribution) and the sharding.

    Attributes:
        dataset_id: Minari id ``namespace/env/name-vN``.
        episodes: Number of episodes, in ``[1, 10⁷]``.
        seed: First episode seed; episodes use seeds ``seed .. seed + episodes − 1``.
        episodes_per_shard: Episodes per shard (one job, one file), in ``[1, inf)``; the last shard may be shorter.
        distribution: Scenarios, weights, human models and episode length.
    """

    dataset_id: str = DEFAULT_DATASET_ID
    episodes: int = 200
    seed: int = 0
    episodes_per_shard: int = 10
    distribution: EpisodeDistribution = field(default_factory=EpisodeDistribution)

    def __post_init__(self) -> None:
        from minari.dataset.minari_dataset import parse_dataset_id

        try:
            parse_dataset_id(self.dataset_id)
        except (ValueError, AssertionError) as error:
            raise ValueError(f"dataset_id must look like 'namespace/env/name-v0', got {self.dataset_id!r}") from error
        if not (isinstance(self.episodes, int) and 1 <= self.episodes <= 10**7):
            raise ValueError(f"episodes must be an integer in [1, 10000000], got {self.episodes!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"seed must be an integer in [0, inf), got {self.seed!r}")
        if not (isinstance(self.episodes_per_shard, int) and self.episodes_per_shard >= 1):
            raise ValueError(f"episodes_per_shard must be an integer in [1, inf), got {self.episodes_per_shard!r}")

    @property
    def seeds(self) -> range:
        """The episode seeds."""
        return range(self.seed, self.seed + self.episodes)

    def shards(self) -> list[range]:
        """The seed blocks, one per shard."""
        n = self.episodes_per_shard
        return [self.seeds[i : i + n] for i in range(0, self.episodes, n)]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the dataset metadata's ``hrc_generator``)."""
        out = asdict(self)
        out["distribution"] = self.distribution.to_dict()
        return out

    def fingerprint(self) -> str:
        """A hash of everything that determines the data (guards a work directory against mixed configs)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]


@lru_cache(maxsize=4)
def shared_runner(distribution: EpisodeDistribution) -> EpisodeRunner:
    """One runner (env and compiled expert) per worker process and distribution."""
    return EpisodeRunner(distribution)


def generate_shard(distribution: EpisodeDistribution, seeds: range) -> dict[str, Any]:
    """Expert rollouts of ``seeds`` (the job of one shard): the records, their step count, wall and CPU time.

    The CPU time (of this process) is what the throughput per core is computed from: on a shared machine the
    wall time also counts the time the worker waited for a core.
    """
    runner = shared_runner(distribution)
    start, cpu = time.perf_counter(), time.process_time()
    records = [runner.run(distribution.draw(seed)) for seed in seeds]
    return {
        "records": records,
        "steps": sum(r.steps for r in records),
        "time": time.perf_counter() - start,
        "cpu_time": time.process_time() - cpu,
    }


@contextlib.contextmanager
def datasets_root(root: str | Path | None) -> Iterator[None]:
    """Point Minari at ``root`` (``$MINARI_DATASETS_PATH``) for the duration of the block."""
    if root is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _infos(record: EpisodeRecord) -> dict[str, np.ndarray]:
    """Per-step extras with Minari's ``T+1`` rows (row 0 is the reset)."""
    T = record.steps

    def rows(values: np.ndarray, fill: Any) -> np.ndarray:
        head = np.full((1, *values.shape[1:]), fill, dtype=values.dtype)
        return np.concatenate([head, values])

    status = record.solver_status
    plans = {} if record.expert_plans is None else {"expert_plan": rows(record.expert_plans, np.nan)}
    return plans | {
        "expert_action": rows(record.expert_actions, np.nan),
        "human_action": rows(record.human_actions, 0.0),
        "alpha": np.full(T + 1, record.spec.alpha, dtype=np.float32),
        "beta": np.full(T + 1, record.spec.beta, dtype=np.float32),
        "solver_status": rows(status, STATUS["none"]),
        "solver_iterations": rows(record.solver_iterations, 0),
        "solver_time": rows(record.solver_time, 0.0),
        "solver_failed": rows(status >= STATUS["cold_restart"], False),
        "fallback": rows(np.isin(status, REPLAYED), False),
        "expert_executed": rows(record.expert_executed, False),
        "act_time": rows(record.act_time, 0.0),
    }


def episode_buffer(index: int, record: EpisodeRecord, max_obstacles: int) -> Any:
    """One record as a Minari ``EpisodeBuffer``."""
    from minari.data_collector import EpisodeBuffer

    return EpisodeBuffer(
        id=index,
        seed=record.spec.seed,
        options=record.spec.record(max_obstacles),
        observations=record.observations,
        actions=record.actions,
        rewards=record.rewards,
        terminations=record.terminations,
        truncations=record.truncations,
        infos=_infos(record),
    )


STAGING, TRASH = "tmp", "old"
"""Kinds of the hidden siblings ``.<name>.<kind>-<pid>-<token>`` of a dataset directory: a dataset being
assembled, and a replaced one being deleted. Minari lists no hidden directory."""


def is_dataset(path: Path, dataset_id: str) -> bool:
    """Whether ``path`` holds a complete Minari dataset ``dataset_id`` (metadata readable, episodes recorded).

    Minari records the episode count in the metadata after the episodes, so a dataset whose writing stopped
    midway has none.
    """
    try:
        metadata = json.loads((path / "data" / "metadata.json").read_text())
        return metadata["dataset_id"] == dataset_id and int(metadata["total_episodes"]) >= 1
    except (OSError, ValueError, KeyError, TypeError):
        return False


def remove_leftovers(final: Path) -> list[Path]:
    """Delete the staging and trash directories of ``final`` left by processes that died (see :data:`STAGING`)."""
    removed = []
    for kind in (STAGING, TRASH):
        prefix = f".{final.name}.{kind}-"
        for path in sorted(final.parent.glob(prefix + "*")):
            pid = path.name[len(prefix) :].partition("-")[0]
            if pid.isdigit() and not pid_alive(int(pid)):
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path)
    return removed


def _sync(path: Path) -> None:
    """Flush ``path`` (a file or a directory) to disk."""
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def _move_into_place(built: Path, final: Path) -> None:
    """Rename the complete dataset ``built`` to ``final``, replacing what is there.

    Each rename is atomic; between the two of a replacement, ``final`` is absent, which a rerun treats as no
    dataset (the replaced one waits in a trash sibling that :func:`remove_leftovers` deletes).
    """
    for path in [*built.rglob("*"), built]:
        _sync(path)
    trash = None
    if final.exists() or final.is_symlink():
        trash = final.with_name(f".{final.name}.{TRASH}-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        os.rename(final, trash)
    os.rename(built, final)
    _sync(final.parent)
    if trash is not None and trash.is_dir():
        shutil.rmtree(trash)
    elif trash is not None:
        trash.unlink()


def _ensure_namespace(dataset_id: str) -> None:
    """Create the Minari namespace of ``dataset_id`` in the current datasets root if it is missing."""
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces

    namespace = parse_dataset_id(dataset_id)[0]
    if namespace is not None and namespace not in list_local_namespaces():
        create_namespace(namespace)


def write_minari(
    records: list[EpisodeRecord], dataset_id: str, extra_metadata: dict[str, Any], *, description: str, force: bool
) -> Any:
    """Write ``records`` as the local Minari dataset ``dataset_id`` and return it (a ``MinariDataset``).

    The dataset is assembled in a hidden staging directory beside its final place (so on the same filesystem),
    flushed, and renamed into place: a process killed at any moment leaves either no dataset or the complete one,
    plus at most a staging directory that the next run deletes. A directory at the final place that is not a
    complete dataset (see :func:`is_dataset`) is replaced without ``force``.

    Raises:
        FileExistsError: a complete dataset ``dataset_id`` exists and ``force`` is false.
    """
    import minari
    from minari.storage import get_dataset_path

    final = Path(get_dataset_path(dataset_id))
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(final)
    if not force and is_dataset(final, dataset_id):
        raise FileExistsError(f"dataset_id: the Minari dataset {dataset_id!r} exists; pass force=True (--force)")
    K = int(extra_metadata["hrc_max_obstacles"])
    buffers = [episode_buffer(i, record, K) for i, record in enumerate(records)]
    staging = Path(tempfile.mkdtemp(prefix=f".{final.name}.{STAGING}-{os.getpid()}-", dir=final.parent))
    try:
        with datasets_root(staging), warnings.catch_warnings():
            # Minari nags about author e-mail and the like; the metadata that matters is in ``extra_metadata``.
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            dataset = minari.create_dataset_from_buffers(
                dataset_id=dataset_id,
                buffer=buffers,
                env=ENV_ID,
                eval_env=ENV_ID,
                algorithm_name="GNEExpert: receding-horizon non-normalized GNE (experts.expert)",
                author="hrc-game developers",
                code_permalink=extra_metadata["hrc_code_version"],
                description=description,
            )
            dataset.storage.update_metadata(extra_metadata)
        _ensure_namespace(dataset_id)
        _move_into_place(staging / dataset_id, final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return minari.MinariDataset(str(final / "data"))


def generate(
    config: DatasetConfig,
    work_dir: str | Path,
    *,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    force: bool = False,
    root: str | Path | None = None,
) -> dict[str, Any]:
    """Generate (or resume) the shards in ``work_dir`` and assemble the Minari dataset.

    Args:
        config: What to generate.
        work_dir: The shard store; re-running with the same ``work_dir`` resumes.
        backend: ``"process"``, ``"serial"`` or ``"ray"``.
        workers: Process count (default: one per core).
        address: Ray cluster address (``None``: local Ray).
        progress: Show a progress bar.
        force: Overwrite an existing Minari dataset with the same id.
        root: Minari datasets directory (default: ``$MINARI_DATASETS_PATH`` or ``~/.minari/datasets``).

    Returns:
        A report: the dataset, episode and step counts, solver flags and throughput.

    Raises:
        ValueError: ``work_dir`` holds shards of another config.
        FileExistsError: the dataset exists and ``force`` is false.
    """
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    stamp = work / "config.json"
    described = {"fingerprint": config.fingerprint(), "config": config.to_dict()}
    if stamp.exists() and json.loads(stamp.read_text())["fingerprint"] != described["fingerprint"]:
        raise ValueError(f"work_dir {work} holds shards of a different config; use another work_dir or remove it")
    stamp.write_text(json.dumps(described, indent=2, default=str))
    jobs = [
        Job(f"shard{i:06d}", {"distribution": config.distribution, "seeds": seeds})
        for i, seeds in enumerate(config.shards())
    ]
    start = time.perf_counter()
    store = ResultStore(work / "shards")
    results = run_jobs(
        generate_shard,
        jobs,
        store,
        backend=backend,
        workers=workers,
        address=address,
        progress="expert episodes (shards)" if progress else False,
    )
    wall = time.perf_counter() - start
    records = [record for key in sorted(results) for record in results[key]["records"]]
    report = _report(records, results, wall)
    extra = {
        "hrc_generator": json.dumps(config.to_dict(), default=str),
        "hrc_code_version": code_label(),
        "hrc_env_id": ENV_ID,
        "hrc_env_version": env_version(),
        "hrc_max_obstacles": config.distribution.config.max_obstacles,
        "hrc_seeds": [config.seeds.start, config.seeds.stop],
        "hrc_alpha_range": list(config.distribution.alpha_range),
        "hrc_solver_flags": {k: report[k] for k in ("failed_steps", "fallback_steps", "unrecovered_steps")},
    }
    description = (
        f"{config.episodes} receding-horizon GNE expert episodes of {ENV_ID} (seeds {config.seeds.start}.."
        f"{config.seeds.stop - 1}); see training/dataset.py for the layout."
    )
    with datasets_root(root):
        dataset = write_minari(records, config.dataset_id, extra, description=description, force=force)
        report["path"] = str(Path(dataset.storage.data_path).parent)
    report["dataset_id"] = config.dataset_id
    return report


def _report(records: list[EpisodeRecord], results: dict[str, Any], wall: float) -> dict[str, Any]:
    status = np.concatenate([r.solver_status for r in records])
    steps = int(status.size)
    busy = sum(float(r["time"]) for r in results.values())
    cpu = sum(float(r.get("cpu_time", math.nan)) for r in results.values())  # shards stored before had no CPU time
    return {
        "episodes": len(records),
        "steps": steps,
        "failed_steps": int((status >= STATUS["cold_restart"]).sum()),
        "fallback_steps": int((status == STATUS["fallback"]).sum()),
        "unrecovered_steps": int((status == STATUS["unrecovered"]).sum()),
        "late_iterate_steps": int((status == STATUS["late_iterate"]).sum()),
        "success_rate": float(np.mean([r.metrics["success"] for r in records])),
        "steps_per_s_per_worker": steps / busy if busy > 0 else float("nan"),
        "steps_per_cpu_s": steps / cpu if cpu > 0 else float("nan"),
        "wall_time": wall,
    }


# ---------------------------------------------------------------------------------------------- CLI
def default_work_dir(dataset_id: str) -> Path:
    """The shard store of ``dataset_id`` when ``--work-dir`` is not given: ``$HRC_WORK_DIR/<id>``.

    ``HRC_WORK_DIR`` defaults to ``~/.cache/hrc_game/datasets``: the shards are a resumable cache, not a
    result, so they stay out of the working tree.
    """
    root = os.environ.get("HRC_WORK_DIR") or Path.home() / ".cache" / "hrc_game" / "datasets"
    return Path(root).expanduser() / dataset_id.replace("/", "_")
