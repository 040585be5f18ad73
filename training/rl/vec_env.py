"""Stable-Baselines3 ``VecEnv`` adapters for Gymnasium vector envs and the batched two-agent env.

SB3 and Gymnasium 1.x differ in three ways that the adapters bridge:

* Autoreset. SB3 wants the first observation of the new episode on the step an episode ends, with the last
  one in ``infos[i]["terminal_observation"]``. Under Gymnasium's ``SAME_STEP`` mode that is what the env
  returns (``final_obs`` becomes ``terminal_observation``, ``final_info`` the step's info); under
  ``NEXT_STEP`` the adapter resets the ended sub-environments at once with Gymnasium's partial reset
  (``reset(options={"reset_mask": done})``), so none of their steps is lost or repeated.
* Infos. SB3 wants one dict per sub-environment; Gymnasium batches them (``{key: array, "_key": mask}``):
  :func:`unbatch_infos` splits them, keeping nested dicts such as ``metrics``. ``TimeLimit.truncated`` is
  added as SB3's ``DummyVecEnv`` does.
* Seeding. ``VecEnv.seed(s)`` (what ``PPO(seed=s)`` calls) takes effect at the next ``reset``, which seeds the
  vector env with ``s`` (so sub-env i is the single env seeded ``s + i`` where the env guarantees it).

Parameter sharing between the two agents goes through :class:`SharedPolicyVecEnv` on the batched two-agent
env rather than SuperSuit (``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``). Checked with SuperSuit
3.11.0 on ``payload_carry_v1.parallel_env``, its known problems all hold: the conversion refuses the agents'
observation spaces (same shape, different bounds) unless wrapped in ``pad_observations_v0``; on the step an
episode ends by a drop, the merged infos report ``dropped = False`` (the reset's infos overwrite the final
step's flags); and ``PPO(seed=0)`` fails (``ConcatVecEnv`` has no ``seed``). The batched env has none of them,
needs no extra dependency, and steps all sub-environments as arrays instead of one Python env each.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn


def unbatch_infos(infos: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """Gymnasium's batched infos as one dict per sub-environment (only the entries its ``_key`` masks hold)."""
    out: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get("_" + key, np.ones(num_envs, dtype=bool))
        if isinstance(value, dict):
            rows = unbatch_infos(value, num_envs)
            for i in np.flatnonzero(mask):
                out[i][key] = rows[i]
            continue
        items = value.tolist() if isinstance(value, np.ndarray) and value.dtype != object else list(value)
        for i in np.flatnonzero(mask):
            out[i][key] = items[i]
    return out


def _autoreset_mode(venv: Any) -> AutoresetMode:
    mode = getattr(venv, "metadata", {}).get("autoreset_mode", AutoresetMode.NEXT_STEP)
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(f"venv autoreset_mode must be NEXT_STEP or SAME_STEP, got {mode!r}")
    return mode


class _BatchedVecEnv(VecEnv):
    """What both adapters share: seeding, attribute access and SB3's autoreset bookkeeping."""

    venv: Any
    mode: AutoresetMode

    def reset(self) -> VecEnvObs:
        """Reset every sub-environment (with the seed of :meth:`seed` if one was set)."""
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, infos = self._reset(seed=seed)
        self.reset_infos = unbatch_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def _finish(
        self, obs: np.ndarray, rewards: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, info: dict
    ) -> VecEnvStepReturn:
        """SB3's step return from one batched step (after the agents are stacked, if they are)."""
        done = terminated | truncated
        if self.mode is AutoresetMode.SAME_STEP:
            infos = unbatch_infos(info, self.num_envs)
            if done.any():
                finals = unbatch_infos(info["final_info"], self.num_envs)
                for i in np.flatnonzero(done):
                    self.reset_infos[i] = infos[i]
                    infos[i] = {**finals[i], "terminal_observation": info["final_obs"][i]}
        else:
            infos = unbatch_infos(info, self.num_envs)
            if done.any():
                for i in np.flatnonzero(done):
                    infos[i]["terminal_observation"] = obs[i].copy()
                obs, reset_info = self._reset(options={"reset_mask": self._venv_mask(done)})
                resets = unbatch_infos(reset_info, self.num_envs)
                for i in np.flatnonzero(done):
                    self.reset_infos[i] = resets[i]
        for item, cut in zip(infos, (truncated & ~terminated).tolist(), strict=True):
            item["TimeLimit.truncated"] = cut
        return obs, rewards.astype(np.float32), done, infos

    def _venv_mask(self, done: np.ndarray) -> np.ndarray:
        return done

    def _reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        raise NotImplementedError

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute, once per requested sub-environment."""
        return [getattr(self.venv, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the vector env (shared by every sub-environment)."""
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any) -> list:
        """Call a method of the vector env once and report its result for each requested sub-environment."""
        result = getattr(self.venv, method_name)(*method_args, **kwargs)
        return [result] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Sub-environments of a native vector env are never wrapped."""
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """The vector envs do not render."""
        return [None] * self.num_envs


class SB3VecEnv(_BatchedVecEnv):
    """Any Gymnasium vector env (``NEXT_STEP`` or ``SAME_STEP``) as an SB3 ``VecEnv``.

    Args:
        venv: A ``gymnasium.vector.VectorEnv``, e.g. ``gym.make_vec("hrc_env/PayloadCarry-v1", num_envs=B,
            vectorization_mode="vector_entry_point")``; a ``NEXT_STEP`` env must support ``reset_mask``.
    """

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        self.venv, self.mode = venv, _autoreset_mode(venv)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    def _reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        return self.venv.reset(seed=seed, options=options)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions of the next :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step the vector env and convert its autoreset and infos to SB3's."""
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        return self._finish(obs, rewards, terminated, truncated, info)


