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
    "robot": (
        "robot.npz",
        "the robot's bare policy closest to the GNE expert on both success and goal: the average of the weights "
        "of six PPO continuations, beside the learned_v3 human with final approaches, of soup4, itself a soup "
        "of the cloned set network fine-tuned with PPO (results/rl/, 'Final approaches beside learned_v3')",
    ),
    "robot-safe": (
        "robot_safe.npz",
        "the robot's safest bare policy, which seldom reaches the goal: BC fine-tuned "
        "with PPO, the preset (results/rl/, bc_ppo_s0)",
    ),
    "robot-bc": ("robot_bc.npz", "the robot's cloned policy, bc_mixed (results/imitation/)"),
}
"""Name → (file in this package, what it is). ``"robot"`` is the bare network with the largest
``min(success / expert's, goal / expert's)`` on the held-out episodes (``results/rl/README.md``)."""


def load_pretrained(name: str = "robot", *, env_id: str = ENV_ID, backend: str = "numpy") -> Any:
    """The shipped policy ``name`` behind ``act(obs)`` (and ``act_batch``), without torch.

    Args:
        name: A key of :data:`PRETRAINED`.
        env_id: The env it will act in (checked against the policy's observation layout).
        backend: ``"numpy"`` (the export as it ships) or ``"c"``: compiled with gcc
            (:mod:`training.deploy.native`), about twice as fast for one observation.

    Raises:
        ValueError: an unknown name or backend.
        RuntimeError: ``"c"`` without gcc.
    """
    from training.deploy import load_controller

    if name not in PRETRAINED:
        raise ValueError(f"name must be one of {sorted(PRETRAINED)}, got {name!r}")
    if backend not in ("numpy", "c"):
        raise ValueError(f"backend must be 'numpy' or 'c', got {backend!r}")
    controller = load_controller(HERE / PRETRAINED[name][0], env_id=env_id)
    if backend == "c":
        from training.deploy.native import native_policy

        return native_policy(controller)
    return controller
