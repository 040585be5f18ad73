"""Parallel, deterministic, resumable job runner for Monte-Carlo runs and dataset shards.

A *job* is a picklable key plus picklable arguments; its result depends only on them (seeds live in the job,
never in the worker), so results do not depend on the worker count or the backend. Each finished job is
written at once to its own file in a store directory (atomically: a temporary file, then a rename; sealed with
its SHA-256, see :mod:`experts.experiment.integrity`), so an interrupted run resumes by skipping the jobs whose
file exists: nothing is lost or computed twice.

Backends: ``"serial"`` (in-process, for debugging and tests), ``"process"`` (a local process pool, the default,
one worker per core) and ``"ray"``. At most twice as many jobs as workers (or cluster CPUs) are in flight.

Ray (``pip install -c constraints.txt -e ".[ray]"``): without an address, ``backend="ray"`` starts a local Ray
with ``workers`` CPUs that dies with the driver, also when the driver is killed (:mod:`experts.experiment.cluster`).
To use an existing cluster, start it (``ray start --head`` on the head node, ``ray start --address=HEAD:6379`` on
the others, the project installed on every node) and pass its address: ``address="HEAD:6379"`` here, ``--address
HEAD:6379`` on the command line (``hrc dataset``, ``hrc dagger``, ``hrc evaluate``, ``hrc reproduce``), or
``address="auto"`` on a node of the cluster. The driver, which writes the store, runs where the command runs; the
cluster is left running when it ends, and a killed driver resumes like any other run. If the process has already
called ``ray.init``, that Ray is used.
"""

from __future__ import annotations

import itertools
import json
import os
import pickle
import re
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from tqdm.auto import tqdm

from experts.experiment.cluster import connect
from experts.experiment.integrity import (
    CorruptArtefactError,
    atomic_write,
    is_sealed,
    remove_stale_temporaries,
    seal,
    unreadable,
    unseal,
)

BACKENDS = ("serial", "process", "ray")
_SAFE = re.compile(r"[^A-Za-z0-9_.=-]+")


@dataclass(frozen=True)
class Job:
    """One unit of work: ``key`` names its result file, ``kwargs`` are the task's arguments."""

    key: str
    kwargs: dict[str, Any]

    def __post_init__(self) -> None:
        if not self.key or _SAFE.sub("", self.key) != self.key:
            raise ValueError(f"key must be non-empty and use only [A-Za-z0-9_.=-], got {self.key!r}")


class ResultStore:
    """One file per finished job in ``root``; the presence of the file means the job is done.

    Each file is the job's pickle sealed with its SHA-256 (:func:`experts.experiment.integrity.seal`) and written
    atomically, so a killed run leaves complete files only, and a file corrupted afterwards is reported by
    :meth:`load` instead of being unpickled. Files written before the envelope (plain pickles) are still read,
    unchecked.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.root)

    def claim(self, settings: dict[str, Any], name: str = "settings.json") -> None:
        """Record what the results of this store are made of, or refuse a store made of something else.

        Results are stored by key, so a store must only be resumed with the settings that wrote it (more jobs
        are fine: they add keys).

        Args:
            settings: A JSON-serialisable description of the jobs (values that JSON lacks become strings).
            name: The file in the store's folder that holds it.

        Raises:
            ValueError: the store holds results made with other settings.
        """
        text = json.dumps(settings, sort_keys=True, default=str)
        path = self.root / name
        if path.exists() and path.read_text() != text:
            raise ValueError(f"{self.root} holds results made with other settings ({path}); use another folder")
        path.write_text(text)

    def path(self, key: str) -> Path:
        """Where the result of ``key`` lives."""
        return self.root / f"{key}.pkl"

    def done(self, key: str) -> bool:
        """Whether ``key`` has a stored result."""
        return self.path(key).exists()

    def save(self, key: str, result: Any) -> None:
        """Store atomically: a killed process leaves either no file or a complete one."""
        atomic_write(self.path(key), seal(pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)))

    def load(self, key: str) -> Any:
        """The stored result of ``key``.

        Raises:
            CorruptArtefactError: the file is corrupted, truncated or not a stored result (delete it to
                recompute the job).
        """
        path = self.path(key)
        data = path.read_bytes()
        try:
            return pickle.loads(unseal(path, data) if is_sealed(data) else data)
        except CorruptArtefactError as error:
            reason = error.reason
        except Exception as error:  # unpickling garbage raises many types
            reason = unreadable(path, "stored result", error).reason
        raise CorruptArtefactError(path, f"{reason}; delete it to recompute the job")

    def finished(self) -> list[str]:
        """Keys of all stored results, sorted."""
        return sorted(p.stem for p in self.root.glob("*.pkl"))


def default_workers() -> int:
    """One worker per available core."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class RunnerConfig:
    """Where :func:`run_jobs` runs its jobs (the results do not depend on it)."""

    backend: Literal["serial", "process", "ray"] = "process"
    """``serial`` (in-process), ``process`` (a local process pool) or ``ray`` (needs the ``[ray]`` extra)."""
    workers: int | None = None
    """Worker processes of the ``process`` backend and CPUs of a local Ray, in [1, inf); ``None`` is one per
    core."""
    address: str | None = None
    """Address of an existing Ray cluster (``ray`` backend, e.g. ``HEAD:6379`` or ``auto``); ``None`` starts a
    local Ray that stops with the run."""

    def __post_init__(self) -> None:
        _check(self.backend, self.workers)

    def kwargs(self) -> dict[str, Any]:
        """``backend``, ``workers`` and ``address`` as keyword arguments of :func:`run_jobs`."""
        return {"backend": self.backend, "workers": self.workers, "address": self.address}


