"""Content hashes: the envelope of stored results, one clear error per corrupted file, atomic writes."""

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from experts.experiment.integrity import (
    CorruptArtefactError,
    Digest,
    atomic_write,
    remove_stale_temporaries,
    seal,
    unseal,
)
from experts.experiment.runner import Job, ResultStore, run_jobs


def flip_middle_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def truncate(path, keep=0.5):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def test_seal_round_trip_and_tampering(tmp_path):
    payload = pickle.dumps({"x": np.arange(100)})
    sealed = seal(payload)
    assert unseal(tmp_path / "f", sealed) == payload
    damaged = bytearray(sealed)
    damaged[len(damaged) // 2] ^= 0x01  # one bit
    with pytest.raises(CorruptArtefactError, match=r"f: content hash mismatch"):
        unseal(tmp_path / "f", bytes(damaged))
    with pytest.raises(CorruptArtefactError, match="hash mismatch"):
        unseal(tmp_path / "f", sealed[:-10])
    with pytest.raises(CorruptArtefactError, match="not a readable sealed file"):
        unseal(tmp_path / "f", payload)


def test_digest_parts_cannot_shift():
    assert Digest().blob("a", b"bc").hexdigest() != Digest().blob("ab", b"c").hexdigest()
    x = np.arange(6, dtype=np.float32)
    assert Digest().array("w", x).hexdigest() != Digest().array("w", x.reshape(2, 3)).hexdigest()
    assert Digest().array("w", x).hexdigest() != Digest().array("w", x.astype(np.float64)).hexdigest()
    assert Digest().json("m", {"a": 1, "b": 2}).hexdigest() == Digest().json("m", {"b": 2, "a": 1}).hexdigest()


@pytest.mark.parametrize("damage", [flip_middle_byte, truncate, lambda p: p.write_bytes(b"\x80\x05junk")])
def test_a_corrupted_stored_result_is_one_error_naming_the_file(tmp_path, damage):
    store = ResultStore(tmp_path)
    store.save("run001", {"trajectory": np.linspace(0.0, 1.0, 1000)})
    damage(store.path("run001"))
    with pytest.raises(CorruptArtefactError, match=r"run001\.pkl: .*delete it to recompute the job") as caught:
        store.load("run001")
    assert caught.value.path == str(store.path("run001"))
    assert isinstance(caught.value, ValueError)


def test_a_valid_store_loads_and_legacy_plain_pickles_still_load(tmp_path):
    store = ResultStore(tmp_path)
    store.save("new", [1.5, 2.5])
    assert store.load("new") == [1.5, 2.5]
    assert store.path("new").read_bytes().startswith(b"hrc-sealed-v1 sha256=")
    store.path("old").write_bytes(pickle.dumps({"seed": 3}))
    assert store.load("old") == {"seed": 3} and store.finished() == ["new", "old"]


def test_run_jobs_reports_a_corrupted_result_instead_of_using_it(tmp_path):
    store = ResultStore(tmp_path)
    jobs = [Job(f"j{i}", {"x": i}) for i in range(3)]
    run_jobs(dict, jobs, store, backend="serial", progress=False)
    flip_middle_byte(store.path("j1"))
    with pytest.raises(CorruptArtefactError, match=r"j1\.pkl"):
        run_jobs(dict, jobs, store, backend="serial", progress=False)


def test_the_error_survives_pickling_from_a_worker():
    error = pickle.loads(pickle.dumps(CorruptArtefactError("/a/policy.ts", "content hash mismatch")))
    assert isinstance(error, CorruptArtefactError) and str(error) == "/a/policy.ts: content hash mismatch"
    assert error.path == "/a/policy.ts"


def test_atomic_write_leaves_no_temporary_and_stale_ones_are_removed(tmp_path):
    atomic_write(tmp_path / "a.bin", b"123")
    assert [p.name for p in tmp_path.iterdir()] == ["a.bin"]
    code = "import os; print(os.getpid())"
    dead = int(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
    stale, live = tmp_path / f".b.pkl.tmp{dead}", tmp_path / f".c.pkl.tmp{os.getpid()}"
    stale.write_bytes(b"half")
    live.write_bytes(b"being written")
    assert remove_stale_temporaries(tmp_path) == [stale]
    assert not stale.exists() and live.exists()
    ResultStore(tmp_path)  # a store cleans its folder when opened
    assert live.exists()
