"""The shipped policies, one line away: ``training.load_pretrained("robot")``.

The files live inside the package (``training/pretrained/*.npz``, the torch-free numpy export with its content
hash), so an installed library has them without the repository's ``results/``. Each name maps to the best
shipped policy for its role; :data:`PRETRAINED` says which network it is and where its evaluation is.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hrc_env.registration import ENV_ID

HERE = Path(__file__).resolve().parent

PRETRAINED: dict[str, tuple[str, str]] = {
    "robot": ("robot.npz", "the robot's bare policy: BC of the GNE expert fine-tuned with PPO (results/rl/)"),
    "robot-bc": ("robot_bc.npz", "the robot's cloned policy, bc_mixed (results/imitation/)"),
}
"""Name → (file in this package, what it is)."""


def load_pretrained(name: str = "robot", *, env_id: str = ENV_ID) -> Any:
    """The shipped policy ``name`` behind ``act(obs)`` (and ``act_batch``), without torch.

    Args:
        name: A key of :data:`PRETRAINED`.
        env_id: The env it will act in (checked against the policy's observation layout).

    Raises:
        ValueError: an unknown name.
    """
    from training.deploy import load_controller

    if name not in PRETRAINED:
        raise ValueError(f"name must be one of {sorted(PRETRAINED)}, got {name!r}")
    return load_controller(HERE / PRETRAINED[name][0], env_id=env_id)
