"""MultiVesselEnv (issue 30): PettingZoo's parallel API test, observations within the spaces,
seeding, copies mid-episode, the authors' golden multi-vessel episodes replayed through it
bit for bit (the tolerance of firmware-sim/world/tests/golden_env_multi.rs: none), every
recorded agent-episode of their evaluation runs replayed to its outcomes, and bad input."""

import copy
import json
import pickle
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import eddy
from conftest import reference_multi
from test_research import COPIES  # pickle, cloudpickle, copy.deepcopy, copy.copy


@pytest.fixture(scope="module")
def golden():
    return json.loads(reference_multi("golden_env_multi.json", "EDDY_GOLDEN_ENV_MULTI").read_text())


@pytest.fixture(scope="module")
def eval_scenarios():
    return reference_multi("eval_scenarios_multi.json", "EDDY_EVAL_SCENARIOS_MULTI")


def recorded(episode, dt_factor=1.0):
    """A golden episode's scenario entry, with the recorded initial velocities."""
    scenario = copy.deepcopy(episode["scenario"])
    scenario["robots"]["dt"] = [dt * dt_factor for dt in scenario["robots"]["dt"]]
    return {"scenario": scenario, "initial_velocity": [r["velocity"] for r in episode["initial"]]}


ENVS = {
    "default": dict(),
    "seven-f64": dict(vessels=7, dtype=np.float64),
    "strict-boundary": dict(vessels=4, cores=2, obstacles=6, min_start_goal_dis=30.0, mode="strict", boundary=True),
}


