"""The authors' multi-vessel world (Lin, Huang, Chen, Englot, ICRA 2024: ``MarineNavEnv2``,
eddy-sim's ``multi`` world) as a PettingZoo ``ParallelEnv``: :class:`MultiVesselEnv`.

>>> import eddy
>>> env = eddy.MultiVesselEnv(vessels=3)                 # the authors' 3/4/4 schedule, 40 m
>>> obs, infos = env.reset(seed=0)
>>> while env.agents:
...     obs, rewards, terminations, truncations, infos = env.step(
...         {agent: env.action_space(agent).sample() for agent in env.agents})
"""

from __future__ import annotations

import copy
import json
import os
import warnings
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from . import _check_action, _obs_space, _world_seed
from ._eddy import MULTI_MAX_STEPS, N_ACTIONS, N_OBS_MULTI, MultiEnvCore

__all__ = ["MultiVesselEnv"]


def _scenarios_json(scenarios: Any) -> str:
    """``scenarios=`` (one scenario or entry dict, a list of them, or a whole file's dict) as
    the text of a scenario file (``{"scenarios": [entry, ...]}``, the layout of
    ``eval_scenarios_multi.json``)."""

    def entry(item: Any) -> dict:
        if not isinstance(item, dict):
            raise TypeError(f"a scenario is a dict, got {type(item).__name__}")
        if "scenario" in item:
            return item  # an entry: {"scenario": episode_data, "initial_velocity": ...}
        if "env" in item and "robots" in item:
            return {"scenario": item}  # the authors' episode_data() alone
        raise ValueError("a scenario is an episode_data() dict (env, robots) or an entry with 'scenario'")

    if isinstance(scenarios, dict) and "scenarios" in scenarios:
        return json.dumps(scenarios)
    items = scenarios if isinstance(scenarios, (list, tuple)) else [scenarios]
    return json.dumps({"scenarios": [entry(item) for item in items]})


