#!/usr/bin/env python3
"""Reference values of the distortion risk measures, for core/tests/risk_reference.rs.

eddy-core distorts the IQN's quantile fractions in f32 (core/src/iqn/risk.rs, normal.rs):
CVaR, Wang (with its own f32 normal CDF and AS 241 inverse), CPW and Pow, as Dabney et al.
2018 define them. This script computes the same functions independently, in float64 with
scipy.stats.norm and numpy, on the fractions and parameters the Rust test reads from the
file it writes (every f32 input as its bits, every reference as the bits of a double).

    python3 -m venv /tmp/sp && /tmp/sp/bin/pip install scipy numpy
    /tmp/sp/bin/python scripts/risk-reference.py > core/tests/data/risk_reference.json
    /tmp/sp/bin/python scripts/risk-reference.py --check core/tests/data/risk_reference.json

--check recomputes every value and compares it with the committed file (relative 1e-12:
another scipy may round its last bits differently); scripts/test.sh runs it.
"""
import json
import struct
import sys

import numpy as np
import scipy
from scipy.stats import norm

F32 = np.float32


def f32_bits(x):
    return "%08x" % struct.unpack("<I", struct.pack("<f", float(F32(x))))[0]


def f64_bits(x):
    return "%016x" % struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def from_f32_bits(h):
    return float(struct.unpack("<f", struct.pack("<I", int(h, 16)))[0])


def from_f64_bits(h):
    return struct.unpack("<d", struct.pack("<Q", int(h, 16)))[0]


# The paper's set (np.arange(0.05, 1, 0.03) in f32), the midpoint grid, and fractions near
# the ends and the middle (the smallest a U[0, 1) draw of 24 bits gives, 2^-24, is in).
PAPER = [float(t) for t in np.arange(0.05, 1, 0.03).astype(F32)]
GRID = [float(F32((k + 0.5) / 32)) for k in range(32)]
EXTRA = [float(F32(t)) for t in [2.0**-24, 1e-6, 1e-4, 1e-3, 0.01, 0.1, 0.25, 0.4, 0.5, 0.6, 0.9, 0.99, 0.999,
                                 0.9999, 1 - 2.0**-24]]
LOG = [float(F32(t)) for t in np.logspace(-7, np.log10(0.5), 40)]
TAUS = sorted(set(PAPER + GRID + EXTRA + LOG + [1 - t for t in LOG if 1 - t < 1]))
TAUS = sorted(set(float(F32(t)) for t in TAUS if 0 < float(F32(t)) < 1))

# Each measure at its accepted ends, its neutral value, the IQN paper's values and a few more.
PARAMS = {
    "cvar": [1e-4, 0.1, 0.25, 0.5, 0.75, 1.0],
    "wang": [-6.0, -3.0, -1.5, -0.75, -0.25, 0.0, 0.25, 0.75, 1.5, 6.0],
    "cpw": [0.3, 0.5, 0.71, 1.0, 1.5, 3.0, 10.0],
    "pow": [-10.0, -2.0, -1.0, -0.5, 0.0, 0.5, 2.0, 10.0],
}


def distort(measure, eta, tau):
    """beta_eta(tau) in float64, from the f32 values as doubles (exact)."""
    tau = np.asarray(tau, dtype=np.float64)
    if measure == "cvar":
        return eta * tau
    if measure == "wang":
        return norm.cdf(norm.ppf(tau) + eta)
    if measure == "cpw":
        a, b = tau**eta, (1 - tau) ** eta
        return a / (a + b) ** (1 / eta)
    if measure == "pow":
        if eta >= 0:
            return tau ** (1 / (1 + eta))
        return 1 - (1 - tau) ** (1 / (1 - eta))
    raise ValueError(measure)


def document():
    x = [float(F32(k / 100)) for k in range(-1000, 1001)]
    p = TAUS
    return {
        "generator": "scripts/risk-reference.py, scipy %s, numpy %s" % (scipy.__version__, np.__version__),
        "taus": [f32_bits(t) for t in TAUS],
        "measures": [
            {
                "measure": m,
                "eta": f32_bits(eta),
                "beta": [f64_bits(b) for b in distort(m, float(F32(eta)), TAUS)],
            }
            for m, etas in PARAMS.items()
            for eta in etas
        ],
        "normal_cdf": {"x": [f32_bits(v) for v in x], "cdf": [f64_bits(v) for v in norm.cdf(x)]},
        "normal_ppf": {"p": [f32_bits(v) for v in p], "ppf": [f64_bits(v) for v in norm.ppf(p)]},
    }


def same(a, b):
    """Relative 1e-12 (absolute below 1e-300): two scipy builds may differ in the last bits."""
    return a == b or abs(a - b) <= 1e-12 * max(abs(a), abs(b), 1e-300)


def check(path):
    with open(path) as f:
        old = json.load(f)
    new = document()
    bad = []
    if old["taus"] != new["taus"]:
        bad.append("taus")
    if len(old["measures"]) != len(new["measures"]):
        bad.append("measures: count")
    for o, n in zip(old["measures"], new["measures"]):
        if (o["measure"], o["eta"]) != (n["measure"], n["eta"]):
            bad.append("measures: %s %s" % (o["measure"], o["eta"]))
        elif not all(same(from_f64_bits(a), from_f64_bits(b)) for a, b in zip(o["beta"], n["beta"])):
            bad.append("beta of %s(%g)" % (o["measure"], from_f32_bits(o["eta"])))
    for key, inp, out in (("normal_cdf", "x", "cdf"), ("normal_ppf", "p", "ppf")):
        if old[key][inp] != new[key][inp] or not all(
            same(from_f64_bits(a), from_f64_bits(b)) for a, b in zip(old[key][out], new[key][out])
        ):
            bad.append(key)
    if bad:
        print("%s is not current: %s; regenerate it (see this script's docstring)" % (path, ", ".join(bad)))
        return 1
    print("%s is current (%s)" % (path, new["generator"]))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--check":
        sys.exit(check(sys.argv[2]))
    json.dump(document(), sys.stdout, indent=0)
    sys.stdout.write("\n")
