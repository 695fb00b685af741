"""Stable-Baselines3's ``VecEnv`` over eddy's native vector environment.

SB3 takes Gymnasium environments one at a time (``DummyVecEnv``, ``SubprocVecEnv``) but not a
Gymnasium ``VectorEnv``; :class:`MarineNavSB3VecEnv` gives SB3 the native
:class:`eddy.MarineNavVectorEnv` (all sub-environments stepped in one call, the GIL released)
with SB3's conventions: ``reset()`` returns the observations only and uses the seeds of
``seed()`` once; ``step`` resets an ended sub-environment in the same step and puts the last
observation of its episode in ``infos[i]["terminal_observation"]``, with
``infos[i]["TimeLimit.truncated"]`` (truncated and not terminated) and ``infos[i]["episode"]``
(``r`` return, ``l`` length, as SB3's ``Monitor`` writes it, so that SB3 logs ``ep_rew_mean``);
``infos[i]["outcome"]`` is eddy's outcome. Rewards are float32, as in ``DummyVecEnv``.

With generated worlds (the default) it gives, step for step and bit for bit, what
``DummyVecEnv([lambda: eddy.MarineNavEnv(**kwargs)] * n)`` gives for the same seeds
(``tests/test_sb3.py``); with a scenario list, sub-environment ``i`` takes scenarios
``i, i + n, ...`` (as :class:`eddy.MarineNavVectorEnv` does).

>>> from stable_baselines3 import DQN
>>> venv = MarineNavSB3VecEnv(8, seed=0)
>>> model = DQN("MlpPolicy", venv, seed=0).learn(10_000)

Requires ``stable-baselines3`` (not a dependency of ``eddy``: import this module only where
it is installed).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from . import MarineNavVectorEnv

__all__ = ["MarineNavSB3VecEnv"]


class MarineNavSB3VecEnv(VecEnv):
    """``num_envs`` eddy worlds as one SB3 ``VecEnv``; keyword arguments as
    :class:`eddy.MarineNavEnv` (not ``render_mode``)."""

    def __init__(self, num_envs: int, **kwargs: Any):
        self.venv = MarineNavVectorEnv(num_envs, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        self.render_mode = None
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._actions: np.ndarray | None = None
        self._t0 = time.time()

    # --- SB3's VecEnv interface -------------------------------------------------------
    def reset(self):
        seeds = list(self._seeds)
        seed = None if all(s is None for s in seeds) else seeds
        options = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.venv.reset(seed=seed, options=options)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs).astype(np.int64)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rewards, terminated, truncated, infos = self.venv.step(self._actions)
        self._actions = None
        dones = terminated | truncated
        out: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in range(self.num_envs):
            info = out[i]
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if dones[i]:
                info["terminal_observation"] = infos["final_obs"][i]
                info["outcome"] = infos["outcome"][i]
                info["episode"] = {
                    "r": float(infos["episode_return"][i]),
                    "l": int(infos["episode_steps"][i]),
                    "t": round(time.time() - self._t0, 6),
                }
        return obs, rewards.astype(np.float32), dones, out

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the native vector environment, once per sub-environment asked
        (``render_mode`` is None: no sub-environment renders)."""
        value = None if attr_name == "render_mode" else getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"set_attr({attr_name!r}): the sub-environments are native and have no Python attributes; "
            "make a new MarineNavSB3VecEnv with other arguments"
        )

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        raise AttributeError(
            f"env_method({method_name!r}): the sub-environments are native; use MarineNavSB3VecEnv.venv "
            "(an eddy.MarineNavVectorEnv) instead"
        )

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]

