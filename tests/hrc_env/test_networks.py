"""The numpy MLP of the learned models: actions in the unit disc, a round trip, and corrupted files refused."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hrc_env.networks import check_layers, load_mlp, mlp_actions, network_actions, save_mlp, segment_features
from hrc_env.observation import N_FIXED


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
    assert header["geometry"] == 0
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


def test_the_geometry_features_of_a_payload_and_a_disc():
    obs = np.zeros((1, 28))
    obs[0, 4:6] = [3.0, 0.0]  # the partner 3 m ahead along x: the payload is the segment [0, 3] × {0}
    obs[0, N_FIXED : N_FIXED + 4] = [1.0, 2.0, 0.5, 1.0]  # a disc of radius 0.5, 2 m off the segment's x = 1
    obs[0, N_FIXED + 4 : N_FIXED + 8] = [9.0, 9.0, 1.0, 0.0]  # an absent slot
    features = segment_features(obs, 3)[0]  # (clearance, t) per slot, then the unit vectors
    np.testing.assert_allclose(features[[0, 3]], [1.5, 1.0 / 3.0], atol=1e-6)
    np.testing.assert_allclose(features[6:8], [0.0, 1.0], atol=1e-6)
    assert np.all(features[[1, 4, 8, 9]] == 0.0)  # the absent slot contributes nothing


def test_a_network_with_geometry_appends_it_to_the_observation(tmp_path):
    net = layers(sizes=(28 + 12, 16, 2))
    path = save_mlp(tmp_path / "geo.npz", net, "tanh", geometry=3)
    loaded, activation, header = load_mlp(path)
    assert header["obs_dim"] == 28 and header["geometry"] == 3
    x = np.random.default_rng(2).normal(0, 2, (7, 28)).astype(np.float32)
    expected = mlp_actions(net, "tanh", np.concatenate([x, segment_features(x, 3)], axis=1).astype(np.float32))
    np.testing.assert_allclose(network_actions(loaded, activation, 3, x), expected, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="geometry: 2 slots need an observation of 24 entries"):
        save_mlp(tmp_path / "bad.npz", net, "tanh", geometry=2)
    with pytest.raises(ValueError, match="geometry must be an integer"):
        save_mlp(tmp_path / "bad.npz", layers(), "tanh", geometry=-1)