class MultiVesselEnv(ParallelEnv):
    """The authors' multi-vessel world (eddy-sim's ``multi::MultiWorld``, compat mode by
    default), PettingZoo's parallel API: every vessel still in the episode acts at once.

    Agents: ``"vessel_0"`` .. ``"vessel_{N-1}"`` (``possible_agents``: N the most vessels an
    episode of this environment can have); ``agents`` are the vessels still in the episode.
    Observation: Box(39) float32 (``dtype=np.float64`` for the world's own values), robot
    frame, raw units: goal (2), velocity over ground (2), the 5 nearest obstacles (x, y, r),
    the 5 nearest other vessels (x, y, vx, vy), zero padded. Actions: Discrete(9), index =
    a_index * 3 + w_index. Reward per vessel: -1 + progress to its goal, -50 on a collision
    (obstacle or vessel), +100 at the goal.

    A vessel is ``terminated`` by a collision or its goal (or, strict with ``boundary=True``,
    by leaving the map); then, as the authors' loops do, it is deactivated: it leaves
    ``agents``, stops moving and is no longer seen by the others. Every vessel still in the
    episode is ``truncated`` at ``max_cycles`` steps (default 1001, the authors' training
    limit, where their env marks every vessel "too long episode"; 361 is their evaluation's).
    The episode ends when ``agents`` is empty. ``infos[agent]``: ``outcome`` (None while
    running, else "goal", "collision", "out_of_bounds" or "timeout"), ``state`` (the authors'
    info string), ``episode_return``; at reset also ``scenario_index``.

    Scenarios: generated (the default) with ``vessels`` cooperative vessels, ``cores`` vortex
    cores and ``obstacles`` obstacles (default ``vessels + 1`` each: ``vessels`` 3 to 7 are
    the authors' five evaluation schedules), starts and goals at least ``min_start_goal_dis``
    apart (40 m), by the authors' generator (their numpy stream), one stream per episode as
    the trainer draws them (``eddy_sim::multi::generate_multi_episode``); a generation that
    runs out of tries places fewer vessels (then fewer agents). Or ``scenarios=``: a scenario
    file in the layout of ``eval_scenarios_multi.json`` (``{"scenarios": [{"scenario":
    episode_data, "initial_velocity": ...}, ...]}``), such a dict, one entry or
    ``episode_data()`` dict, or a list of them; ``episodes`` keeps the first ones; lists are
    taken in order, ``reset(options={"index": i})`` picks one.

    Seeding: ``reset(seed=s)`` seeds the environment's ``np_random``, from which the world's
    stream seed is drawn (a list starts again at its first scenario); later resets without a
    seed take the next episode of that stream: same seed, same bits. Nothing else draws.

    Copies: ``pickle``, ``cloudpickle``, ``copy.deepcopy`` and ``copy.copy`` give an
    independent environment with the full state (the running episode is saved as its scenario
    and actions and replayed): restored mid-episode, it continues bit for bit.
    """

    metadata = {"name": "eddy_multi_vessel_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        *,
        vessels: int = 3,
        cores: int | None = None,
        obstacles: int | None = None,
        min_start_goal_dis: float = 40.0,
        scenarios: Any = None,
        episodes: int | None = None,
        mode: str = "compat",
        boundary: bool = False,
        max_cycles: int = MULTI_MAX_STEPS,
        dtype: Any = np.float32,
        render_mode: str | None = None,
    ):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no render modes), got {render_mode!r}")
        dtype = np.dtype(dtype)
        if dtype not in (np.float32, np.float64):
            raise ValueError(f"dtype must be float32 (the networks' view) or float64, got {dtype}")
        path = text = None
        if scenarios is not None:
            if isinstance(scenarios, (str, os.PathLike)):
                path = os.fspath(scenarios)
            else:
                text = _scenarios_json(scenarios)
        for name, value in (("vessels", vessels), ("cores", cores), ("obstacles", obstacles)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0):
                raise ValueError(f"{name} must be a whole number >= 0, got {value!r}")
        vessels = int(vessels)
        self._core = MultiEnvCore(
            vessels=vessels,
            cores=vessels + 1 if cores is None else int(cores),
            obstacles=vessels + 1 if obstacles is None else int(obstacles),
            min_start_goal_dis=float(min_start_goal_dis),
            scenarios_path=path,
            scenarios_json=text,
            episodes=None if episodes is None else int(episodes),
            mode=mode,
            boundary=bool(boundary),
            max_steps=int(max_cycles),
            f64_obs=dtype == np.float64,
        )
        self.render_mode = None
        self._dtype = dtype
        self.possible_agents = [f"vessel_{i}" for i in range(self._core.max_vessels)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        # One space object per agent, bounded for the longest episode (any max_cycles).
        high = _obs_space(self._core.obs_bounds(), dtype)
        self.observation_spaces = {a: copy.deepcopy(high) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        self.agents: list[str] = []
        self._np_random: np.random.Generator | None = None

    @property
    def max_cycles(self) -> int:
        """The episode's step limit (1..1001): every vessel still in it is truncated there."""
        return self._core.max_steps

    @max_cycles.setter
    def max_cycles(self, k: int) -> None:
        self._core.max_steps = int(k)

    @property
    def np_random(self) -> np.random.Generator:
        """The generator the world's stream seeds are drawn from (seeded by ``reset(seed=)``)."""
        if self._np_random is None:
            self._np_random, _ = seeding.np_random()
        return self._np_random

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
            self._core.seed(_world_seed(self._np_random))
        index = None
        if options:
            unknown = sorted(set(options) - {"index"}, key=str)
            if unknown:
                warnings.warn(f"MultiVesselEnv.reset ignores the options {unknown}; the one option is 'index'")
            index = options.get("index")
            if index is not None:
                index = int(index)
                if index < 0:
                    raise ValueError(f"options['index'] must be >= 0, got {index}")
        first = self._core.reset(index)
        self.agents = self.possible_agents[: len(first)]
        where = self._core.scenario_index
        obs = dict(zip(self.agents, first))
        infos = {a: {"outcome": None, "state": "normal", "episode_return": 0.0, "scenario_index": where}
                 for a in self.agents}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not isinstance(actions, dict):
            raise TypeError(f"actions is a dict {{agent: action}}, got {type(actions).__name__}")
        live = set(self.agents)
        for agent in actions:
            if agent not in live:
                if agent in self._index:
                    raise ValueError(f"{agent} is not in the episode (it has ended, or the episode has fewer "
                                     f"vessels): it takes no action; agents are {self.agents}")
                raise ValueError(f"unknown agent {agent!r}: the agents are {self.possible_agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for {missing}: every agent in env.agents acts at each step")
        if not self.agents:
            raise RuntimeError("the episode has ended: call reset() first")
        n = self._core.num_vessels
        native = [None] * n
        for agent in self.agents:
            native[self._index[agent]] = _check_action(actions[agent], f"{agent}: ")
        obs_l, rew_l, term_l, trunc_l, outcome_l, state_l = self._core.step(native)
        returns = self._core.returns()
        obs, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            i = self._index[agent]
            obs[agent] = obs_l[i]
            rewards[agent] = rew_l[i]
            terminations[agent] = term_l[i]
            truncations[agent] = trunc_l[i]
            infos[agent] = {"outcome": outcome_l[i], "state": state_l[i], "episode_return": returns[i]}
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state, float64 ``[len(possible_agents), 7]``: each vessel's x, y,
        heading, speed, vx, vy (world frame) and whether it is still in the episode; zeros
        for vessels the episode does not have."""
        out = np.zeros((len(self.possible_agents), 7), dtype=np.float64)
        for i, (v, active) in enumerate(zip(self._core.vessels(), self._core.active())):
            out[i, :6] = v
            out[i, 6] = float(active)
        return out

    def render(self) -> None:
        warnings.warn("MultiVesselEnv has no render modes")
        return None

    def close(self) -> None:
        pass

    @property
    def core(self) -> MultiEnvCore:
        """The native environment (vessel states, returns, counters)."""
        return self._core

    def __copy__(self):
        return copy.deepcopy(self)
