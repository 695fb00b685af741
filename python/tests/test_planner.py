"""eddy.Planner: every planner kind, the authors' JSON weights against their forward pass,
bad input."""

import json

import numpy as np
import pytest

import eddy
from conftest import DQN_WEIGHTS, IQN_WEIGHTS, reference


@pytest.fixture(scope="module")
def forward():
    return json.loads(reference("golden_forward.json").read_text())


@pytest.mark.parametrize(
    "spec",
    ["apf", "ba", f"dqn:{DQN_WEIGHTS}", f"iqn:{IQN_WEIGHTS}", f"iqn:{IQN_WEIGHTS},phi=0.5,taus=grid",
     f"iqn:{IQN_WEIGHTS},phi=adaptive,taus=random:7", f"iqn:{IQN_WEIGHTS},quant"],
)
def test_every_spec_decides(spec):
    env = eddy.MarineNavEnv(case="tc2")
    obs, _ = env.reset(seed=0)
    planner = eddy.Planner(spec)
    for _ in range(20):
        d = planner.decide(obs)
        assert 0 <= d.action < 9 and d.fallback is None
        if spec.startswith(("iqn", "dqn")):
            assert d.q.shape == (9,) and d.q.dtype == np.float32
            assert d.action == int(np.argmax(d.q))
        if spec.startswith("iqn") and not spec.endswith("quant"):
            assert d.quantiles.shape == (32, 9)
            np.testing.assert_allclose(d.quantiles.mean(axis=0), d.q, rtol=1e-5, atol=1e-4)
            assert 0 < d.phi <= 1
        obs, _, terminated, truncated, _ = env.step(d.action)
        if terminated or truncated:
            break


def test_authors_iqn_json_weights_match_their_forward_pass(forward):
    path = reference("iqn_seed3/iqn_seed3_weights.json")
    planners = {}
    checked = 0
    for observation in forward["observations"]:
        for case in observation["cases"]:
            if case["tau_kind"] == "random":
                continue
            taus = "paper" if case["tau_kind"] == "paper_fixed" else "grid"
            phi = "adaptive" if case["cvar_kind"] == "adaptive" else repr(case["cvar"])
            spec = f"iqn:{path},phi={phi},taus={taus}"
            planner = planners.setdefault(spec, eddy.Planner(spec))
            d = planner.decide(np.asarray(observation["obs"]))
            np.testing.assert_allclose(d.q, case["qvals"], rtol=1e-5, atol=1e-3)
            np.testing.assert_allclose(d.quantiles, case["quantiles"], rtol=1e-5, atol=1e-3)
            np.testing.assert_allclose(planner.taus(), case["taus"], rtol=0, atol=0)
            assert d.action == case["greedy_action"]
            assert d.phi == pytest.approx(case["cvar"], rel=1e-6)
            checked += 1
    assert checked == 40 * 10


def test_authors_dqn_json_weights_match_their_q_values():
    golden = json.loads(reference("golden_dqn.json").read_text())
    planner = eddy.Planner(f"dqn:{reference('dqn_seed3/dqn_seed3_weights.json')}")
    for case in golden["cases"]:
        d = planner.decide(np.asarray(case["obs"]))
        np.testing.assert_allclose(d.q, case["qvals"], rtol=1e-5, atol=1e-3)
        assert d.action == case["greedy_action"]
    assert len(golden["cases"]) > 1000


def test_import_weights_gives_the_same_planner(tmp_path, forward):
    out = tmp_path / "iqn.eddy"
    src = reference("iqn_seed3/iqn_seed3_weights.json")
    eddy.import_weights(str(src), str(out), "iqn")
    a, b = eddy.Planner(f"iqn:{out}"), eddy.Planner(f"iqn:{src}")
    for observation in forward["observations"]:
        da, db = a.decide(observation["obs"]), b.decide(observation["obs"])
        assert da.action == db.action and da.q.tobytes() == db.q.tobytes()


def test_nan_observation_raises():
    planner = eddy.Planner(f"iqn:{IQN_WEIGHTS}")
    obs = np.zeros(26)
    obs[5] = np.nan
    with pytest.raises(ValueError, match=r"observation\[5\] = NaN is not finite"):
        planner.decide(obs)
    obs[5] = 1e300
    with pytest.raises(ValueError, match="overflows float32"):
        planner.decide(obs)
    with pytest.raises(ValueError, match="shape"):
        planner.decide(np.zeros(25))


def test_missing_weights_and_bad_specs_raise(tmp_path):
    with pytest.raises(FileNotFoundError, match="nowhere.eddy"):
        eddy.Planner("iqn:/nowhere.eddy")
    with pytest.raises(FileNotFoundError, match="nowhere.json"):
        eddy.Planner("dqn:/nowhere.json")
    with pytest.raises(ValueError, match="expected apf, ba"):
        eddy.Planner("pid")
    with pytest.raises(ValueError, match="outside"):
        eddy.Planner(f"iqn:{IQN_WEIGHTS},phi=1.5")
    broken = tmp_path / "broken.eddy"
    broken.write_bytes(IQN_WEIGHTS.read_bytes()[:-10])
    with pytest.raises(ValueError, match="broken.eddy"):
        eddy.Planner(f"iqn:{broken}")
    with pytest.raises(ValueError):
        eddy.Planner(f"dqn:{IQN_WEIGHTS}")
