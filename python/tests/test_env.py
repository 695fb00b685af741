"""The Gymnasium environment: the checker, seeding, spaces, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import eddy
from conftest import reference


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"case": "tc2", "seed": 15}, {"case": "tc1", "stream": "fresh", "seed": 2026, "mode": "strict"},
     {"dtype": np.float64, "N": 5, "boundary": True}],
)
def test_check_env_passes(kwargs):
    check_env(eddy.MarineNavEnv(**kwargs), skip_render_check=True)


def test_check_env_through_make_with_render():
    env = gym.make("eddy/MarineNav-v0", case="tc2", render_mode="rgb_array")
    check_env(env.unwrapped)
    env.reset(seed=0)
    env.step(7)
    frame = env.render()
    assert frame.shape == (800, 900, 3) and frame.dtype == np.uint8


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, terminated, truncated, _ = env.step(a)
        out.append(obs)
        out.append(np.array([reward]))
        if terminated or truncated:
            obs, _ = env.reset()
            out.append(obs)
    return np.concatenate(out)


def test_same_seed_same_bits_and_other_seeds_differ():
    actions = np.random.default_rng(0).integers(0, 9, size=300)
    a = rollout(eddy.MarineNavEnv(dtype=np.float64), 123, actions)
    b = rollout(eddy.MarineNavEnv(dtype=np.float64), 123, actions)
    c = rollout(eddy.MarineNavEnv(dtype=np.float64), 124, actions)
    assert a.tobytes() == b.tobytes()
    assert a.shape != c.shape or a.tobytes() != c.tobytes()


def test_reset_without_seed_continues_the_stream():
    env = eddy.MarineNavEnv(dtype=np.float64)
    first, _ = env.reset(seed=7)
    second, _ = env.reset()
    assert first.tobytes() != second.tobytes()
    again, _ = env.reset(seed=7)
    assert again.tobytes() == first.tobytes()
    assert env.reset()[0].tobytes() == second.tobytes()


def test_scenario_lists_go_in_order_and_index_option():
    env = eddy.MarineNavEnv(case="tc2", seed=15, episodes=3, dtype=np.float64)
    seen = [env.reset(seed=0)[1]["scenario_index"], env.reset()[1]["scenario_index"], env.reset()[1]["scenario_index"]]
    assert seen == [0, 1, 2]
    assert env.reset()[1]["scenario_index"] == 0
    assert env.reset(options={"index": 2})[1]["scenario_index"] == 2
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"index": 3})


def test_truncation_at_the_action_limit():
    env = eddy.MarineNavEnv(max_episode_steps=5, case="tc1")
    env.reset(seed=0)
    for k in range(5):
        _, _, terminated, truncated, info = env.step(4)
        assert not terminated
    assert truncated and info["outcome"] == "timeout" and info["steps"] == 5
    with pytest.raises(RuntimeError, match="reset"):
        env.step(4)


def test_curriculum_follows_total_steps():
    # Stage 3 (8 cores, 10 obstacles, 40 m) from 2M total steps on.
    early = eddy.MarineNavEnv(total_steps=0, dtype=np.float64)
    late = eddy.MarineNavEnv(total_steps=2_000_000, dtype=np.float64)
    o1, _ = early.reset(seed=5)
    o2, _ = late.reset(seed=5)
    assert np.linalg.norm(o1[2:4]) > 30 and np.linalg.norm(o2[2:4]) > 40
    assert o1.tobytes() != o2.tobytes()


@pytest.mark.parametrize("bad", [9, -1, 2.5, "3", None, np.array([1, 2]), True])
def test_bad_actions_raise(bad):
    env = eddy.MarineNavEnv()
    env.reset(seed=0)
    with pytest.raises((ValueError, TypeError), match="action"):
        env.step(bad)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="case"):
        eddy.MarineNavEnv(case="tc3")
    with pytest.raises(ValueError, match="mode"):
        eddy.MarineNavEnv(mode="loose")
    with pytest.raises(ValueError, match="paper stream has 500"):
        eddy.MarineNavEnv(case="tc1", episodes=501)
    with pytest.raises(FileNotFoundError, match="no-such-file"):
        eddy.MarineNavEnv(scenarios="/no-such-file.json")
    with pytest.raises(ValueError):
        eddy.MarineNavEnv(N=0)


def test_scenario_file_matches_fresh_stream():
    """The public seed-2026 files are the fresh stream: both sources give the same worlds."""
    path = reference("paper_protocol/scenarios_tc2.json")
    a = eddy.MarineNavEnv(scenarios=path, dtype=np.float64)
    b = eddy.MarineNavEnv(case="tc2", stream="fresh", seed=2026, episodes=150, dtype=np.float64)
    for k in range(3):
        oa = a.reset(options={"index": k})[0]
        ob = b.reset(options={"index": k})[0]
        assert oa.tobytes() == ob.tobytes()
        for act in (7, 8, 6, 7):
            assert a.step(act)[0].tobytes() == b.step(act)[0].tobytes()