def api_test_warnings(env):
    """The warnings of PettingZoo's parallel API test on ``env`` (it passes or raises)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=1000)
    return {str(w.message) for w in caught}


IGNORED_OPTIONS = "MultiVesselEnv.reset ignores the options ['options']; the one option is 'index'"


@pytest.mark.parametrize("kind", ENVS)
def test_parallel_api_test_passes(kind):
    # the one warning: the test's own reset(options={"options": 1})
    assert api_test_warnings(eddy.MultiVesselEnv(**ENVS[kind])) == {IGNORED_OPTIONS}


def test_parallel_api_test_passes_on_a_scenario_file(eval_scenarios):
    env = eddy.MultiVesselEnv(scenarios=eval_scenarios)
    assert env.possible_agents == [f"vessel_{i}" for i in range(7)]  # schedules of 3 to 7 vessels
    # and, the first scenarios having 3 vessels of the 7 possible, PettingZoo's note that the
    # other 4 never ended
    assert api_test_warnings(env) == {
        IGNORED_OPTIONS, "No agents present but not all possible_agents are terminated or truncated"
    }


def rollout(env, seed, steps, rng_seed=0, resets=True):
    """Every value the environment gives under random actions, as bytes and plain values;
    checks the PettingZoo bookkeeping and that every observation is within its space."""
    rng = np.random.default_rng(rng_seed)
    obs, infos = env.reset(seed=seed)
    out = [sorted(obs)] + [obs[a].tobytes() for a in sorted(obs)]
    for _ in range(steps):
        if not env.agents:
            if not resets:
                break
            obs, infos = env.reset()
            out.append(("reset", infos[env.agents[0]]["scenario_index"]))
            out += [obs[a].tobytes() for a in env.agents]
            continue
        live = list(env.agents)
        actions = {a: int(rng.integers(0, 9)) for a in live}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        assert set(obs) == set(rewards) == set(terminations) == set(truncations) == set(infos) == set(live)
        for a in live:
            assert env.observation_space(a).contains(obs[a]), (a, obs[a])
            out.append((a, obs[a].tobytes(), float(rewards[a]).hex(), terminations[a], truncations[a],
                        infos[a]["outcome"], infos[a]["state"], float(infos[a]["episode_return"]).hex()))
        assert env.agents == [a for a in live if not (terminations[a] or truncations[a])]
    return out


@pytest.mark.parametrize("kwargs", [dict(), dict(vessels=5, dtype=np.float64, max_cycles=300)])
def test_same_seed_same_bits_and_other_seeds_differ(kwargs):
    a = rollout(eddy.MultiVesselEnv(**kwargs), 123, 1500)
    b = rollout(eddy.MultiVesselEnv(**kwargs), 123, 1500)
    c = rollout(eddy.MultiVesselEnv(**kwargs), 124, 1500)
    assert a == b
    assert a != c
    assert any(isinstance(x, tuple) and x[0] == "reset" for x in a)  # episodes ended and the stream went on


def test_reset_without_seed_continues_the_stream():
    env = eddy.MultiVesselEnv(dtype=np.float64)
    first, _ = env.reset(seed=7)
    second, _ = env.reset()
    assert first["vessel_0"].tobytes() != second["vessel_0"].tobytes()
    again, _ = env.reset(seed=7)
    assert all(again[a].tobytes() == first[a].tobytes() for a in first)
    then, _ = env.reset()
    assert all(then[a].tobytes() == second[a].tobytes() for a in second)


def test_counts_and_the_evaluation_schedule_default():
    env = eddy.MultiVesselEnv(vessels=5)
    obs, infos = env.reset(seed=0)
    assert env.possible_agents == env.agents == [f"vessel_{i}" for i in range(5)]
    assert env.observation_space("vessel_0").shape == (39,) and env.observation_space("vessel_0").dtype == np.float32
    assert env.action_space("vessel_4").n == 9
    state = env.state()
    assert state.shape == (5, 7) and state[:, 6].all() and np.isfinite(state).all()
    assert infos["vessel_0"] == {"outcome": None, "state": "normal", "episode_return": 0.0, "scenario_index": None}
    # every start and goal of the authors' generator at least 40 m apart: the goal's distance
    assert all(np.hypot(*obs[a][:2]) >= 40.0 for a in env.agents)


@pytest.mark.parametrize("how", COPIES)
@pytest.mark.parametrize("kwargs", [dict(), dict(vessels=4, dtype=np.float64, mode="strict"), "file"])
def test_a_copy_mid_episode_continues_bit_for_bit(how, kwargs, eval_scenarios):
    if kwargs == "file":
        kwargs = dict(scenarios=eval_scenarios, episodes=4)
    rng = np.random.default_rng(3)
    env = eddy.MultiVesselEnv(**kwargs)
    env.reset(seed=11)
    for _ in range(23):
        env.step({a: int(rng.integers(0, 9)) for a in env.agents})
    twin = COPIES[how](env)
    assert twin.agents == env.agents and twin.core is not env.core
    assert twin.state().tobytes() == env.state().tobytes()
    assert rollout_on(env, 1200) == rollout_on(twin, 1200)


def rollout_on(env, steps, rng_seed=5):
    """Random play from the current state on (resets without a seed at each episode's end)."""
    rng = np.random.default_rng(rng_seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
            out += [obs[a].tobytes() for a in env.agents]
            continue
        obs, rewards, terminations, truncations, infos = env.step({a: int(rng.integers(0, 9)) for a in env.agents})
        out += [(a, obs[a].tobytes(), float(rewards[a]).hex(), terminations[a], truncations[a], infos[a]["outcome"])
                for a in obs]
    return out


def test_a_copy_before_any_reset_and_after_the_end_and_a_corrupted_state():
    fresh = eddy.MultiVesselEnv()
    twin = pickle.loads(pickle.dumps(fresh))
    assert fresh.reset(seed=3)[0]["vessel_1"].tobytes() == twin.reset(seed=3)[0]["vessel_1"].tobytes()
    ended = eddy.MultiVesselEnv(max_cycles=3)
    ended.reset(seed=0)
    for _ in range(3):
        ended.step({a: 4 for a in ended.agents})
    twin = pickle.loads(pickle.dumps(ended))
    assert twin.agents == [] and twin.core.steps == 3
    with pytest.raises(RuntimeError, match="reset"):
        twin.step({})
    assert ended.reset()[0]["vessel_0"].tobytes() == twin.reset()[0]["vessel_0"].tobytes()
    env = eddy.MultiVesselEnv()
    env.reset(seed=0)
    env.step({a: 3 for a in env.agents})
    state = env.core.save()
    with pytest.raises(ValueError, match="cannot restore the multi-vessel environment"):
        eddy._eddy._restore_multi_env(state[:-5])
    tampered = state.replace(b'"actions":[3,3,3]', b'"actions":[5,3,3]')
    assert tampered != state
    with pytest.raises(ValueError, match="does not replay"):
        eddy._eddy._restore_multi_env(tampered)


def test_truncation_at_max_cycles_and_the_limit():
    env = eddy.MultiVesselEnv(max_cycles=5)
    env.reset(seed=1)
    for k in range(5):
        live = list(env.agents)
        _, _, terminations, truncations, infos = env.step({a: 4 for a in live})
    assert all(truncations[a] and not terminations[a] and infos[a]["outcome"] == "timeout" for a in live)
    assert env.agents == []
    # parallel_api_test sets max_cycles; the limit follows it, within the authors' 1001
    env.max_cycles = 1000
    assert env.core.max_steps == 1000
    with pytest.raises(ValueError, match="max_cycles"):
        env.max_cycles = 1002


def test_the_world_ends_every_vessel_at_the_1001st_step():
    """Straight on at full speed, no vessel collides in this empty water: the authors' env
    marks every one "too long episode" at its 1001st step, the trainer's last."""
    env = eddy.MultiVesselEnv(vessels=2, cores=0, obstacles=0, min_start_goal_dis=0.0)
    for seed in range(50):
        env.reset(seed=seed)
        steps = 0
        while env.agents:
            live = list(env.agents)
            _, _, terminations, truncations, infos = env.step({a: 7 for a in live})
            steps += 1
        if steps == 1001:
            assert all(truncations[a] and infos[a]["state"] == "too long episode" for a in live)
            return
    pytest.fail("no episode of 50 ran to the limit")


def test_scenario_lists_go_in_order_and_index_option(eval_scenarios):
    entries = json.loads(eval_scenarios.read_text())["scenarios"]
    env = eddy.MultiVesselEnv(scenarios=eval_scenarios, dtype=np.float64)
    seen = [env.reset(seed=0)[1]["vessel_0"]["scenario_index"], env.reset()[1]["vessel_0"]["scenario_index"]]
    assert seen == [0, 1]
    obs, infos = env.reset(options={"index": 499})
    assert infos["vessel_0"]["scenario_index"] == 499 and len(env.agents) == entries[499]["num_robots"]
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"index": len(entries)})
    with pytest.raises(ValueError, match="needs a scenario list"):
        eddy.MultiVesselEnv().reset(options={"index": 0})
    # one entry as a dict, the same as the file's
    one = eddy.MultiVesselEnv(scenarios=entries[3], dtype=np.float64)
    a, _ = one.reset(seed=0)
    b, _ = env.reset(options={"index": 3})
    assert all(a[k].tobytes() == b[k].tobytes() for k in a)
    # the first vessel's start is the file's, and it starts with the recorded velocity
    x, y, _, _, vx, vy = env.core.vessels()[0]
    assert [x, y] == entries[3]["scenario"]["robots"]["start"][0]
    assert [vx, vy] == entries[3]["initial_velocity"][0]


