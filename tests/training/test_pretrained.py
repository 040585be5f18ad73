"""The shipped policies load by name, act in both env versions, and need no torch."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from training import PRETRAINED, load_pretrained


@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_every_shipped_policy_loads_and_acts(name):
    policy = load_pretrained(name)
    action = policy.act(np.zeros(28, np.float32))
    assert action.shape == (2,) and np.hypot(*action) <= 1.0 + 1e-9
    v1 = load_pretrained(name, env_id="hrc_env/PayloadCarry-v1")
    assert v1.act_batch(np.zeros((3, 28), np.float32)).shape == (3, 2)


def test_an_unknown_name_is_refused():
    with pytest.raises(ValueError, match="name must be one of"):
        load_pretrained("humann")


def test_loading_a_shipped_policy_imports_no_torch():
    code = "import sys, training; training.load_pretrained('robot').act([0.0] * 28); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available")
@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_the_c_backend_acts_as_the_numpy_one(name):
    obs = np.zeros(28)
    obs[4], obs[13:17] = 1.0, (0.5, 0.2, 0.3, 1.0)  # the partner 1 m away, one obstacle near the payload
    fast = load_pretrained(name, backend="c")
    np.testing.assert_allclose(fast.act(obs), load_pretrained(name).act(obs), atol=2e-6)
    with pytest.raises(ValueError, match="backend must be"):
        load_pretrained("robot", backend="cuda")