def _check(backend: str, workers: int | None) -> int:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    n = default_workers() if workers is None else workers
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"workers must be an integer in [1, inf), got {workers!r}")
    return int(n)


def _run_serial(task: Callable[..., Any], jobs: list[Job]) -> Iterator[tuple[str, Any]]:
    for job in jobs:
        yield job.key, task(**job.kwargs)


def _bounded(
    jobs: list[Job], capacity: int, submit: Callable[[Job], Any], wait_any: Callable[[list[Any]], list[Any]]
) -> Iterator[tuple[str, Any]]:
    """``(key, handle)`` of each job as it finishes, with at most ``capacity`` in flight (memory stays flat).

    ``submit`` starts a job and returns its handle; ``wait_any`` blocks until some of the handles are finished and
    returns those.
    """
    pending: dict[Any, str] = {}
    queue = iter(jobs)
    for job in itertools.islice(queue, capacity):
        pending[submit(job)] = job.key
    while pending:
        for handle in wait_any(list(pending)):
            yield pending.pop(handle), handle
            following = next(queue, None)
            if following is not None:
                pending[submit(following)] = following.key


def _run_process(task: Callable[..., Any], jobs: list[Job], workers: int) -> Iterator[tuple[str, Any]]:
    with ProcessPoolExecutor(max_workers=workers) as pool:

        def finished(futures: list[Any]) -> list[Any]:
            return list(wait(futures, return_when=FIRST_COMPLETED)[0])

        for key, future in _bounded(jobs, 2 * workers, lambda job: pool.submit(task, **job.kwargs), finished):
            yield key, future.result()


def _run_ray(task: Callable[..., Any], jobs: list[Job], address: str | None, workers: int) -> Iterator[tuple[str, Any]]:
    ray = connect(address, workers)
    remote = ray.remote(task)
    capacity = 2 * max(1, int(ray.cluster_resources().get("CPU", 1)))

    def finished(refs: list[Any]) -> list[Any]:
        return list(ray.wait(refs, num_returns=1)[0])

    for key, ref in _bounded(jobs, capacity, lambda job: remote.remote(**job.kwargs), finished):
        yield key, ray.get(ref)


def run_jobs(
    task: Callable[..., Any],
    jobs: Iterable[Job],
    store: ResultStore,
    *,
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    progress: bool | str = True,
) -> dict[str, Any]:
    """Run every job not yet in ``store`` and return all results (stored and new), keyed and sorted.

    Args:
        task: A module-level (picklable) function called as ``task(**job.kwargs)``.
        jobs: The jobs; keys must be unique.
        store: Where results go, one file per job, written as soon as the job finishes.
        backend: ``"serial"``, ``"process"`` or ``"ray"``.
        workers: Process count, or CPUs of a local Ray (default: one per core); ignored by ``"serial"`` and an
            existing Ray cluster.
        address: Ray cluster address (``None``: a local Ray, see the module).
        progress: Show a tqdm bar; a string is its description.

    Raises:
        ValueError: duplicate keys, an unknown backend, or a bad worker count.
    """
    n = _check(backend, workers)
    jobs = list(jobs)
    keys = [job.key for job in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("jobs must have unique keys")
    todo = [job for job in jobs if not store.done(job.key)]
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), disable=progress is False,
               desc=progress if isinstance(progress, str) else None, smoothing=0.05)  # fmt: skip
    if backend == "serial" or (backend == "process" and n == 1):
        stream = _run_serial(task, todo)
    elif backend == "process":
        stream = _run_process(task, todo, n)
    else:
        stream = _run_ray(task, todo, address, n)
    try:
        for key, result in stream:
            store.save(key, result)
            bar.update(1)
    finally:
        bar.close()
    return {key: store.load(key) for key in sorted(keys)}