def replay(env, episode):
    """Replays a golden episode with its recorded actions; returns the values compared and
    the mismatches (bit comparisons)."""
    obs, infos = env.reset(seed=0)
    compared, mismatches = 0, []

    def same(what, ours, theirs):
        nonlocal compared
        ours, theirs = np.asarray(ours, dtype=np.float64), np.asarray(theirs, dtype=np.float64)
        compared += theirs.size
        if ours.shape != theirs.shape or ours.tobytes() != theirs.tobytes():
            mismatches.append((episode["id"], what))

    def vessel(i, rec, at):
        same(f"{at} state", env.core.vessels()[i], [rec["x"], rec["y"], rec["theta"], rec["speed"], *rec["velocity"]])

    assert env.agents == [f"vessel_{i}" for i in range(len(episode["initial"]))]
    for i, rec in enumerate(episode["initial"]):
        vessel(i, rec, f"initial {i}")
        same(f"initial {i} obs", obs[f"vessel_{i}"], rec["obs"])
    for step in episode["steps"]:
        t = step["t"]
        live = {f"vessel_{i}": rec for i, rec in enumerate(step["robots"]) if rec is not None}
        if set(live) != set(env.agents):
            mismatches.append((episode["id"], t, "agents", sorted(live), env.agents))
            break
        obs, rewards, terminations, truncations, infos = env.step({a: rec["action"] for a, rec in live.items()})
        for agent, rec in live.items():
            at = f"t {t} {agent}"
            vessel(int(agent.split("_")[1]), rec, at)
            same(f"{at} obs", obs[agent], rec["obs"])
            same(f"{at} reward", rewards[agent], rec["reward"])
            compared += 3  # done, state, deactivated
            if (terminations[agent] or truncations[agent]) != rec["done"]:
                mismatches.append((episode["id"], at, "done"))
            if infos[agent]["state"] != rec["info_state"]:
                mismatches.append((episode["id"], at, "state", infos[agent]["state"], rec["info_state"]))
            if (agent not in env.agents) != rec["deactivated"]:
                mismatches.append((episode["id"], at, "deactivated"))
    return compared, mismatches


