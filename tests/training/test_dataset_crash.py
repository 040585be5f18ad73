"""Crash safety of ``hrc dataset``: a run killed in any phase leaves nothing that blocks a rerun, and the rerun
gives exactly the episodes of an uninterrupted run.

The runs to kill are subprocesses that pause at a known point (a patched function touches a marker file and
sleeps): after computing, before storing, the second shard; or after writing half the episodes into Minari's
HDF5 file. The test waits for the marker and sends SIGKILL, so the kill always lands in the phase it names.
"""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import minari
import numpy as np
import pytest

from training.dataset import datasets_root, generate, is_dataset

from .conftest import TINY_CONFIG

ROOT = str(Path(__file__).resolve().parents[2])
TIMING = ("solver_time", "act_time")
"""Wall-clock infos: equal only between runs that share the stored shards."""

SCRIPT = """
import sys, time
from pathlib import Path
sys.path.insert(0, {root!r})
import training.dataset as dataset
from tests.training.conftest import TINY_CONFIG


def pause():
    Path({marker!r}).touch()
    time.sleep(600)


if {phase!r} == "shards":
    compute = dataset.generate_shard

    def second_shard_pauses(distribution, seeds):
        result = compute(distribution, seeds)
        if seeds.start > 0:  # computed, not yet stored
            pause()
        return result

    dataset.generate_shard = second_shard_pauses
else:
    from minari.dataset._storages import hdf5_storage

    write = hdf5_storage.HDF5Storage.update_episodes

    def half_then_pause(self, episodes):
        episodes = list(episodes)
        write(self, episodes[: len(episodes) // 2])
        pause()

    hdf5_storage.HDF5Storage.update_episodes = half_then_pause
dataset.generate(TINY_CONFIG, {work!r}, backend="serial", progress=False, root={minari!r})
"""


def kill_when_paused(phase: str, work: Path, minari_root: Path, marker: Path) -> None:
    code = SCRIPT.format(root=ROOT, marker=str(marker), phase=phase, work=str(work), minari=str(minari_root))
    proc = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=ROOT))
    deadline = time.monotonic() + 120  # a guard against a hang, not a measurement
    try:
        while not marker.exists():
            assert proc.poll() is None, f"the run ended (status {proc.returncode}) before pausing in the {phase}"
            assert time.monotonic() < deadline, f"the run never paused in the {phase}"
            time.sleep(0.02)
    finally:
        proc.kill()
        proc.wait()


def read(minari_root: Path, dataset_id: str = TINY_CONFIG.dataset_id) -> tuple[list, list]:
    with datasets_root(minari_root):
        dataset = minari.load_dataset(dataset_id)
        return list(dataset.storage.get_episode_metadata(dataset.episode_indices)), list(dataset.iterate_episodes())


def assert_same_episodes(a: tuple[list, list], b: tuple[list, list], *, timing: bool) -> None:
    (meta_a, episodes_a), (meta_b, episodes_b) = a, b
    assert [m["seed"] for m in meta_a] == [m["seed"] for m in meta_b] == list(TINY_CONFIG.seeds)
    np.testing.assert_equal([m["options"] for m in meta_a], [m["options"] for m in meta_b])
    for x, y in zip(episodes_a, episodes_b, strict=True):
        for field in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(x, field), getattr(y, field), err_msg=field)
        assert sorted(x.infos) == sorted(y.infos)
        for key in x.infos:
            if timing or key not in TIMING:
                np.testing.assert_array_equal(x.infos[key], y.infos[key], err_msg=key)


def tiny_dataset_episodes(tiny_dataset):
    return read(Path(tiny_dataset[1]["path"]).parents[2])


def final_dir(minari_root: Path) -> Path:
    return minari_root / TINY_CONFIG.dataset_id


def directories(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_dir())


def test_a_run_killed_during_the_shards_resumes_to_the_clean_data(tiny_dataset, tmp_path):
    work, root = tmp_path / "work", tmp_path / "root"
    kill_when_paused("shards", work, root, tmp_path / "paused")
    assert sorted(p.name for p in (work / "shards").glob("*.pkl")) == ["shard000000.pkl"]  # the second was lost
    assert not final_dir(root).exists()
    report = generate(TINY_CONFIG, work, backend="serial", progress=False, root=root)
    assert report["episodes"] == 6 and report["steps"] == tiny_dataset[1]["steps"]
    assert_same_episodes(read(root), tiny_dataset_episodes(tiny_dataset), timing=False)


