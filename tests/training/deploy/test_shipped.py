"""The shipped policies (``results/imitation/{bc_mixed,bc_deep}``) act exactly as recorded, in every format.

``reference_actions.npz`` beside each policy holds 300 observations (closed-loop states of the gymnasium env,
scenarios 1–3, driven by ``bc_mixed`` with noise) and the actions each format's file gave on them, one ``act``
call per observation, recorded from the files before they carried content hashes. The files were then written
again from their ``.pt`` with the hashing writers; this test checks that the rewritten files still give those
actions, so the rewrite changed the files' metadata and nothing the policy does. The numpy and ONNX files give
them bit for bit on any x86-64 CPU. torch picks its float32 kernels by the CPU's instruction set, so on another
CPU than the recording one the ``.pt`` and ``.ts`` files differ from them by a few float32 ulps (up to 2.9e-7 seen
on an AMD EPYC of the first generation): they are compared to :data:`TORCH_ATOL`, far below what any change of a
weight moves. Single-observation calls keep the references independent of the thread count.
"""

from pathlib import Path

import numpy as np
import pytest

from training.deploy import load_controller

FOLDER = Path(__file__).resolve().parents[3] / "results" / "imitation"
FORMATS = ("pt", "ts", "npz", "onnx")
REFERENCE = "reference_actions.npz"
TORCH_ATOL = 1e-6
"""Tolerance of the torch formats' actions (in [-1, 1]): about 8 float32 ulps at 1."""


def observations(count: int = 300, seed: int = 0) -> np.ndarray:
    """States of the env driven by the shipped ``bc_mixed`` numpy policy plus uniform noise (scenarios 1–3)."""
    import gymnasium as gym

    from hrc_env import ENV_ID

    driver = load_controller(FOLDER / "bc_mixed" / "policy.npz")
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    episode = 0
    while len(out) < count:
        env = gym.make(ENV_ID, scenario=1 + episode % 3, human=("goal_seeking", "virtual_target")[episode % 2])
        obs, _ = env.reset(seed=seed + episode)
        for _ in range(50):
            out.append(obs)
            action = np.clip(driver.act(obs) + rng.uniform(-0.2, 0.2, size=2), -1.0, 1.0)
            obs, _, terminated, truncated, _ = env.step(action.astype(np.float32))
            if terminated or truncated or len(out) == count:
                break
        env.close()
        episode += 1
    return np.stack(out).astype(np.float32)


def actions(path: Path, obs: np.ndarray) -> np.ndarray:
    controller = load_controller(path)
    return np.stack([controller.act(o) for o in obs])


def record(name: str) -> Path:
    """Write ``reference_actions.npz`` of policy ``name`` from its current files (done once, before the rewrite)."""
    obs = observations()
    out = FOLDER / name / REFERENCE
    np.savez(out, obs=obs, **{f: actions(FOLDER / name / f"policy.{f}", obs) for f in FORMATS})
    return out


@pytest.mark.parametrize("name", ["bc_mixed", "bc_deep"])
@pytest.mark.parametrize("suffix", FORMATS)
def test_the_shipped_files_act_exactly_as_recorded(name, suffix):
    if suffix == "onnx":
        pytest.importorskip("onnxruntime", reason="the [onnx] extra (installed with [test]) is missing")
    with np.load(FOLDER / name / REFERENCE) as reference:
        obs, expected = reference["obs"], reference[suffix]
    assert obs.shape == (300, 28) and expected.shape == (300, 2)
    got = actions(FOLDER / name / f"policy.{suffix}", obs)
    if suffix in ("pt", "ts"):
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=TORCH_ATOL)
    else:
        np.testing.assert_array_equal(got, expected)


if __name__ == "__main__":
    for policy in ("bc_mixed", "bc_deep"):
        print(record(policy))