def test_golden_episodes_through_python_bit_for_bit(golden):
    episodes = golden["episodes"]
    assert episodes
    total, expected, outcomes = 0, 0, set()
    for episode in episodes:
        env = eddy.MultiVesselEnv(scenarios=recorded(episode), dtype=np.float64)
        compared, mismatches = replay(env, episode)
        assert not mismatches, f"episode {episode['id']}: {mismatches[:5]}"
        total += compared
        # every recorded value: state (6) and obs of each vessel at the start, then of each
        # vessel in each step with its reward, done, state and deactivation
        expected += sum(6 + len(r["obs"]) for r in episode["initial"])
        expected += sum(6 + len(r["obs"]) + 4 for s in episode["steps"] for r in s["robots"] if r is not None)
        outcomes |= set(episode["robot_outcomes"])
    assert total == expected > 0
    # the file has vessels that reached their goal and vessels that collided
    assert {"reach goal", "collision"} <= outcomes


def test_golden_comparison_detects_a_wrong_constant(golden):
    """A 1e-6 relative change of the sub-step length must be seen."""
    failing = 0
    for episode in golden["episodes"][:4]:
        env = eddy.MultiVesselEnv(scenarios=recorded(episode, dt_factor=1 + 1e-6), dtype=np.float64)
        _, mismatches = replay(env, episode)
        failing += bool(mismatches)
    assert failing == 4


def test_the_authors_evaluation_episodes_replay_to_their_outcomes(eval_scenarios):
    """Every recorded agent-episode of the authors' evaluation runs (eval_results_multi.json,
    their protocol: at most 361 actions), its actions replayed on its scenario: each vessel's
    outcome, step count and discounted reward (bits, as firmware-sim/world/tests/
    eval_multi_fidelity.rs compares them), and the episode's length."""
    results = json.loads(reference_multi("eval_results_multi.json", "EDDY_EVAL_RESULTS_MULTI").read_text())
    entries = json.loads(eval_scenarios.read_text())["scenarios"]
    where = {(e["config_index"], e["episode"]): k for k, e in enumerate(entries)}
    env = eddy.MultiVesselEnv(scenarios=eval_scenarios, max_cycles=361, dtype=np.float64)
    env.reset(seed=0)
    runs, mismatches = 0, []
    for episode in results["episodes"]:
        for name, run in episode["agents"].items():
            env.reset(options={"index": where[(episode["config_index"], episode["episode"])]})
            robots = run["robots"]
            assert len(env.agents) == len(robots)
            discounted = [0.0] * len(robots)
            outcome = [None] * len(robots)
            t = 0
            while env.agents:
                live = [f"vessel_{i}" for i, r in enumerate(robots) if r["steps"] > t]
                if live != env.agents:
                    mismatches.append((episode["config_index"], episode["episode"], name, t, "agents"))
                    break
                _, rewards, _, _, infos = env.step({a: robots[int(a[7:])]["actions"][t] for a in live})
                for a in live:
                    i = int(a[7:])
                    discounted[i] += 0.99**t * rewards[a]
                    outcome[i] = infos[a]["outcome"]
                t += 1
            ours = [(o == "goal", o == "collision") for o in outcome]
            theirs = [(r["reach_goal"], r["collision"]) for r in robots]
            key = (episode["config_index"], episode["episode"], name)
            if ours != theirs or t != run["episode_steps"]:
                mismatches.append((*key, "outcomes", ours, theirs, t, run["episode_steps"]))
            if [float(d).hex() for d in discounted] != [float(d).hex() for d in run["discounted_rewards"]]:
                mismatches.append((*key, "discounted rewards"))
            runs += 1
    assert runs == sum(len(e["agents"]) for e in results["episodes"]) > 0
    assert not mismatches, f"{len(mismatches)} of {runs} agent-episodes differ: {mismatches[:5]}"


