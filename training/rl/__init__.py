"""Reinforcement-learning plumbing: the v1 environments as Stable-Baselines3 ``VecEnv`` s.

:class:`~training.rl.vec_env.SB3VecEnv` adapts any Gymnasium vector env (the native
``hrc_env/PayloadCarry-v1`` vector env in particular) to SB3; :class:`~training.rl.vec_env.SharedPolicyVecEnv`
stacks both agents of the batched two-agent env for one policy with shared parameters.
"""

from training.rl.vec_env import SB3VecEnv, SharedPolicyVecEnv, unbatch_infos

__all__ = ["SB3VecEnv", "SharedPolicyVecEnv", "unbatch_infos"]
