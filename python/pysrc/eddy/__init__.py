"""eddy for Python: the authors' marine navigation world as a Gymnasium environment, their
multi-vessel world as a PettingZoo parallel environment (:class:`MultiVesselEnv`, with the
optional ``pettingzoo`` package), and eddy's planners (IQN, DQN, APF, Bug), all running
eddy's Rust code.

>>> import eddy
>>> env = eddy.MarineNavEnv(case="tc2", seed=15)       # the paper's Test Case 2 stream
>>> obs, info = env.reset(seed=0)
>>> planner = eddy.Planner("apf")
>>> obs, reward, terminated, truncated, info = env.step(planner.decide(obs).action)
"""

from __future__ import annotations

import copy
import json
import os
import sys
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._eddy import (
    MAX_EPISODE_STEPS,
    N_ACTIONS,
    N_OBS,
    N_OBS_MULTI,
    OUTCOMES,
    EnvCore,
    PlannerCore,
    VecEnvCore,
    import_weights,
)

__all__ = [
    "MarineNavEnv",
    "MarineNavVectorEnv",
    "Planner",
    "Decision",
    "import_weights",
    "N_OBS",
    "N_OBS_MULTI",
    "N_ACTIONS",
    "MAX_EPISODE_STEPS",
    "OUTCOMES",
]
# Also eddy.MultiVesselEnv (eddy.multi), imported on first use: it needs PettingZoo (pip
# install eddy[pettingzoo]), which `import eddy` and `from eddy import *` do not.



def __getattr__(name: str):
    # MultiVesselEnv needs PettingZoo, an optional dependency: imported when first asked for.
    if name == "MultiVesselEnv":
        from .multi import MultiVesselEnv

        return MultiVesselEnv
    raise AttributeError(f"module 'eddy' has no attribute {name!r}")


def _obs_space(bounds, dtype) -> spaces.Box:
    """The observation Box from the native core's bounds (the largest |value| of each
    component over every episode the environment can run: ``EnvCore.obs_bounds``,
    ``MultiEnvCore.obs_bounds``), rounded outwards to ``dtype``."""
    dtype = np.dtype(dtype)
    high = np.asarray(bounds, dtype=np.float64)
    high_t = high.astype(dtype)
    high_t = np.where(high_t.astype(np.float64) < high, np.nextafter(high_t, dtype.type(np.inf)), high_t)
    return spaces.Box(-high_t, high_t, shape=high.shape, dtype=dtype)


def _make_time_limit() -> int | None:
    """The ``max_episode_steps`` that ``gym.make`` was given, when ``gym.make`` is what is making
    this environment (None otherwise, or when it was given none). ``gym.make`` keeps that value
    for its TimeLimit wrapper and never passes it to the environment, and a spec's
    ``additional_wrappers`` (the other way to reach it) would forbid ``gym.make_vec``'s
    ``vector_entry_point``; so the environment reads it from ``make``'s frame. Pinned by
    ``tests/test_research.py::test_the_registered_limit_and_a_users_k``: if a Gymnasium
    release changes ``make``, the env's limit stays its own 1000 and that test fails."""
    code = gym.envs.registration.make.__code__
    frame = sys._getframe(1)
    while frame is not None:
        if frame.f_code is code:
            k = frame.f_locals.get("max_episode_steps")
            return k if isinstance(k, int) and k > 0 else None
        frame = frame.f_back
    return None


def _clock(curriculum: Any) -> str:
    """``curriculum=`` as the native clock: True is "instance", False is "fixed"."""
    if curriculum is True:
        return "instance"
    if curriculum is False:
        return "fixed"
    if curriculum in ("instance", "shared", "fixed"):
        return curriculum
    raise ValueError(f"curriculum must be True, False, 'instance', 'shared' or 'fixed', got {curriculum!r}")


def _world_seed(rng: np.random.Generator) -> int:
    """The world's 64-bit stream seed, drawn from the environment's ``np_random``."""
    return int(rng.integers(0, 2**63, dtype=np.int64))


