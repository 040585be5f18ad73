"""The C export of a set policy: the same actions as torch and the numpy export, standalone C, clear errors."""

from __future__ import annotations

import pickle
import shutil
import subprocess

import numpy as np
import pytest
import torch

from hrc_env.observation import N_FIXED, observation_size
from tests.training.test_set_policy import (
    META,
    RUNTIME_CONFIGS,
    observations,
    trained_like,
    with_absent_and_shuffled_slots,
)
from training.cli import main as hrc
from training.deploy import export
from training.deploy.native import CFLAGS, NativePolicy, c_source, export_c, native_policy
from training.deploy.numpy import numpy_policy
from training.deploy.numpy_set import NumpySetPolicy
from training.policy import PolicyConfig, make_policy, save_policy
from training.pretrained import HERE, PRETRAINED

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")


@pytest.mark.parametrize(
    "config", [*RUNTIME_CONFIGS, PolicyConfig(hidden=(40, 33, 64), encoder=(32, 12), activation="relu")]
)
@pytest.mark.parametrize("margin", [0.0, 0.1])
def test_act_and_act_batch_agree_with_torch_for_any_slot_count(config, margin, tmp_path):
    """Widths below, at and above the kernel's block of 32, every activation, K = 0, 3 (trained) and 5."""
    torch.manual_seed(4)
    policy = make_policy(observation_size(3), config, META, obstacle_margin=margin)
    policy.set_normalization(observations())
    native = native_policy(policy.eval(), cache_dir=str(tmp_path))
    for K in (0, 3, 5):
        obs = with_absent_and_shuffled_slots(observations(K, episodes=4), seed=K)
        expected = policy(torch.as_tensor(obs)).detach().numpy()
        batch = native.act_batch(obs)
        np.testing.assert_allclose(batch, expected, atol=2e-6)
        np.testing.assert_array_equal(np.array([native.act(o) for o in obs]), batch)  # one code path, bit for bit


def test_the_shipped_robot_policy_acts_as_its_numpy_export(tmp_path):
    deployed = numpy_policy_from_file()
    native = native_policy(deployed, cache_dir=str(tmp_path))
    obs = with_absent_and_shuffled_slots(observations(3, episodes=6))
    np.testing.assert_allclose(native.act_batch(obs), deployed.act_batch(obs), atol=2e-6)
    assert native.meta == deployed.meta and native.obs_dim == deployed.obs_dim


def numpy_policy_from_file():
    from training.deploy.numpy import load_numpy

    return load_numpy(HERE / PRETRAINED["robot"][0])


def test_presence_flags_other_than_0_and_1_weigh_the_pooling_as_torch_does(tmp_path):
    policy = trained_like(5)
    obs = observations(3)
    obs[::2, N_FIXED + 3] = 0.5
    obs[1::4, N_FIXED + 7] = 0.25
    expected = policy(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(native_policy(policy, cache_dir=str(tmp_path)).act_batch(obs), expected, atol=2e-6)


def test_bad_observations_are_refused_with_the_shape(tmp_path):
    native = native_policy(trained_like(), cache_dir=str(tmp_path))
    with pytest.raises(ValueError, match=r"16 \+ 4K.*\(27,\)"):
        native.act(np.zeros(27))
    with pytest.raises(ValueError, match=r"\(B, 16 \+ 4K"):
        native.act_batch(np.zeros(28))
    assert native.act_batch(np.zeros((0, 28))).shape == (0, 2)


def test_the_source_is_standalone_c99(tmp_path):
    policy = trained_like(2)
    path = export_c(policy, tmp_path / "policy.c")
    assert path.with_suffix(".h").read_text().count("int hrc_policy_act") == 2
    # the file needs only <math.h>: it compiles on its own with every warning an error
    for source in (path, export_c(make_policy(observation_size(3), PolicyConfig(hidden=(8,)), META), tmp_path / "m.c")):
        subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-c", str(source), "-o",
                        str(tmp_path / "policy.o")], check=True, capture_output=True)  # fmt: skip
    assert path.read_text() == c_source(numpy_policy(policy))  # deterministic: its hash names its build


@pytest.mark.parametrize("geometry", [False, True])
@pytest.mark.parametrize("margin", [0.0, 0.1])
@pytest.mark.parametrize("activation", ["tanh", "elu"])
def test_an_mlp_acts_as_torch_and_refuses_another_observation_size(geometry, margin, activation, tmp_path):
    """The folded MLP (normalisation and margin in its first layer), with and without the segment features."""
    torch.manual_seed(8)
    config = PolicyConfig(hidden=(40, 33), activation=activation, geometry=geometry)
    policy = make_policy(observation_size(3), config, META, obstacle_margin=margin)
    policy.set_normalization(observations())
    native = native_policy(policy.eval(), cache_dir=str(tmp_path))
    obs = with_absent_and_shuffled_slots(observations(3, episodes=4))
    expected = policy(torch.as_tensor(obs)).detach().numpy()
    batch = native.act_batch(obs)
    np.testing.assert_allclose(batch, expected, atol=2e-6)
    np.testing.assert_array_equal(np.array([native.act(o) for o in obs]), batch)
    with pytest.raises(ValueError, match=r"\(32,\)"):
        native.act(np.zeros(32))


