"""Content hashes of checkpoints and exports: a damaged file is one error naming it, never another policy."""

import json
import zipfile

import numpy as np
import pytest
import torch

from experts.experiment.integrity import MISMATCH, CorruptArtefactError
from tests.experts.experiment.test_integrity import flip_middle_byte, truncate
from tests.training.deploy.test_numpy import make_policy
from training.cli import main as hrc
from training.deploy import load_controller
from training.deploy.numpy import export_numpy
from training.deploy.torchscript import export_torchscript
from training.policy import save_policy

SUFFIXES = ("pt", "ts", "npz", "onnx")
OBS = np.random.default_rng(0).normal(3.0, 4.0, size=(16, 28)).astype(np.float32)


def write(suffix, path):
    policy = make_policy("tanh", margin=0.02)
    if suffix == "onnx":
        pytest.importorskip("onnxruntime", reason="the [onnx] extra (installed with [test]) is missing")
        from training.deploy.onnx import export_onnx

        return export_onnx(policy, path)
    writer = {"pt": save_policy, "ts": export_torchscript, "npz": export_numpy}[suffix]
    return writer(policy, path)


@pytest.fixture(scope="module", params=SUFFIXES)
def artefact(request, tmp_path_factory):
    """One valid file per format, and the actions it gives on :data:`OBS`."""
    path = write(request.param, tmp_path_factory.mktemp(request.param) / f"policy.{request.param}")
    return path, path.read_bytes(), load_controller(path).act_batch(OBS)


def test_a_valid_file_loads_and_carries_its_hash(artefact):
    path, _, expected = artefact
    np.testing.assert_array_equal(load_controller(path).act_batch(OBS), expected)
    if path.suffix == ".pt":
        assert len(torch.load(path, weights_only=True)["sha256"]) == 64
    elif path.suffix == ".ts":
        with zipfile.ZipFile(path) as archive:
            (meta,) = [name for name in archive.namelist() if name.endswith("/extra/meta.json")]
            assert len(json.loads(archive.read(meta))["sha256"]) == 64
    elif path.suffix == ".npz":
        with np.load(path) as arrays:
            assert len(json.loads(str(arrays["header"]))["sha256"]) == 64
    else:
        import onnx

        props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
        assert len(json.loads(props["meta.json"])["sha256"]) == 64


def test_a_flipped_byte_in_the_middle_is_a_hash_mismatch_naming_the_file(artefact, tmp_path):
    path, data, _ = artefact
    damaged = tmp_path / path.name
    damaged.write_bytes(data)
    flip_middle_byte(damaged)
    with pytest.raises(CorruptArtefactError) as caught:
        load_controller(damaged)
    assert str(caught.value) == f"{damaged}: {MISMATCH}"


@pytest.mark.parametrize("keep", [0.0, 0.1, 0.5, 0.99])
def test_a_truncated_file_is_one_error_naming_the_file(artefact, tmp_path, keep):
    path, data, _ = artefact
    damaged = tmp_path / path.name
    damaged.write_bytes(data)
    truncate(damaged, keep)
    with pytest.raises(CorruptArtefactError, match=f"^{damaged}: ") as caught:
        load_controller(damaged)
    assert "\n" not in str(caught.value) and len(str(caught.value)) < 400


def test_any_flipped_byte_is_an_error_or_the_same_policy(artefact, tmp_path):
    """A flip anywhere (headers, padding, metadata, weights) raises, or leaves what the policy does unchanged."""
    path, data, expected = artefact
    damaged = tmp_path / path.name
    positions = np.linspace(0, len(data) - 1, 48).astype(int)
    raised = 0
    for position in positions:
        flipped = bytearray(data)
        flipped[position] ^= 0x01
        damaged.write_bytes(bytes(flipped))
        try:
            actions = load_controller(damaged).act_batch(OBS)
        except CorruptArtefactError as error:
            assert str(error).startswith(f"{damaged}: ")
            raised += 1
        else:
            np.testing.assert_array_equal(actions, expected, err_msg=f"byte {position} flipped")
    assert raised >= len(positions) // 2  # most bytes are content


def test_a_foreign_file_under_the_name_is_one_error(tmp_path):
    for suffix in SUFFIXES:
        if suffix == "onnx":
            pytest.importorskip("onnxruntime")
        junk = tmp_path / f"policy.{suffix}"
        junk.write_bytes(np.random.default_rng(1).bytes(3000))
        with pytest.raises(CorruptArtefactError, match=f"^{junk}: not a readable"):
            load_controller(junk)


def test_an_export_without_a_hash_is_refused_with_the_remedy(tmp_path):
    path = export_numpy(make_policy("tanh"), tmp_path / "old.npz")
    with np.load(path) as arrays:
        contents = {name: arrays[name] for name in arrays.files}
    header = json.loads(str(contents.pop("header")))
    header["format"] = "hrc-policy-npz-v1"
    del header["sha256"]
    np.savez(path, header=np.array(json.dumps(header)), **contents)
    with pytest.raises(CorruptArtefactError, match=r"old\.npz: no content hash .*hrc export POLICY\.pt OUT"):
        load_controller(path)


def test_a_checkpoint_of_the_format_before_hashes_still_loads(tmp_path):
    policy = make_policy("tanh")
    path = save_policy(policy, tmp_path / "v1.pt")
    payload = torch.load(path, weights_only=True)
    payload["format"] = "hrc-policy-v1"
    del payload["sha256"]
    torch.save(payload, path)
    with torch.no_grad():
        expected = policy(torch.from_numpy(OBS)).numpy()
    np.testing.assert_allclose(load_controller(path).act_batch(OBS), expected, atol=1e-5)


@pytest.mark.parametrize("command", ["export", "evaluate"])
def test_the_cli_reports_a_corrupted_checkpoint_in_one_line(tmp_path, capsys, command):
    checkpoint = save_policy(make_policy("tanh"), tmp_path / "policy.pt")
    flip_middle_byte(checkpoint)
    argv = {
        "export": ["export", str(checkpoint), str(tmp_path / "out")],
        "evaluate": ["evaluate", "--policy", f"p={checkpoint}", "--episodes", "1", "--out", str(tmp_path / "eval")],
    }[command]
    assert hrc(argv) == 2
    err = capsys.readouterr().err
    assert err == f"hrc {command}: error: {checkpoint}: {MISMATCH}\n"
    assert not (tmp_path / "out").exists()