def _core_kwargs(
    mode: str,
    N: int | None,
    boundary: bool | None,
    max_episode_steps: int,
    case: str | None,
    stream: str,
    seed: int,
    episodes: int | None,
    scenarios: Any,
    curriculum: Any,
    total_steps: int,
    num_cores: int | None,
    num_obstacles: int | None,
    dtype: Any,
) -> dict[str, Any]:
    path = text = None
    if scenarios is not None:
        if isinstance(scenarios, (str, os.PathLike)):
            path = os.fspath(scenarios)
        elif isinstance(scenarios, dict):
            text = json.dumps(scenarios)
        elif isinstance(scenarios, (list, tuple)):
            text = json.dumps({"scenarios": list(scenarios)})
        else:
            raise TypeError("scenarios= takes a file path, one episode_data() dict, or a list of them")
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 (the board's view) or float64, got {dtype}")
    return dict(
        mode=mode,
        n_substeps=None if N is None else int(N),
        boundary=boundary,
        max_steps=int(max_episode_steps),
        case=case,
        stream=stream,
        seed=int(seed),
        episodes=episodes,
        scenarios_path=path,
        scenarios_json=text,
        curriculum=_clock(curriculum),
        total_steps=int(total_steps),
        num_cores=num_cores,
        num_obstacles=num_obstacles,
        f64_obs=dtype == np.float64,
    )


def _check_action(action: Any, who: str = "") -> int:
    """``action`` as an int in 0..8, else a TypeError or ValueError (``who``: whose action,
    a prefix of the message)."""
    if isinstance(action, (bool, np.bool_)):
        raise TypeError(f"{who}an action is an integer in 0..8, got {action!r}")
    if isinstance(action, np.ndarray):
        if action.shape not in ((), (1,)) or not np.issubdtype(action.dtype, np.integer):
            raise TypeError(
                f"{who}an action is an integer in 0..8, got an array of shape {action.shape}, {action.dtype}"
            )
        action = action.reshape(()).item()
    if not isinstance(action, (int, np.integer)):
        raise TypeError(f"{who}an action is an integer in 0..8, got {type(action).__name__} {action!r}")
    action = int(action)
    if not 0 <= action < N_ACTIONS:
        raise ValueError(f"{who}action {action} is not one of 0..8 (index = a_index * 3 + w_index)")
    return action


class MarineNavEnv(gym.Env):
    """The authors' marine navigation world (eddy-sim's `World`), Gymnasium style.

    Observation: Box(26) float32 (the board's view; ``dtype=np.float64`` for the world's own
    values): velocity and goal in the robot frame, then the 11 sonar points ((0, 0): no echo).
    Actions: Discrete(9), index = a_index * 3 + w_index (a in -0.4, 0, 0.4; w in -pi/6, 0, pi/6).
    Reward: -1 + progress to the goal, -50 on collision, +100 at the goal. ``terminated`` on
    goal, collision or out of bounds; ``truncated`` after ``max_episode_steps`` (1000) actions.
    ``info["outcome"]``: None while running, else "goal", "collision", "out_of_bounds" or
    "timeout"; ``info["state"]``: the authors' info string.

    Scenarios: generated (the default: the training setting, N = 10, no boundary, counts and
    start-goal distance by the curriculum stage at ``total_steps`` plus a clock: ``curriculum``
    is ``"instance"`` (or True, the default: the actions this environment has taken),
    ``"shared"`` (in a vector environment, the actions of all its sub-environments together;
    here the same as "instance") or ``"fixed"`` (or False: the stage of ``total_steps``, so
    that ``reset(seed=s)`` gives the same world at any time; same seed, same stage, same
    world); ``num_cores`` / ``num_obstacles`` override the counts); or the paper's test cases (``case="tc1"|"tc2"``, ``stream="paper"``
    (the default), ``"fresh"`` or ``"eddy"``, ``seed`` the stream's seed (15: the paper's),
    ``episodes`` how many); or ``scenarios=`` (a scenario file, one ``episode_data()`` dict or a
    list of them). Lists are taken in order; ``reset(options={"index": i})`` picks one.
    ``N`` (sub-steps per action) and ``boundary`` override every scenario's; ``mode`` is
    "compat" (the authors' semantics) or "strict".

    Seeding: ``reset(seed=s)`` seeds ``np_random``, from which the world's stream seed is drawn
    (and a list starts again at its first scenario); later resets without a seed take the next
    episode of that stream.

    Episode length: ``max_episode_steps`` (1000 at most, the world's own limit; registered as
    the spec's ``max_episode_steps``), or the K of ``gym.make("eddy/MarineNav-v0",
    max_episode_steps=K)``, which becomes this limit (the episode then ends ``truncated`` with
    outcome "timeout" at K, where Gymnasium's TimeLimit does too).

    Observation space: the real bounds of every component (``core.obs_bounds()``: velocity by
    the vessel's top speed plus every core's edge speed, the goal by the start distance plus
    the farthest the vessel can travel, the sonar by its range).

    Copies: ``pickle``, ``copy.deepcopy`` and ``copy.copy`` give an independent environment
    with the full state (world, episode, counters, curriculum clock, ``np_random``): restored
    mid-episode, it continues bit for bit. (``copy.copy`` copies too: sharing the native world
    between two environments is never wanted.)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        *,
        mode: str = "compat",
        N: int | None = None,
        boundary: bool | None = None,
        max_episode_steps: int = MAX_EPISODE_STEPS,
        case: str | None = None,
        stream: str = "paper",
        seed: int = 15,
        episodes: int | None = None,
        scenarios: Any = None,
        curriculum: bool = True,
        total_steps: int = 0,
        num_cores: int | None = None,
        num_obstacles: int | None = None,
        dtype: Any = np.float32,
        render_mode: str | None = None,
        render_label: str = "agent",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        # The spec of an environment made directly (gym.make replaces it with its own): the
        # registered id with these arguments, so that tools that remake it (the env checker's
        # render test) make the same environment.
        given = dict(
            mode=mode, N=N, boundary=boundary, max_episode_steps=max_episode_steps, case=case, stream=stream,
            seed=seed, episodes=episodes, scenarios=scenarios, curriculum=curriculum, total_steps=total_steps,
            num_cores=num_cores, num_obstacles=num_obstacles, dtype=dtype, render_label=render_label,
        )
        self.spec = gym.envs.registration.EnvSpec(
            id="eddy/MarineNav-v0", entry_point="eddy:MarineNavEnv", kwargs=given, max_episode_steps=None,
            order_enforce=False, disable_env_checker=True,
        )
        kwargs = _core_kwargs(
            mode, N, boundary, max_episode_steps, case, stream, seed, episodes, scenarios,
            curriculum, total_steps, num_cores, num_obstacles, dtype,
        )
        self._core = EnvCore(**kwargs, record=render_mode is not None)
        self._dtype = np.dtype(dtype)
        self.render_mode = render_mode
        self.render_label = render_label
        self.observation_space = _obs_space(self._core.obs_bounds(), self._dtype)
        self.action_space = spaces.Discrete(N_ACTIONS)
        self._seeded = False
        k = _make_time_limit()
        if k is not None:
            self.set_max_episode_steps(k)

    def __copy__(self):
        return copy.deepcopy(self)

    def _info(self, outcome: str | None) -> dict[str, Any]:
        core = self._core
        return {
            "outcome": outcome,
            "state": core.info_state,
            "steps": core.steps,
            "episode_return": core.episode_return,
            "energy": core.energy,
            "scenario_index": core.scenario_index,
        }

    def set_max_episode_steps(self, k: int) -> None:
        """The episode's action limit (1..1000); the observation space follows (the goal's
        bound depends on the episode's length)."""
        k = int(k)
        if not 1 <= k <= MAX_EPISODE_STEPS:
            raise ValueError(
                f"max_episode_steps={k}: the world's own limit is {MAX_EPISODE_STEPS} actions; give 1..{MAX_EPISODE_STEPS}"
            )
        self._core.max_steps = k
        self.observation_space = _obs_space(self._core.obs_bounds(), self._dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self._core.seed(_world_seed(self.np_random))
            self._seeded = True
        index = None
        if options:
            unknown = set(options) - {"index"}
            if unknown:
                raise ValueError(f"unknown reset options {sorted(unknown)}; the one option is 'index'")
            index = options.get("index")
            if index is not None:
                index = int(index)
                if index < 0:
                    raise ValueError(f"options['index'] must be >= 0, got {index}")
        obs = self._core.reset(index)
        return obs, self._info(None)

    def step(self, action):
        obs, reward, terminated, truncated, outcome = self._core.step(_check_action(action))
        return obs, float(reward), terminated, truncated, self._info(outcome)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode='rgb_array' draws no trajectory")
        return self._core.render(self.render_label)

    @property
    def core(self) -> EnvCore:
        """The native environment (vessel state, trajectory, counters)."""
        return self._core


class MarineNavVectorEnv(VectorEnv):
    """``num_envs`` worlds stepped in one native call with the GIL released.

    Takes the keyword arguments of :class:`MarineNavEnv` (not ``render_mode``) and
    ``autoreset_mode`` (Gymnasium's ``AutoresetMode``; default next-step). Sub-environment
    ``i`` behaves as a ``MarineNavEnv`` reset with seed ``seed + i``; with a scenario list it
    takes scenarios i, i + num_envs, ... ``curriculum="shared"`` makes the sub-environments
    share one curriculum clock (the actions of all of them together); the default
    ``"instance"`` keeps one per sub-environment. Pickles and deep-copies as
    :class:`MarineNavEnv` does. Also ``gym.make_vec("eddy/MarineNav-v0", num_envs=N,
    vectorization_mode="vector_entry_point")``. ``infos`` holds ``outcome`` (strings) with its mask
    ``_outcome``, and ``episode_steps``, ``episode_return``, ``episode_energy`` of the episodes
    a step ended; in same-step mode also ``final_obs`` (with ``_final_obs``).
    """

    def __init__(
        self,
        num_envs: int,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        dtype: Any = np.float32,
        **kwargs: Any,
    ):
        mode = autoreset_mode if isinstance(autoreset_mode, AutoresetMode) else AutoresetMode(autoreset_mode)
        self.metadata = {"autoreset_mode": mode}
        self.num_envs = int(num_envs)
        defaults = dict(
            mode="compat", N=None, boundary=None, max_episode_steps=MAX_EPISODE_STEPS, case=None, stream="paper",
            seed=15, episodes=None, scenarios=None, curriculum=True, total_steps=0, num_cores=None,
            num_obstacles=None,
        )
        unknown = set(kwargs) - set(defaults)
        if unknown:
            raise TypeError(f"unknown arguments {sorted(unknown)}")
        defaults.update(kwargs)
        core_kwargs = _core_kwargs(**defaults, dtype=dtype)
        self._core = VecEnvCore(self.num_envs, **core_kwargs, autoreset=mode.value)
        self.autoreset_mode = mode
        self.single_observation_space = _obs_space(self._core.obs_bounds(), dtype)
        self.single_action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"{len(seeds)} seeds for {self.num_envs} sub-environments")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        index = options.pop("index", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,) or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({self.num_envs},), not all False")
            mask = [bool(m) for m in mask]
        for i, s in enumerate(seeds):
            if mask is not None and not mask[i]:
                continue
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = gym.utils.seeding.np_random(s)
                self._core.seed(i, _world_seed(self._rngs[i]))
        obs = self._core.reset(mask, None if index is None else int(index))
        return obs, {}

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,) or not np.issubdtype(actions.dtype, np.integer):
            raise ValueError(f"actions must be {self.num_envs} integers in 0..8, got shape {actions.shape}, {actions.dtype}")
        obs, rewards, terminated, truncated, codes, finals, ended, = self._core.step(actions.astype(np.int64))
        infos: dict[str, Any] = {}
        done = codes >= 0
        if done.any():
            names = np.array([None] * self.num_envs, dtype=object)
            for i in np.flatnonzero(done):
                names[i] = OUTCOMES[codes[i]]
            infos["outcome"], infos["_outcome"] = names, done
            for k, key in enumerate(("episode_steps", "episode_return", "episode_energy")):
                infos[key], infos["_" + key] = ended[:, k].copy(), done.copy()
        if finals is not None and finals[1].any():
            infos["final_obs"], infos["_final_obs"] = finals
        return obs, rewards, terminated, truncated, infos

    @property
    def core(self) -> VecEnvCore:
        return self._core

    def __copy__(self):
        return copy.deepcopy(self)


