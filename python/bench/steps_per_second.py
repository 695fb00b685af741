"""Steps per second through Python: eddy.MarineNavEnv and eddy.MarineNavVectorEnv on the
paper's Test Case 2 worlds with N = 10 sub-steps per action (the setting of the authors'
4.9 ms per step), uniformly random actions drawn beforehand, episodes reset as they end.

    python python/bench/steps_per_second.py [--steps 20000] [--envs 1 8 64]
"""

import argparse
import time

import numpy as np

import eddy


def single(steps: int) -> float:
    env = eddy.MarineNavEnv(case="tc2", seed=15, N=10)
    actions = np.random.default_rng(0).integers(0, 9, size=steps).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector(num_envs: int, steps: int) -> float:
    env = eddy.MarineNavVectorEnv(num_envs, case="tc2", seed=15, N=10)
    calls = max(1, steps // num_envs)
    actions = np.random.default_rng(0).integers(0, 9, size=(calls, num_envs))
    env.reset(seed=0)
    start = time.perf_counter()
    for row in actions:
        env.step(row)
    return calls * num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 64])
    parser.add_argument("--repeat", type=int, default=3, help="best of REPEAT runs")
    args = parser.parse_args()
    authors = 1 / 4.9e-3
    rate = max(single(args.steps) for _ in range(args.repeat))
    print(f"MarineNavEnv.step           {rate:10.0f} steps/s  {1e6 / rate:8.1f} us/step  x{rate / authors:.0f} the authors' env")
    for n in args.envs:
        rate = max(vector(n, args.steps) for _ in range(args.repeat))
        print(f"MarineNavVectorEnv({n:3d}).step {rate:10.0f} steps/s  {1e6 / rate:8.1f} us/step  x{rate / authors:.0f} the authors' env")


if __name__ == "__main__":
    main()
