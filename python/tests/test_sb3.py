"""Stable-Baselines3 on eddy (issue 29): the VecEnv adapter against SB3's own DummyVecEnv over
the single environment, SB3's checkers and wrappers on it, and SB3's DQN trained through it.

SB3's own VecEnv tests (``tests/test_vec_envs.py`` of its source) build their VecEnvs from
functions that make Gymnasium environments, which a native vector environment does not take;
what they check (terminal observations, TimeLimit.truncated, seeding, determinism) is checked
here by running SB3's reference implementation, ``DummyVecEnv``, beside the adapter."""

import os
import pickle

import numpy as np
import pytest

if os.environ.get("EDDY_SKIP_SB3") == "1":
    pytest.skip("EDDY_SKIP_SB3=1: the Stable-Baselines3 tests are not run", allow_module_level=True)

from stable_baselines3 import DQN  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor, VecNormalize  # noqa: E402

import eddy  # noqa: E402
from eddy.sb3 import MarineNavSB3VecEnv  # noqa: E402


def dummy(n, **kwargs):
    return DummyVecEnv([lambda: eddy.MarineNavEnv(**kwargs) for _ in range(n)])


def run(venv, actions):
    out = []
    for a in actions:
        obs, rewards, dones, infos = venv.step(a)
        out.append((obs.tobytes(), rewards.tobytes(), dones.tobytes()))
        for i, info in enumerate(infos):
            if dones[i]:
                out.append((i, info["terminal_observation"].tobytes(), info["TimeLimit.truncated"]))
    return out


@pytest.mark.parametrize("kwargs", [dict(), dict(max_episode_steps=25, N=5, mode="strict")])
def test_the_adapter_steps_as_sb3s_dummy_vec_env(kwargs):
    n = 4
    ours, theirs = MarineNavSB3VecEnv(n, **kwargs), dummy(n, **kwargs)
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    assert ours.seed(21) == theirs.seed(21)
    assert ours.reset().tobytes() == theirs.reset().tobytes()
    actions = np.random.default_rng(0).integers(0, 9, size=(400, n))
    a, b = run(ours, actions), run(theirs, actions)
    assert a == b
    assert sum(1 for x in a if len(x) == 3 and isinstance(x[0], int)) > 0, "some episodes ended"
    # seeds are used once: the next reset without seed() continues each stream
    assert ours.reset().tobytes() == theirs.reset().tobytes()


def test_episode_infos_and_outcomes():
    venv = MarineNavSB3VecEnv(2, max_episode_steps=10)
    venv.seed(0)
    venv.reset()
    for _ in range(10):
        _, _, dones, infos = venv.step(np.array([4, 4]))
    assert dones.all()
    for info in infos:
        assert info["episode"]["l"] == 10 and info["TimeLimit.truncated"] and info["outcome"] == "timeout"
    with pytest.raises(AttributeError, match="native"):
        venv.env_method("reset")
    assert venv.get_attr("render_mode") == [None, None] and venv.env_is_wrapped(object) == [False, False]


def test_sb3_checks_and_wrappers_take_it():
    check_env(eddy.MarineNavEnv(), warn=True)
    venv = VecNormalize(VecMonitor(VecCheckNan(MarineNavSB3VecEnv(3), raise_exception=True)))
    venv.seed(1)
    venv.reset()
    for a in np.random.default_rng(1).integers(0, 9, size=(200, 3)):
        venv.step(a)


def test_sb3_dqn_trains_through_the_adapter(tmp_path):
    venv = MarineNavSB3VecEnv(4, seed=0)
    model = DQN("MlpPolicy", venv, learning_starts=500, train_freq=4, buffer_size=5000, seed=0, verbose=0)
    model.learn(total_timesteps=4000)
    assert model.num_timesteps >= 4000 and model._n_updates > 0
    path = tmp_path / "dqn.zip"
    model.save(path)
    again = DQN.load(path, env=venv)
    obs = venv.reset()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], again.predict(obs, deterministic=True)[0])
    # the adapter pickles with its native state (SB3's SubprocVecEnv and save_replay_buffer pickle)
    twin = pickle.loads(pickle.dumps(venv))
    acts = np.random.default_rng(3).integers(0, 9, size=(30, 4))
    assert run(twin, acts) == run(venv, acts)