def test_a_run_killed_during_assembly_leaves_no_dataset_and_the_rerun_completes(tiny_dataset, tiny_work_dir, tmp_path):
    work, root = tmp_path / "work", tmp_path / "root"
    shutil.copytree(tiny_work_dir, work)  # every shard done: the run goes straight to assembling
    kill_when_paused("assembly", work, root, tmp_path / "paused")
    assert not final_dir(root).exists()
    (staging,) = final_dir(root).parent.glob(".tiny-v0.tmp-*")  # the half-written dataset, out of the way
    assert (staging / TINY_CONFIG.dataset_id / "data" / "main_data.hdf5").is_file()
    generate(TINY_CONFIG, work, backend="serial", progress=False, root=root)  # no --force needed
    assert not staging.exists() and directories(final_dir(root).parent) == ["tiny-v0"]
    assert_same_episodes(read(root), tiny_dataset_episodes(tiny_dataset), timing=True)


@pytest.mark.parametrize("leftover", ["empty directory", "no episodes recorded", "a file"])
def test_a_broken_dataset_directory_never_blocks_a_rerun(tiny_dataset, tiny_work_dir, tmp_path, leftover):
    work, root = tmp_path / "work", tmp_path / "root"
    shutil.copytree(tiny_work_dir, work)
    final = final_dir(root)
    final.parent.mkdir(parents=True)
    if leftover == "a file":
        final.write_text("junk")
    else:
        (final / "data").mkdir(parents=True)
        if leftover == "no episodes recorded":  # what a writer killed inside Minari leaves
            metadata = {"dataset_id": TINY_CONFIG.dataset_id, "total_episodes": 0}
            (final / "data" / "metadata.json").write_text(json.dumps(metadata))
    assert not is_dataset(final, TINY_CONFIG.dataset_id)
    generate(TINY_CONFIG, work, backend="serial", progress=False, root=root)
    assert is_dataset(final, TINY_CONFIG.dataset_id)
    assert_same_episodes(read(root), tiny_dataset_episodes(tiny_dataset), timing=True)


def test_force_replaces_a_complete_dataset_and_a_live_staging_directory_is_left_alone(
    tiny_dataset, tiny_work_dir, tmp_path
):
    work, root = tmp_path / "work", tmp_path / "root"
    shutil.copytree(tiny_work_dir, work)
    generate(TINY_CONFIG, work, backend="serial", progress=False, root=root)
    with pytest.raises(FileExistsError, match="exists"):
        generate(TINY_CONFIG, work, backend="serial", progress=False, root=root)
    live = final_dir(root).parent / f".tiny-v0.tmp-{os.getpid()}-other"  # another run of this process, in progress
    live.mkdir()
    before = (final_dir(root) / "data" / "main_data.hdf5").stat().st_ino
    generate(TINY_CONFIG, work, backend="serial", progress=False, root=root, force=True)
    assert (final_dir(root) / "data" / "main_data.hdf5").stat().st_ino != before  # written anew
    assert directories(final_dir(root).parent) == [live.name, "tiny-v0"]
    assert_same_episodes(read(root), tiny_dataset_episodes(tiny_dataset), timing=True)


def test_a_corrupted_shard_is_one_line_of_hrc_dataset_naming_it(tiny_dataset, tiny_work_dir, tmp_path, capsys):
    from tests.experts.experiment.test_integrity import flip_middle_byte
    from training.cli import main

    work = tmp_path / "work"
    shutil.copytree(tiny_work_dir, work)
    shard = work / "shards" / "shard000001.pkl"
    flip_middle_byte(shard)
    argv = ["dataset", "--dataset-id", TINY_CONFIG.dataset_id, "--episodes", "6", "--episodes-per-shard", "3",
            "--obstacles", "0", "1", "--max-steps", "12", "--work-dir", str(work), "--root", str(tmp_path / "root"),
            "--backend", "serial"]  # fmt: skip
    assert main(argv) == 2
    message = f"{shard}: content hash mismatch (the file is corrupted or was modified); delete it to recompute the job"
    assert capsys.readouterr().err.splitlines()[-1] == f"hrc dataset: error: {message}"  # after the progress bar
    assert not final_dir(tmp_path / "root").exists()
    shard.unlink()  # as the message says: the rerun recomputes that shard and gives the clean data
    assert main(argv) == 0
    assert_same_episodes(read(tmp_path / "root"), tiny_dataset_episodes(tiny_dataset), timing=False)
