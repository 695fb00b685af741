"""What RL research code needs from the package (issue 29): copies and pickles with the full
state, the registered episode limit, declared observation bounds, a choice of curriculum
clock, planners from any thread."""

import copy
import pickle
import shutil
import threading
import warnings

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import eddy
from conftest import IQN_WEIGHTS, DQN_WEIGHTS, reference

COPIES = {
    "pickle": lambda x: pickle.loads(pickle.dumps(x)),
    "cloudpickle": lambda x: cloudpickle.loads(cloudpickle.dumps(x)),
    "deepcopy": copy.deepcopy,
    "copy": copy.copy,
}


def play(env, actions):
    """Every value the environment gives for these actions (resetting without a seed at each
    episode's end), as bytes and plain values."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(int(a))
        out.append((obs.tobytes(), float(reward).hex(), terminated, truncated, info["outcome"], info["energy"]))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs.tobytes(), info["scenario_index"]))
    return out


ENVS = {
    "generated": dict(),
    "generated-f64-strict": dict(dtype=np.float64, mode="strict"),
    "tc2-list": dict(case="tc2", episodes=4),
    "recorded": dict(case="tc1", episodes=3, render_mode="rgb_array"),
    "fixed-stage": dict(curriculum=False, total_steps=2_000_000, N=5),
}


@pytest.mark.parametrize("how", COPIES)
@pytest.mark.parametrize("kind", ENVS)
def test_an_env_copied_mid_episode_continues_bit_for_bit(kind, how):
    rng = np.random.default_rng(1)
    env = eddy.MarineNavEnv(**ENVS[kind])
    env.reset(seed=11)
    play(env, rng.integers(0, 9, size=37))
    twin = COPIES[how](env)
    actions = rng.integers(0, 9, size=2500)
    expected = play(env, actions)
    assert play(twin, actions) == expected
    if ENVS[kind].get("render_mode"):
        assert np.array_equal(env.render(), twin.render())


@pytest.mark.parametrize("how", COPIES)
def test_a_copy_is_independent_of_the_original(how):
    env = eddy.MarineNavEnv(case="tc1")
    env.reset(seed=0)
    env.step(4)
    twin = COPIES[how](env)
    for _ in range(5):
        twin.step(4)
    assert env.core.steps == 1 and twin.core.steps == 6
    assert env.np_random is not twin.np_random


def test_an_env_copied_before_any_reset_and_after_its_end():
    fresh = eddy.MarineNavEnv()
    twin = pickle.loads(pickle.dumps(fresh))
    assert fresh.reset(seed=3)[0].tobytes() == twin.reset(seed=3)[0].tobytes()
    ended = eddy.MarineNavEnv(max_episode_steps=3, case="tc1")
    ended.reset(seed=0)
    for _ in range(3):
        ended.step(4)
    twin = pickle.loads(pickle.dumps(ended))
    with pytest.raises(RuntimeError, match="reset"):
        twin.step(4)
    assert ended.reset()[0].tobytes() == twin.reset()[0].tobytes()


def test_a_corrupted_state_is_refused_clearly():
    env = eddy.MarineNavEnv(case="tc1")
    env.reset(seed=0)
    env.step(3)
    state = bytearray(env.core.save())
    with pytest.raises(ValueError, match="cannot restore the environment"):
        eddy._eddy._restore_env(bytes(state[:-5]))
    tampered = bytes(state).replace(b'"actions":[3]', b'"actions":[5]')
    assert tampered != bytes(state)
    with pytest.raises(ValueError, match="does not replay"):
        eddy._eddy._restore_env(tampered)


@pytest.mark.parametrize("autoreset", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("how", ["pickle", "deepcopy", "cloudpickle"])
def test_a_vector_env_copied_mid_run_continues_bit_for_bit(autoreset, how):
    rng = np.random.default_rng(2)
    env = eddy.MarineNavVectorEnv(4, autoreset_mode=autoreset, curriculum="shared", max_episode_steps=40)
    env.reset(seed=5)
    for _ in range(57):
        env.step(rng.integers(0, 9, size=4))
    twin = COPIES[how](env)
    for _ in range(150):
        actions = rng.integers(0, 9, size=4)
        a, b = env.step(actions), twin.step(actions)
        for x, y in zip(a[:4], b[:4]):
            assert x.tobytes() == y.tobytes()
        assert a[4].keys() == b[4].keys()


PLANNERS = [
    "apf",
    "ba",
    f"dqn:{DQN_WEIGHTS}",
    f"iqn:{IQN_WEIGHTS}",
    f"iqn:{IQN_WEIGHTS},phi=0.5,taus=grid",
    f"iqn:{IQN_WEIGHTS},taus=random:9",
    f"iqn:{IQN_WEIGHTS},risk=wang:-0.75,taus=random:4",
    f"iqn:{IQN_WEIGHTS},quant,taus=random:2",
]


def decisions(planner, observations):
    out = []
    for o in observations:
        d = planner.decide(o)
        out.append((d.action, None if d.q is None else d.q.tobytes(), d.phi,
                    None if d.quantiles is None else d.quantiles.tobytes(), d.fallback))
    return out


def observations(n, seed=0):
    env = eddy.MarineNavEnv(case="tc2", dtype=np.float64)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(0, 9)))
        if terminated or truncated:
            obs, _ = env.reset()
    return out


@pytest.mark.parametrize("how", ["pickle", "deepcopy", "copy", "cloudpickle"])
@pytest.mark.parametrize("spec", PLANNERS)
def test_a_planner_copied_mid_run_decides_as_the_original(spec, how):
    seen = observations(60)
    planner = eddy.Planner(spec, episode=3)
    decisions(planner, seen[:23])
    twin = COPIES[how](planner)
    if planner.taus() is not None:
        assert planner.taus().tobytes() == twin.taus().tobytes()
    assert decisions(twin, seen[23:]) == decisions(planner, seen[23:])
    assert twin.spec == planner.spec


def test_a_pickled_planner_carries_its_weights(tmp_path):
    path = tmp_path / "copy.eddy"
    shutil.copy(IQN_WEIGHTS, path)
    planner = eddy.Planner(f"iqn:{path},taus=random:1")
    blob = pickle.dumps(planner)
    path.unlink()
    twin = pickle.loads(blob)
    seen = observations(10)
    assert decisions(twin, seen) == decisions(planner, seen)


def test_a_planner_from_the_authors_json_pickles():
    json_path = reference("iqn_seed3/iqn_seed3_weights.json")
    planner = eddy.Planner(f"iqn:{json_path}")
    seen = observations(12)
    decisions(planner, seen[:4])
    assert decisions(pickle.loads(pickle.dumps(planner)), seen[4:]) == decisions(planner, seen[4:])


def test_the_registered_limit_and_a_users_k():
    spec = gym.spec("eddy/MarineNav-v0")
    assert spec.max_episode_steps == eddy.MAX_EPISODE_STEPS
    env = gym.make("eddy/MarineNav-v0", case="tc1", max_episode_steps=9)
    env.reset(seed=0)
    for k in range(1, 10):
        _, _, terminated, truncated, info = env.step(4)
        assert terminated is False and truncated == (k == 9)
    assert info["outcome"] == "timeout" and info["steps"] == 9
    with pytest.raises(ValueError, match="1000"):
        gym.make("eddy/MarineNav-v0", max_episode_steps=eddy.MAX_EPISODE_STEPS + 1)


def test_make_vec_gives_the_native_vector_env():
    env = gym.make_vec("eddy/MarineNav-v0", num_envs=3, vectorization_mode="vector_entry_point", case="tc2")
    assert isinstance(env, eddy.MarineNavVectorEnv) and env.num_envs == 3
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, eddy.N_OBS)
    # sub-environment 1 takes the list's scenario 1 first
    single = eddy.MarineNavEnv(case="tc2")
    assert single.reset(seed=1, options={"index": 1})[0].tobytes() == obs[1].tobytes()


@pytest.mark.parametrize("make", ["make", "direct"])
def test_check_env_prints_no_warning(make):
    env = gym.make("eddy/MarineNav-v0", case="tc2").unwrapped if make == "make" else eddy.MarineNavEnv(case="tc1")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def within(space, obs):
    return bool(np.all(obs >= space.low) and np.all(obs <= space.high))


@pytest.mark.parametrize("case", ["tc1", "tc2"])
def test_no_observation_of_the_public_scenarios_leaves_the_declared_bounds(case):
    """Every observation of every public scenario under the shipped IQN, and the bounds
    derived from the scenarios: the goal's at least each start's distance to its goal."""
    path = reference(f"paper_protocol/scenarios_{case}.json")
    probe = eddy.MarineNavEnv(scenarios=path, dtype=np.float64)
    n = probe.core.num_scenarios
    env = eddy.MarineNavVectorEnv(n, scenarios=path, dtype=np.float64, autoreset_mode="Disabled")
    space = env.single_observation_space
    planner = eddy.Planner(f"iqn:{IQN_WEIGHTS}")
    obs, _ = env.reset(seed=0)
    assert all(within(space, o) for o in obs)
    starts = obs[:, 2:4]
    assert np.all(np.linalg.norm(starts, axis=1) <= space.high[2])
    running = np.ones(n, dtype=bool)
    checked = 0
    while running.any():
        actions, _, _ = planner.decide_batch(obs)
        obs, _, terminated, truncated, _ = env.step(actions)
        assert all(within(space, o) for o in obs[running])
        checked += int(running.sum())
        ended = terminated | truncated
        running &= ~ended
        if ended.any():
            # each sub-environment runs one episode: the ended ones start another, unchecked
            obs, _ = env.reset(options={"reset_mask": ended})
    assert checked > n
    # generated training worlds, random actions, float64
    gen = eddy.MarineNavEnv(dtype=np.float64)
    o, _ = gen.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(3000):
        assert within(gen.observation_space, o)
        o, _, terminated, truncated, _ = gen.step(int(rng.integers(0, 9)))
        if terminated or truncated:
            o, _ = gen.reset()


def test_the_bounds_follow_the_settings():
    short = eddy.MarineNavEnv(max_episode_steps=10).observation_space.high
    long = eddy.MarineNavEnv().observation_space.high
    assert short[2] < long[2] and short[0] == long[0] and short[4] == long[4]
    few = eddy.MarineNavEnv(num_cores=1).observation_space.high
    assert few[0] < long[0]
    boundary = eddy.MarineNavEnv(boundary=True).observation_space.high
    assert boundary[2] < long[2]


def first_obs(env, seed, episode):
    obs, _ = env.reset(seed=seed)
    for _ in range(episode):
        obs, _ = env.reset()
    return obs.tobytes()


def test_curriculum_clocks():
    edge = 1_000_000  # the second curriculum stage begins here
    # "fixed": the same seed gives the same world whenever it is asked for.
    fixed = eddy.MarineNavEnv(curriculum="fixed", total_steps=edge - 5)
    a = fixed.reset(seed=0)[0].tobytes()
    for _ in range(10):
        fixed.step(4)
    assert fixed.reset(seed=0)[0].tobytes() == a
    # "instance": ten actions later the clock has crossed into the next stage.
    inst = eddy.MarineNavEnv(curriculum=True, total_steps=edge - 5)
    assert inst.reset(seed=0)[0].tobytes() == a
    for _ in range(10):
        inst.step(4)
    later = inst.reset(seed=0)[0].tobytes()
    stage2 = eddy.MarineNavEnv(curriculum="fixed", total_steps=edge)
    assert later == stage2.reset(seed=0)[0].tobytes() != a
    # A vector env: sub-env 0's second episode, after 4 vector steps of 3 sub-envs.
    def second_episode(clock):
        v = eddy.MarineNavVectorEnv(3, curriculum=clock, total_steps=edge - 10, autoreset_mode="Disabled")
        v.reset(seed=7)
        for _ in range(4):
            v.step(np.array([4, 4, 4]))
        obs, _ = v.reset(options={"reset_mask": np.array([True, False, False])})
        return obs[0].tobytes()
    stage1 = eddy.MarineNavEnv(curriculum="fixed", total_steps=edge - 10)
    stage2 = eddy.MarineNavEnv(curriculum="fixed", total_steps=edge)
    # "instance": 4 own actions, still stage 1; "shared": 12 actions together, stage 2.
    assert second_episode("instance") == first_obs(stage1, 7, 1)
    assert second_episode("shared") == first_obs(stage2, 7, 1)
    with pytest.raises(ValueError, match="curriculum"):
        eddy.MarineNavEnv(curriculum="global")


def test_a_planner_from_other_threads():
    seen = observations(40)
    expected = decisions(eddy.Planner(f"iqn:{IQN_WEIGHTS}"), seen)
    shared = eddy.Planner(f"iqn:{IQN_WEIGHTS}")
    results, errors = {}, []

    def work(name, planner):
        try:
            results[name] = decisions(planner, seen)
        except BaseException as e:  # noqa: BLE001 - a PanicException is a BaseException
            errors.append(e)

    threads = [threading.Thread(target=work, args=(f"own{i}", eddy.Planner(f"iqn:{IQN_WEIGHTS}"))) for i in range(3)]
    threads.append(threading.Thread(target=work, args=("shared", shared)))
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert all(r == expected for r in results.values()) and len(results) == 4


def test_decide_batch_is_decide_in_order_and_releases_the_gil():
    seen = np.array(observations(30))
    one = eddy.Planner(f"iqn:{IQN_WEIGHTS},taus=random:3")
    batch = eddy.Planner(f"iqn:{IQN_WEIGHTS},taus=random:3")
    actions, q, phi = batch.decide_batch(seen)
    for i, o in enumerate(seen):
        d = one.decide(o)
        assert actions[i] == d.action and q[i].tobytes() == d.q.tobytes() and phi[i] == d.phi
    with pytest.raises(ValueError, match="not finite"):
        batch.decide_batch(np.full((2, eddy.N_OBS), np.nan))
    # While one thread decides a long batch, another one runs Python.
    many = np.repeat(seen, 400, axis=0)
    done = threading.Event()
    counted = [0]

    def count():
        while not done.is_set():
            counted[0] += 1

    counter = threading.Thread(target=count)
    counter.start()
    before = counted[0]
    eddy.Planner(f"iqn:{IQN_WEIGHTS}").decide_batch(many)
    during = counted[0] - before
    done.set()
    counter.join()
    assert during > 10_000, f"the other thread counted {during} during the batch"