class Decision(NamedTuple):
    """What a planner decided: the action, the 9 Q values (IQN, DQN), the risk level phi
    (IQN with CVaR; None for the other risk measures), the quantile values [32 taus, 9 actions] (IQN), and the fallback reason if the
    planner held its safe action."""

    action: int
    q: np.ndarray | None
    phi: float | None
    quantiles: np.ndarray | None
    fallback: str | None = None


class Planner:
    """A planner from an ``eddy-sim`` specification: ``apf``, ``ba``, ``dqn:WEIGHTS``,
    ``iqn:WEIGHTS[,phi=adaptive|VALUE][,taus=paper|grid|random:SEED][,quant]``, where
    ``risk=MEASURE:ETA`` or ``risk=MEASURE:NEAR..FAR[@RANGE]`` (cvar, wang, cpw, pow: see
    ``eddy-sim eval --help``) may replace ``phi=``. WEIGHTS is a
    ``.eddy`` file or one of the authors' JSON state dicts (``*.json``). ``episode`` selects
    the random-tau stream (``taus=random:SEED``) as ``eddy-sim eval`` does for its episode
    ``episode``; :meth:`reset` moves to another.

    Any thread may use a planner (one call at a time; :meth:`decide_batch` releases the GIL).
    ``pickle`` / ``copy`` carry the weights themselves (not the file's path), the risk setting
    and the random fractions' position: the copy decides as the original would."""

    def __init__(self, spec: str, episode: int = 0):
        self._core = PlannerCore(spec, episode)

    @property
    def spec(self) -> str:
        return self._core.spec

    def reset(self, episode: int = 0) -> None:
        self._core.reset(episode)

    def decide(self, obs) -> Decision:
        array = np.asarray(obs, dtype=np.float64)
        if array.shape != (N_OBS,):
            raise ValueError(f"an observation has shape ({N_OBS},), got {array.shape}")
        return Decision(*self._core.decide(np.ascontiguousarray(array)))

    def decide_batch(self, obs):
        """Decisions on observations ``[n, 26]`` in order (as ``decide`` one after the other),
        with the GIL released: (actions ``[n]`` int64, Q values ``[n, 9]`` float32 (zeros for
        planners without), phi ``[n]`` float32 (NaN where none))."""
        array = np.ascontiguousarray(np.asarray(obs, dtype=np.float64))
        if array.ndim != 2 or array.shape[1] != N_OBS:
            raise ValueError(f"observations have shape (n, {N_OBS}), got {array.shape}")
        return self._core.decide_batch(array)

    def __call__(self, obs) -> int:
        return self.decide(obs).action

    def taus(self):
        """The quantile fractions of the last IQN decision (None for other planners)."""
        return self._core.taus()

    def __copy__(self):
        return copy.deepcopy(self)

    def __repr__(self) -> str:
        return f"eddy.Planner({self.spec!r})"


gym.register(
    id="eddy/MarineNav-v0",
    entry_point="eddy:MarineNavEnv",
    vector_entry_point="eddy:MarineNavVectorEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)
