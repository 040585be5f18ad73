"""The numpy MLP of the learned models: actions in the unit disc, a round trip, and corrupted files refused."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hrc_env.networks import check_layers, load_mlp, mlp_actions, save_mlp


def layers(seed: int = 0, sizes: tuple[int, ...] = (28, 16, 8, 2)) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.normal(0, 1, (o, i)).astype(np.float32), rng.normal(0, 1, o).astype(np.float32))
            for i, o in itertools.pairwise(sizes)]  # fmt: skip


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu", "silu"])
def test_actions_are_in_the_unit_disc_and_match_a_plain_forward_pass(activation):
    net = layers()
    x = np.random.default_rng(1).normal(0, 3, (50, 28)).astype(np.float32)
    u = mlp_actions(net, activation, x.copy())
    assert u.shape == (50, 2) and np.all(np.hypot(u[:, 0], u[:, 1]) <= 1.0 + 1e-6)
    f = {"tanh": np.tanh, "relu": lambda h: np.maximum(h, 0), "elu": lambda h: np.where(h > 0, h, np.expm1(h)),
         "silu": lambda h: h / (1 + np.exp(-h))}[activation]  # fmt: skip
    h = x.astype(np.float64)
    for i, (w, b) in enumerate(net):
        h = h @ w.T.astype(np.float64) + b
        h = f(h) if i < len(net) - 1 else h
    r = np.linalg.norm(h, axis=1, keepdims=True)
    np.testing.assert_allclose(u, h * np.tanh(r) / r, rtol=1e-4, atol=1e-5)


def test_round_trip_and_the_header(tmp_path):
    path = save_mlp(tmp_path / "net.npz", layers(), "tanh", {"what": "test"})
    loaded, activation, header = load_mlp(path)
    assert activation == "tanh" and header["obs_dim"] == 28 and header["meta"] == {"what": "test"}
    for (w, b), (v, c) in zip(layers(), loaded, strict=True):
        np.testing.assert_array_equal(w, v)
        np.testing.assert_array_equal(b, c)


def test_a_corrupted_or_truncated_file_is_refused_by_name(tmp_path):
    path = save_mlp(tmp_path / "net.npz", layers(), "tanh")
    data = dict(np.load(path))
    data["W1"] = data["W1"].copy()
    data["W1"][0, 0] += 1.0  # a changed weight: the hash no longer matches
    np.savez(tmp_path / "changed.npz", **data)
    with pytest.raises(ValueError, match=r"changed.npz: content hash mismatch"):
        load_mlp(tmp_path / "changed.npz")
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match=r"cut.npz: not a readable"):
        load_mlp(tmp_path / "cut.npz")
    with pytest.raises(FileNotFoundError, match=r"missing\.npz"):
        load_mlp(tmp_path / "missing.npz")


def test_layer_shapes_must_chain_into_two_outputs():
    with pytest.raises(ValueError, match="layer 1"):
        check_layers([(np.zeros((4, 3)), np.zeros(4)), (np.zeros((2, 5)), np.zeros(2))], "tanh")
    with pytest.raises(ValueError, match="2 outputs"):
        check_layers([(np.zeros((3, 3)), np.zeros(3))], "tanh")
    with pytest.raises(ValueError, match="activation"):
        check_layers(layers(), "softmax")