def test_float32_observations_are_the_networks_view(golden):
    episode = golden["episodes"][0]
    f32 = eddy.MultiVesselEnv(scenarios=recorded(episode))
    f64 = eddy.MultiVesselEnv(scenarios=recorded(episode), dtype=np.float64)
    a, _ = f32.reset(seed=0)
    b, _ = f64.reset(seed=0)
    assert all(a[k].dtype == np.float32 and a[k].tobytes() == b[k].astype(np.float32).tobytes() for k in a)


@pytest.mark.parametrize(
    "actions, error, match",
    [
        ({"vessel_0": 9, "vessel_1": 0, "vessel_2": 0}, ValueError, "vessel_0: action 9 is not one of 0..8"),
        ({"vessel_0": -1, "vessel_1": 0, "vessel_2": 0}, ValueError, "not one of 0..8"),
        ({"vessel_0": 2.5, "vessel_1": 0, "vessel_2": 0}, TypeError, "an action is an integer"),
        ({"vessel_0": True, "vessel_1": 0, "vessel_2": 0}, TypeError, "an action is an integer"),
        ({"vessel_0": np.array([1, 2]), "vessel_1": 0, "vessel_2": 0}, TypeError, "an action is an integer"),
        ({"vessel_0": 1, "vessel_1": 0, "vessel_2": 0, "boat": 1}, ValueError, "unknown agent 'boat'"),
        ({"vessel_0": 1, "vessel_1": 0, "vessel_2": 0, "vessel_3": 1}, ValueError, "unknown agent 'vessel_3'"),
        ({"vessel_0": 1, "vessel_1": 0}, ValueError, r"no action for \['vessel_2'\]"),
        ([1, 0, 0], TypeError, "actions is a dict"),
    ],
)
def test_bad_actions_raise_clearly(actions, error, match):
    env = eddy.MultiVesselEnv()
    env.reset(seed=0)
    with pytest.raises(error, match=match):
        env.step(actions)
    # nothing was stepped
    assert env.core.steps == 0


def test_an_ended_vessel_takes_no_action():
    env = eddy.MultiVesselEnv(vessels=7, min_start_goal_dis=10.0)
    rng = np.random.default_rng(0)
    env.reset(seed=2)
    while len(env.agents) == 7:
        env.step({a: int(rng.integers(0, 9)) for a in env.agents})
    gone = next(a for a in env.possible_agents if a not in env.agents)
    actions = {a: 4 for a in env.agents}
    with pytest.raises(ValueError, match=f"{gone} is not in the episode"):
        env.step({**actions, gone: 4})
    assert env.state()[int(gone.split("_")[1]), 6] == 0.0
    env.step(actions)


def test_bad_options_raise():
    with pytest.raises(ValueError, match="strict"):
        eddy.MultiVesselEnv(boundary=True)
    with pytest.raises(ValueError, match="mode"):
        eddy.MultiVesselEnv(mode="loose")
    with pytest.raises(ValueError, match="max_cycles"):
        eddy.MultiVesselEnv(max_cycles=0)
    with pytest.raises(ValueError, match="vessels"):
        eddy.MultiVesselEnv(vessels=0)
    with pytest.raises(ValueError, match="vessels"):
        eddy.MultiVesselEnv(vessels=2.5)
    with pytest.raises(FileNotFoundError, match="no-such-file"):
        eddy.MultiVesselEnv(scenarios="/no-such-file.json")
    with pytest.raises(ValueError, match="episode_data"):
        eddy.MultiVesselEnv(scenarios=[{"x": 1}])
    with pytest.raises(ValueError, match="render_mode"):
        eddy.MultiVesselEnv(render_mode="human")
    with pytest.raises(ValueError, match="options"):
        eddy.MultiVesselEnv().reset(seed=0, options={"index": -1})
