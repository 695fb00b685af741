"""The authors' environment episodes (golden_env.json) replayed through the Python
environment, compared to the authors' numbers with the tolerance of the Rust test
(firmware-sim/world/tests/golden_env.rs, 1e-9); and the comparison must be able to fail."""

import copy
import json

import numpy as np
import pytest

import eddy
from conftest import reference

TOLERANCE = 1e-9


@pytest.fixture(scope="module")
def golden():
    return json.loads(reference("golden_env.json").read_text())


def replay(episode, config, mode="compat"):
    """Max abs error over every number of the episode, and the discrete mismatches."""
    env = eddy.MarineNavEnv(scenarios=config, boundary=episode["set_boundary"], dtype=np.float64, mode=mode,
                            render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    worst, mismatches = 0.0, []

    def close(ours, theirs):
        nonlocal worst
        err = np.max(np.abs(np.asarray(ours, dtype=np.float64) - np.asarray(theirs, dtype=np.float64)))
        worst = max(worst, float(err) if np.isfinite(err) else np.inf)

    def state(entry):
        x, y, theta, speed = env.core.vessel
        close([x, y, theta, speed], [entry["x"], entry["y"], entry["theta"], entry["speed"]])
        close(env.core.velocity, entry["velocity"])

    state(episode["initial"])
    close(obs, episode["initial"]["obs"])
    n = episode["N"]
    for k, (action, step) in enumerate(zip(episode["actions"], episode["steps"])):
        obs, reward, terminated, truncated, info = env.step(int(action))
        state(step)
        close(obs, step["obs"])
        close([reward], [step["reward"]])
        if (terminated or truncated) != step["done"]:
            mismatches.append((k, "done", terminated, step["done"]))
        if info["state"] != step["info_state"]:
            mismatches.append((k, "state", info["state"], step["info_state"]))
        if info["energy"] != sum(s["energy_cost"] for s in episode["steps"][: k + 1]):
            mismatches.append((k, "energy"))
    traj = env.core.trajectory()[1:]
    expected = np.asarray(episode["substep_trajectory"], dtype=np.float64)
    if traj.shape != expected.shape:
        mismatches.append(("trajectory shape", traj.shape, expected.shape))
    else:
        close(traj, expected)
    if len(episode["steps"]) != len(episode["actions"]):
        mismatches.append(("steps", len(episode["steps"]), len(episode["actions"])))
    if info["state"] != episode["final_state"]:
        mismatches.append(("final_state", info["state"], episode["final_state"]))
    assert n == config["robot"]["N"]
    return worst, mismatches


def test_golden_episodes_through_python(golden):
    episodes = golden["episodes"]
    assert len(episodes) == 20
    finals = set()
    for episode in episodes:
        worst, mismatches = replay(episode, episode["config"])
        assert not mismatches, f"episode {episode['id']}: {mismatches[:5]}"
        assert worst <= TOLERANCE, f"episode {episode['id']}: max |python - authors| {worst:e}"
        finals.add(episode["final_state"])
    # The file covers every ending the world has.
    assert finals >= {"reach goal", "collision", "out of boundary", "normal"}


def test_golden_comparison_detects_a_wrong_constant(golden):
    """A 1e-6 relative change of the sub-step length must push the errors past the tolerance."""
    worst_all = 0.0
    for episode in golden["episodes"]:
        config = copy.deepcopy(episode["config"])
        config["robot"]["dt"] *= 1 + 1e-6
        worst, _ = replay(episode, config)
        worst_all = max(worst_all, worst)
    assert worst_all > 1e3 * TOLERANCE
