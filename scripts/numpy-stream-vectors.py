#!/usr/bin/env python3
"""Reference sequences of numpy's legacy RandomState, for firmware-sim/cli/tests/paper_stream.rs.

The authors' simulator draws its scenarios from numpy.random.RandomState(seed) (SPEC section 1);
eddy-sim reimplements the draws it makes (eddy_sim::numpy_rng). This script asks numpy itself,
so that the Rust test compares against the real thing, every double as its IEEE-754 bits.

    python3 -m venv /tmp/np && /tmp/np/bin/pip install numpy
    /tmp/np/bin/python scripts/numpy-stream-vectors.py > firmware-sim/cli/tests/data/numpy_stream.json
"""
import json
import struct
import sys

import numpy as np

SEEDS = [0, 1, 7, 15, 2026, 31337, 123456789, 2**32 - 1]


def bits(x):
    return "%016x" % struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def case(seed):
    out = {"seed": seed}
    rs = np.random.RandomState(seed)
    out["random_sample"] = [bits(rs.random_sample()) for _ in range(300)]
    rs = np.random.RandomState(seed)
    seq = []
    for _ in range(100):
        seq.extend(rs.uniform(low=np.zeros(2), high=np.array([50, 50])))  # core centre: x then y
        seq.append(rs.uniform(low=5, high=10))  # v_edge
        seq.extend(rs.uniform(low=5, high=np.array([45, 45])))  # obstacle centre
        seq.append(rs.uniform(low=1, high=3))  # obstacle radius
        seq.append(rs.uniform(low=-2.5, high=7.25))
    out["uniform"] = {
        "pattern": "per round: uniform([0,0],[50,50]) (2), uniform(5,10), uniform(5,[45,45]) (2), uniform(1,3), uniform(-2.5,7.25)",
        "values": [bits(v) for v in seq],
    }
    rs = np.random.RandomState(seed)
    coins = [int(rs.binomial(1, 0.5)) for _ in range(300)]
    out["binomial_1_half"] = {"values": coins, "next_random_sample": bits(rs.random_sample())}
    rs = np.random.RandomState(seed)
    mixed = []
    for _ in range(200):
        x, y = rs.uniform(low=np.zeros(2), high=np.array([50, 50]))
        c = int(rs.binomial(1, 0.5))
        v = rs.uniform(low=5, high=10)
        mixed.append([bits(x), bits(y), c, bits(v)])
    out["core_tries"] = mixed
    return out


def main():
    doc = {
        "description": "numpy legacy RandomState reference draws (scripts/numpy-stream-vectors.py)",
        "numpy": np.__version__,
        "cases": [case(s) for s in SEEDS],
    }
    json.dump(doc, sys.stdout, indent=0)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
