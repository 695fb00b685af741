"""A paper-protocol episode through Python equals `eddy-sim eval`'s, and `render()` is the
picture `eddy-sim render` draws."""

import json
import struct
import subprocess
import zlib

import numpy as np
import pytest

import eddy
from conftest import IQN_WEIGHTS, eddy_sim_binary

EPISODES = 4
SPECS = [f"iqn:{IQN_WEIGHTS}", f"iqn:{IQN_WEIGHTS},phi=0.25,taus=random:3", "apf"]


def run_python(spec, case, index):
    env = eddy.MarineNavEnv(case=case, seed=15, episodes=EPISODES)
    planner = eddy.Planner(spec, episode=index)
    obs, _ = env.reset(seed=0, options={"index": index})
    actions, total = [], 0.0
    while True:
        action = planner.decide(obs).action
        obs, reward, terminated, truncated, info = env.step(action)
        actions.append(action)
        total += reward
        if terminated or truncated:
            return info, actions, total, env.core.seconds_per_action * info["steps"]


@pytest.mark.parametrize("case", ["tc2", "tc1"])
def test_paper_protocol_episodes_equal_eddy_sim_eval(tmp_path, case):
    out = tmp_path / "eval.json"
    cmd = [str(eddy_sim_binary()), "eval", "--case", case, "--episodes", str(EPISODES), "--quiet", "--json", str(out)]
    for spec in SPECS:
        cmd += ["--planner", spec]
    subprocess.run(cmd, check=True, capture_output=True)
    results = json.loads(out.read_text())["episodes"]
    assert len(results) == EPISODES * len(SPECS)
    for r in results:
        info, actions, total, time = run_python(r["planner"], case, r["scenario"])
        assert actions == r["actions"], (r["planner"], r["scenario"])
        assert info["outcome"] == r["outcome"]
        assert info["steps"] == r["steps"]
        assert info["energy"] == r["energy"]
        assert total == r["return"] and info["episode_return"] == r["return"]
        assert time == r["time"]


def read_png(path):
    """An 8-bit RGB, non-interlaced PNG as a (height, width, 3) array (what plotters writes)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat = 8, b""
    while pos < len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        chunk = data[pos + 8:pos + 8 + length]
        if kind == b"IHDR":
            width, height, depth, colour, _, _, interlace = struct.unpack(">IIBBBBB", chunk)
            assert (depth, colour, interlace) == (8, 2, 0)
        elif kind == b"IDAT":
            idat += chunk
        pos += 12 + length
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(height, 1 + 3 * width)
    out = np.zeros((height, 3 * width), dtype=np.int32)
    prev = np.zeros(3 * width, dtype=np.int32)
    for y in range(height):
        kind, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        if kind == 0:
            row = line
        elif kind == 2:
            row = (line + prev) & 0xFF
        else:
            row = np.zeros_like(line)
            for x in range(3 * width):
                a = row[x - 3] if x >= 3 else 0
                b = prev[x]
                c = prev[x - 3] if x >= 3 else 0
                if kind == 1:
                    pred = a
                elif kind == 3:
                    pred = (a + b) // 2
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                row[x] = (line[x] + pred) & 0xFF
        out[y] = row
        prev = row
    return out.reshape(height, width, 3).astype(np.uint8)


def test_render_is_the_eddy_sim_render_picture(tmp_path):
    png = tmp_path / "fig1.png"
    subprocess.run(
        [str(eddy_sim_binary()), "render", "--case", "tc2", "--index", "1", "--planner", "apf", "--out", str(png)],
        check=True, capture_output=True,
    )
    env = eddy.MarineNavEnv(case="tc2", seed=15, render_mode="rgb_array", render_label="apf")
    planner = eddy.Planner("apf")
    obs, _ = env.reset(seed=0, options={"index": 1})
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(planner(obs))
        done = terminated or truncated
    frame = env.render()
    expected = read_png(png)
    assert frame.shape == expected.shape == (800, 900, 3)
    assert np.array_equal(frame, expected)
    # and the picture shows the trajectory: one more step of another episode changes it
    env.reset(options={"index": 1})
    assert not np.array_equal(env.render(), expected)
