"""The Ray backend on a real local cluster: the process pool's results, resuming a killed driver, no orphans.

One local cluster (``ray.init(num_cpus=2)`` through :func:`experts.experiment.cluster.start_local`) serves the
module and is shut down at its end; its teardown checks that no process of it outlives ``ray.shutdown()``. The
killed-driver test runs a driver that starts its own local Ray, SIGKILLs it mid-run, checks that every process of
that Ray goes, and resumes on the module's cluster through its address.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import ray

from experts.experiment.cluster import descendants, process_table, start_local
from experts.experiment.runner import Job, ResultStore, run_jobs
from experts.reproduction.montecarlo import Condition
from experts.reproduction.reproduce import ReproduceConfig, Reproduction
from tests.experts.experiment.test_runner import SCRIPT
from tests.experts.reproduction.test_reproduce import _untimed
from training.data import load_demonstrations
from training.dataset import DatasetConfig, generate
from training.episodes import EpisodeDistribution

ROOT = str(Path(__file__).resolve().parents[3])
GONE_WITHIN = 15.0
"""Seconds a cluster's processes get to exit (they take about 1 s after a shutdown, 3 s after a killed driver)."""


def children(pid: int) -> dict[int, int]:
    return {child: start for child, (parent, start, _) in process_table().items() if parent == pid}


def wait_until_gone(processes: dict[int, int]) -> dict[int, tuple]:
    """Poll until none of ``processes`` (pid → start time) runs; return those still running at the deadline."""
    deadline = time.monotonic() + GONE_WITHIN  # a guard, not a measurement: the assertion is on what is left
    while (left := descendants(processes, process_table())) and time.monotonic() < deadline:
        time.sleep(0.1)
    table = process_table()
    return {pid: table.get(pid) for pid in left}


@pytest.fixture(scope="module")
def cluster():
    """A local Ray of 2 CPUs for the module; its address. After ``ray.shutdown()``, none of its processes runs."""
    assert not ray.is_initialized()
    before = children(os.getpid())
    start_local(2)
    started = descendants({pid: s for pid, s in children(os.getpid()).items() if pid not in before}, process_table())
    names = {process_table()[pid][2] for pid in started}
    assert {"gcs_server", "raylet"} <= names, names  # the snapshot holds the cluster
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()
    assert wait_until_gone(started) == {}


def double(seed: int) -> int:
    return 2 * seed


def test_jobs_on_ray_give_the_process_pool_results(cluster, tmp_path):
    jobs = [Job(f"j{i:02d}", {"seed": i}) for i in range(12)]
    on_ray = run_jobs(double, jobs, ResultStore(tmp_path / "ray"), backend="ray", progress=False)
    pooled = run_jobs(double, jobs, ResultStore(tmp_path / "pool"), backend="process", workers=2, progress=False)
    assert on_ray == pooled == {f"j{i:02d}": 2 * i for i in range(12)}


def test_dataset_generation_on_ray_gives_the_process_pool_data(cluster, tmp_path):
    distribution = EpisodeDistribution(obstacles=(0, 1), max_steps=4)
    data = {}
    for backend in ("ray", "process"):
        config = DatasetConfig(
            dataset_id=f"hrc/test/{backend}-v0", episodes=4, episodes_per_shard=1, distribution=distribution
        )
        generate(config, tmp_path / backend, backend=backend, workers=2, progress=False, root=tmp_path / "root")
        data[backend] = load_demonstrations(config.dataset_id, root=tmp_path / "root")
    on_ray, pooled = data["ray"], data["process"]
    assert len(on_ray) == len(pooled) > 4
    for field in ("observations", "actions", "episodes"):
        np.testing.assert_array_equal(getattr(on_ray, field), getattr(pooled, field), err_msg=field)


def test_the_reproduction_on_ray_gives_the_process_pool_rows(cluster, tmp_path):
    rows = {}
    for backend in ("ray", "process"):
        config = ReproduceConfig(runs=2, alphas=(0.1,), out=str(tmp_path / backend), max_steps=3, backend=backend,
                                 workers=2, progress=False)  # fmt: skip
        rows[backend] = _untimed(Reproduction(config).scenario3([Condition(0.1, 0.1)], 2, "t")[0])
    assert rows["ray"] == rows["process"] and len(rows["ray"]) == 2


def test_a_killed_ray_driver_leaves_no_ray_process_and_resumes(cluster, tmp_path):
    store = tmp_path / "store"
    env = dict(os.environ, PYTHONPATH=ROOT)
    code = SCRIPT.format(root=ROOT, store=str(store), backend="ray", address=None, count=40)
    driver = subprocess.Popen([sys.executable, "-c", code], env=env)
    deadline = time.monotonic() + 120  # a guard against a hang
    while len(list(store.glob("*.pkl"))) < 4:
        assert driver.poll() is None and time.monotonic() < deadline, "the driver never got going"
        time.sleep(0.05)
    table = process_table()
    run = descendants({driver.pid: table[driver.pid][1]}, table)
    del run[driver.pid]
    assert {"gcs_server", "raylet", "ray::DashboardA"} <= {table[pid][2] for pid in run}  # its own local Ray
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    assert wait_until_gone(run) == {}
    done = len(list(store.glob("*.pkl")))
    assert 4 <= done < 40, "killed mid-run"
    # resume on the module's cluster, through its address (as --address does)
    code = SCRIPT.format(root=ROOT, store=str(store), backend="ray", address=cluster, count=40)
    subprocess.run([sys.executable, "-c", code], env=env, check=True)
    results = ResultStore(store)
    assert results.finished() == [f"j{i:02d}" for i in range(40)]
    assert [results.load(key) for key in results.finished()] == [2 * i for i in range(40)]