def test_a_compiled_policy_pickles_and_export_writes_the_c_format(tmp_path):
    policy = trained_like(1)
    native = NativePolicy(numpy_policy(policy), cache_dir=str(tmp_path), flags=(*CFLAGS, "-DHRC_NO_CLONES"))
    copy = pickle.loads(pickle.dumps(native))
    assert isinstance(copy, NativePolicy) and (copy.cache_dir, copy.flags) == (native.cache_dir, native.flags)
    obs = observations(3)
    np.testing.assert_array_equal(copy.act_batch(obs), native.act_batch(obs))
    checkpoint = save_policy(policy, tmp_path / "policy.pt")
    written = export(checkpoint, tmp_path / "out", ("c",))
    assert written["c"].suffix == ".c" and written["c"].read_text() == c_source(numpy_policy(policy))


def test_hrc_export_formats_c_writes_the_controller_and_its_header(tmp_path, capsys):
    checkpoint = save_policy(trained_like(3), tmp_path / "ckpt" / "policy.pt")
    assert hrc(["export", str(checkpoint), str(tmp_path / "out"), "--formats", "c", "npz"]) == 0
    printed = capsys.readouterr().out
    assert "policy.c" in printed and (tmp_path / "out" / "policy.h").is_file()
    from training.deploy.numpy import load_numpy

    obs = observations(3)
    native = native_policy(tmp_path / "out" / "policy.npz", cache_dir=str(tmp_path))
    np.testing.assert_allclose(
        native.act_batch(obs), load_numpy(tmp_path / "out" / "policy.npz").act_batch(obs), atol=2e-6
    )
    assert native.source == (tmp_path / "out" / "policy.c").read_text()
    with pytest.raises(SystemExit) as exit_info:  # argparse names the allowed formats
        hrc(["export", str(checkpoint), str(tmp_path / "bad"), "--formats", "cpp"])
    assert exit_info.value.code == 2 and "'c'" in capsys.readouterr().err


def test_the_vector_clones_compute_the_same_bits_as_the_baseline_build(tmp_path):
    """The kernels are cloned for AVX-512 and AVX2 and picked at load time; none reassociates a sum or fuses a
    multiply-add, so every clone this machine can run gives the baseline x86-64 build's actions bit for bit."""
    deployed = numpy_policy(trained_like(6))
    obs = with_absent_and_shuffled_slots(observations(3, episodes=6))
    baseline = NativePolicy(deployed, cache_dir=str(tmp_path), flags=(*CFLAGS, "-DHRC_NO_CLONES"))
    expected = baseline.act_batch(obs)
    for targets in (None, '"avx2","default"'):  # the default set (the best clone here), then AVX2 at most
        flags = CFLAGS if targets is None else (*CFLAGS, f"-DHRC_CLONE_TARGETS={targets}")
        np.testing.assert_array_equal(NativePolicy(deployed, cache_dir=str(tmp_path), flags=flags).act_batch(obs),
                                      expected)  # fmt: skip


def test_layers_that_do_not_chain_or_are_not_finite_are_refused():
    """The generated C indexes by the layer sizes: a mismatch must fail at generation, not read past an array."""
    deployed = numpy_policy(trained_like(7))
    head = list(deployed.head)
    w, b = head[1]
    head[1] = (w[:, : w.shape[1] // 2], b)
    broken = NumpySetPolicy.__new__(NumpySetPolicy)
    broken.__dict__.update(deployed.__dict__, head=head)
    with pytest.raises(ValueError, match="head layer 1 takes"):
        c_source(broken)
    encoder = [(np.where(np.arange(w.size).reshape(w.shape) == 0, np.inf, w), b) for w, b in deployed.encoder]
    broken.__dict__.update(deployed.__dict__, encoder=encoder)
    with pytest.raises(ValueError, match="encoder layer 0: weights must be finite"):
        c_source(broken)


def test_hrc_export_folds_an_obstacle_margin_into_the_exports(tmp_path, capsys):
    from training.deploy import load_controller

    checkpoint = save_policy(trained_like(3), tmp_path / "ckpt" / "policy.pt")
    assert hrc(["export", str(checkpoint), str(tmp_path / "out"), "--formats", "npz", "--obstacle-margin", "0.03"]) == 0
    exported = load_controller(tmp_path / "out" / "policy.npz")
    assert exported.meta["obstacle_margin"] == pytest.approx(0.03)
    obs = observations(3)
    wider = load_controller(checkpoint, obstacle_margin=0.03)
    np.testing.assert_allclose(exported.act_batch(obs), wider.act_batch(obs), atol=2e-6)
    assert not np.allclose(exported.act_batch(obs), load_controller(checkpoint).act_batch(obs), atol=1e-4)
    assert hrc(["export", str(checkpoint), str(tmp_path / "bad"), "--obstacle-margin", "2"]) != 0
    assert "obstacle_margin" in capsys.readouterr().err