class SharedPolicyVecEnv(_BatchedVecEnv):
    """The batched two-agent env as ``2·B`` SB3 sub-environments: one policy, shared by both agents.

    Rows ``0..B−1`` are the humans, ``B..2B−1`` the robots of the same sub-environments. The observation space
    is the union of the agents' boxes (same shape, bounds differ); with ``agent_indicator`` a one-hot of the
    agent (human, robot) is appended, since an observation does not say whose it is.

    Args:
        venv: A :class:`~hrc_env.envs.vector_parallel.PayloadCarryVectorParallelEnv`.
        agent_indicator: Append the agent's one-hot to each observation.
    """

    def __init__(self, venv: Any, agent_indicator: bool = True) -> None:
        self.venv, self.mode = venv, _autoreset_mode(venv)
        self.agents = list(venv.possible_agents)
        self.batch = venv.num_envs
        boxes = [venv.single_observation_space(agent) for agent in self.agents]
        low, high = np.minimum.reduce([b.low for b in boxes]), np.maximum.reduce([b.high for b in boxes])
        self.indicator = np.repeat(np.eye(len(self.agents), dtype=np.float32), self.batch, axis=0)
        if agent_indicator:
            low, high = np.r_[low, np.zeros(len(self.agents))], np.r_[high, np.ones(len(self.agents))]
        else:
            self.indicator = self.indicator[:, :0]
        space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        super().__init__(len(self.agents) * self.batch, space, venv.single_action_space(self.agents[0]))
        self._actions: np.ndarray | None = None

    def _stack(self, per_agent: dict[str, Any]) -> Any:
        values = [per_agent[agent] for agent in self.agents]
        if isinstance(values[0], dict):
            return _stack_infos(values)
        return np.concatenate(values)

    def _observations(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([self._stack(obs), self.indicator], axis=1)

    def _venv_mask(self, done: np.ndarray) -> np.ndarray:
        return done[: self.batch] | done[self.batch :]

    def _reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        obs, infos = self.venv.reset(seed=seed, options=options)
        return self._observations(obs), self._stack(infos)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the stacked ``(2B, 2)`` actions of the next :meth:`step_wait`."""
        self._actions = np.asarray(actions).reshape(len(self.agents), self.batch, -1)

    def step_wait(self) -> VecEnvStepReturn:
        """Step both agents of every sub-environment and convert to SB3's stacked form."""
        assert self._actions is not None
        out = self.venv.step({agent: self._actions[i] for i, agent in enumerate(self.agents)})
        obs, rewards, terminated, truncated, info = (self._stack(part) for part in out)
        if "final_obs" in info:  # the stacked object rows lack the indicator
            done = info["_final_obs"]
            info["final_obs"] = np.array(
                [np.r_[row, self.indicator[i]] if done[i] else None for i, row in enumerate(info["final_obs"])],
                dtype=object,
            )
        return self._finish(np.concatenate([obs, self.indicator], axis=1), rewards, terminated, truncated, info)


def _stack_infos(infos: list[dict[str, Any]]) -> dict[str, Any]:
    """Concatenate the batched infos of the agents along the batch (keys present for one agent only: masked)."""
    keys = {key for info in infos for key in info}
    out: dict[str, Any] = {}
    for key in keys:
        parts = [info.get(key) for info in infos]
        if any(isinstance(p, dict) for p in parts):
            out[key] = _stack_infos([p if isinstance(p, dict) else {} for p in parts])
            continue
        length = next(len(p) for p in parts if p is not None)
        template = next(p for p in parts if p is not None)
        filled = [p if p is not None else np.zeros(length, dtype=template.dtype) for p in parts]
        out[key] = np.concatenate(filled)
    return out
