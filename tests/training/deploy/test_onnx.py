"""ONNX export (parity with the eager model, geometry and margin folded in, metadata checks) and ``hrc export``."""

import numpy as np
import pytest
import torch

from training.cli import main as hrc
from training.deploy import export, load_controller
from training.deploy.onnx import export_onnx, load_onnx
from training.policy import save_policy

from .test_numpy import make_policy

pytest.importorskip("onnxruntime", reason="the [onnx] extra (installed with [test]) is missing")


def observations(n: int, seed: int) -> np.ndarray:
    obs = np.random.default_rng(seed).normal(3.0, 4.0, size=(n, 28)).astype(np.float32)
    obs[:, [16, 20, 24]] = np.array([1.0, 1.0, 0.0])  # 0/1 presence flags, as the env emits: the margin matters
    return obs


@pytest.mark.parametrize("geometry", [False, True])
def test_onnx_export_matches_the_eager_model(tmp_path, geometry):
    policy = make_policy("silu", margin=0.05, geometry=geometry)
    obs = observations(64, 4)
    with torch.no_grad():
        eager = policy(torch.from_numpy(obs)).numpy()
    deployed = load_onnx(export_onnx(policy, tmp_path / "policy.onnx"))
    np.testing.assert_allclose(deployed.act_batch(obs), eager, atol=1e-5)  # any batch size (dynamic axis)
    np.testing.assert_allclose(deployed.act_batch(obs[:1]), eager[:1], atol=1e-5)
    single = np.stack([deployed.act(o) for o in obs[:8]])
    np.testing.assert_allclose(single, eager[:8], atol=1e-5)
    assert single.dtype == np.float64 and bool((np.linalg.norm(single, axis=1) < 1.0).all())
    assert deployed.meta["train_seeds"] == [[0, 10]] and deployed.meta["obstacle_margin"] == 0.05


def test_onnx_export_checks_env_observation_size_and_foreign_files(tmp_path):
    policy = make_policy("tanh")
    policy.meta["env_id"] = "hrc_env/OtherTask-v0"
    with pytest.raises(ValueError, match="OtherTask-v0"):
        load_onnx(export_onnx(policy, tmp_path / "v1.onnx"))
    good = export_onnx(make_policy("tanh"), tmp_path / "v0.onnx")
    with pytest.raises(ValueError, match="24"):
        load_onnx(good, obs_dim=24)
    with pytest.raises(ValueError, match=r"shape \(28,\)"):
        load_onnx(good).act(np.zeros(24))
    with pytest.raises(ValueError, match="28"):
        load_onnx(good).act_batch(np.zeros((3, 24)))
    with pytest.raises(FileNotFoundError, match="no ONNX file"):
        load_onnx(tmp_path / "none.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match=r"junk\.onnx: not a readable ONNX policy export"):
        load_onnx(junk)


def test_hrc_export_writes_every_format_and_they_agree(tmp_path, capsys):
    checkpoint = save_policy(make_policy("tanh", margin=0.02), tmp_path / "ckpt" / "policy.pt")
    assert hrc(["export", str(checkpoint), str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    obs = observations(1, 5)[0]
    reference = load_controller(checkpoint).act(obs)
    for name in ("policy.onnx", "policy.ts", "policy.npz"):
        assert name in printed
        np.testing.assert_allclose(load_controller(tmp_path / "out" / name).act(obs), reference, atol=1e-5)
    with pytest.raises(ValueError, match="built in"):
        load_controller(tmp_path / "out" / "policy.onnx", obstacle_margin=0.1)
    with pytest.raises(ValueError, match="formats must be"):
        export(checkpoint, tmp_path / "none", ())
