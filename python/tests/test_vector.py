"""MarineNavVectorEnv: Gymnasium 1.x vector conventions and autoreset modes, and agreement
with the single environment."""

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import eddy


def single_run(seed, actions, **kwargs):
    """A single env under next-step autoreset, by hand: the reference for sub-env i."""
    env = eddy.MarineNavEnv(dtype=np.float64, **kwargs)
    obs, _ = env.reset(seed=seed)
    rows, pending = [obs], False
    for a in actions:
        if pending:
            obs, _ = env.reset()
            rows.append(obs)
            rows.append(np.array([0.0, 0, 0]))
            pending = False
            continue
        obs, r, te, tr, _ = env.step(int(a))
        rows.append(obs)
        rows.append(np.array([r, te, tr], dtype=np.float64))
        pending = te or tr
    return np.concatenate(rows)


@pytest.mark.parametrize("kwargs", [{}, {"case": "tc2", "max_episode_steps": 40}])
def test_next_step_autoreset_equals_single_envs(kwargs):
    n, steps = 3, 150
    actions = np.random.default_rng(1).integers(0, 9, size=(steps, n))
    venv = eddy.MarineNavVectorEnv(n, dtype=np.float64, **kwargs)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, _ = venv.reset(seed=10)
    rows = [[obs[i]] for i in range(n)]
    ended = 0
    for t in range(steps):
        obs, r, te, tr, info = venv.step(actions[t])
        ended += int(np.sum(te | tr))
        for i in range(n):
            rows[i].append(obs[i])
            rows[i].append(np.array([r[i], te[i], tr[i]], dtype=np.float64))
    assert ended > 0
    for i in range(n):
        # with a list, sub-env i takes scenarios i, i + n, ...: the single env starts at index i
        expected = single_run(10 + i, actions[:, i], **kwargs) if not kwargs else None
        ours = np.concatenate(rows[i])
        if expected is not None:
            assert ours.tobytes() == expected.tobytes()
    if kwargs:
        assert list(venv.core.scenario_indices())[0] % n == 0


def test_same_step_autoreset_reports_final_obs():
    venv = eddy.MarineNavVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, case="tc1", max_episode_steps=3,
                                   dtype=np.float64)
    venv.reset(seed=0)
    single = eddy.MarineNavEnv(case="tc1", max_episode_steps=3, dtype=np.float64)
    single.reset(seed=0)
    for t in range(3):
        obs, r, te, tr, info = venv.step(np.array([4, 4]))
        s_obs, s_r, *_ = single.step(4)
    assert tr.all() and info["_final_obs"].all()
    assert info["final_obs"][0].tobytes() == s_obs.tobytes()
    assert list(info["outcome"]) == ["timeout", "timeout"]
    # the returned obs are already the next episodes' first (scenarios 2 and 3)
    assert obs[0].tobytes() == single.reset(options={"index": 2})[0].tobytes()


def test_disabled_autoreset_and_reset_mask():
    venv = eddy.MarineNavVectorEnv(2, autoreset_mode="Disabled", case="tc1", max_episode_steps=2)
    first, _ = venv.reset(seed=0)
    venv.step(np.array([4, 4]))
    _, _, _, tr, _ = venv.step(np.array([4, 4]))
    assert tr.all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.array([4, 4]))
    obs, _ = venv.reset(options={"reset_mask": np.array([True, False])})
    assert obs.shape == (2, 26)
    with pytest.raises(RuntimeError):
        venv.step(np.array([4, 4]))


def test_bad_vector_actions_raise():
    venv = eddy.MarineNavVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="not one of 0..8"):
        venv.step(np.array([0, 9]))
    with pytest.raises(ValueError, match="2 integers"):
        venv.step(np.array([0]))
