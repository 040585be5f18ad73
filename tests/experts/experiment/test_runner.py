"""The job runner: determinism across backends and worker counts, resume without loss or duplication."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experts.experiment.runner import Job, ResultStore, run_jobs


def draw(seed: int, n: int = 3) -> list[float]:
    """A task whose result depends only on its arguments."""
    return np.random.default_rng(seed).normal(size=n).tolist()


def jobs(count: int) -> list[Job]:
    return [Job(f"run{i:03d}", {"seed": 1000 + i}) for i in range(count)]


def test_same_results_whatever_the_backend_and_worker_count(tmp_path):
    serial = run_jobs(draw, jobs(12), ResultStore(tmp_path / "a"), backend="serial", progress=False)
    pooled = run_jobs(draw, jobs(12), ResultStore(tmp_path / "b"), backend="process", workers=2, progress=False)
    assert serial == pooled and list(serial) == sorted(serial) and len(serial) == 12
    assert serial["run003"] == draw(1003)


def test_resume_skips_finished_jobs(tmp_path):
    store = ResultStore(tmp_path)
    run_jobs(draw, jobs(5), store, backend="serial", progress=False)
    stamps = {k: store.path(k).stat().st_mtime_ns for k in store.finished()}
    calls = []

    def counting(seed, n=3):
        calls.append(seed)
        return draw(seed, n)

    results = run_jobs(counting, jobs(8), store, backend="serial", progress=False)
    assert sorted(calls) == [1005, 1006, 1007]  # only the new ones
    assert {k: store.path(k).stat().st_mtime_ns for k in stamps} == stamps  # the old files untouched
    assert len(results) == 8 and results["run007"] == draw(1007)


SCRIPT = """
import sys, time
sys.path.insert(0, {root!r})
from experts.experiment.runner import Job, ResultStore, run_jobs
def slow(seed):
    time.sleep(0.15)
    return seed * 2
jobs = [Job(f"j{{i:02d}}", {{"seed": i}}) for i in range({count})]
run_jobs(slow, jobs, ResultStore({store!r}), backend={backend!r}, workers=2, address={address!r}, progress=False)
"""
"""A driver of ``count`` slow jobs (``j00``, ``j01`` …, results ``2 i``), to be killed mid-run."""


def test_killed_run_resumes_with_no_lost_or_duplicated_jobs(tmp_path):
    root = str(Path(__file__).resolve().parents[3])
    store_dir = tmp_path / "store"
    code = SCRIPT.format(root=root, store=str(store_dir), backend="serial", address=None, count=20)
    proc = subprocess.Popen([sys.executable, "-c", code])
    deadline = time.time() + 30
    while time.time() < deadline and len(list(store_dir.glob("*.pkl"))) < 5:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = ResultStore(store_dir).finished()
    assert 5 <= len(partial) < 20  # killed mid-way
    subprocess.run([sys.executable, "-c", code], check=True)
    store = ResultStore(store_dir)
    assert store.finished() == [f"j{i:02d}" for i in range(20)]
    assert [store.load(k) for k in store.finished()] == [2 * i for i in range(20)]


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="key"):
        Job("a/b", {})
    with pytest.raises(ValueError, match="unique"):
        run_jobs(draw, [Job("x", {"seed": 1}), Job("x", {"seed": 2})], ResultStore(tmp_path), progress=False)
    with pytest.raises(ValueError, match="backend"):
        run_jobs(draw, jobs(1), ResultStore(tmp_path), backend="mpi", progress=False)
    with pytest.raises(ValueError, match="workers"):
        run_jobs(draw, jobs(1), ResultStore(tmp_path), workers=0, progress=False)


def test_a_store_is_claimed_by_the_settings_that_wrote_it(tmp_path):
    store = ResultStore(tmp_path)
    store.claim({"seed": 1, "range": range(2)})
    store.claim({"range": range(2), "seed": 1})  # the same settings, in another order: fine
    assert json.loads((tmp_path / "settings.json").read_text()) == {"range": "range(0, 2)", "seed": 1}
    with pytest.raises(ValueError, match="holds results made with other settings"):
        ResultStore(tmp_path).claim({"seed": 2, "range": range(2)})
    ResultStore(tmp_path).claim({"seed": 2}, name="other.json")  # another record is another claim
