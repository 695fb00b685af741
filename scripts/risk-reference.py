#!/usr/bin/env python3
"""Reference values of the distortion risk measures, for core/tests/risk_reference.rs.

eddy-core distorts the IQN's quantile fractions in f32 (core/src/iqn/risk.rs, normal.rs):
CVaR, Wang (with its own f32 normal CDF and AS 241 inverse), CPW and Pow, as Dabney et al.
2018 define them. This script computes the same functions independently, in mpmath at 200
bits (about 60 digits), each value rounded once to the nearest double, on the fractions and
parameters the Rust test reads from the file it writes (every f32 input as its bits, every
reference as the bits of a double).

Why extended precision: in float64, Pow for eta < 0, 1 - (1 - tau) ** (1 / (1 - eta)),
cancels for small tau, and numpy's vectorised power differs in the last bit from one CPU to
another (Intel's SVML on AVX-512 cores, libm elsewhere); the cancellation made that a relative
difference of 1e-10, and a file written on one CPU "was not current" on the next. Rounded
once from 60 digits, every value is the correctly rounded double (the error before rounding,
about 1e-55 relative, would have to straddle a midpoint), so the file is the same bits on
every CPU, with any libm and any SIMD; no numpy transcendental reaches it (numpy only rounds to
f32 and builds the paper's grid, np.arange: additions and products, exact IEEE operations).

    python3 -m venv /tmp/sp && /tmp/sp/bin/pip install mpmath numpy
    /tmp/sp/bin/python scripts/risk-reference.py > core/tests/data/risk_reference.json
    /tmp/sp/bin/python scripts/risk-reference.py --check core/tests/data/risk_reference.json

--check recomputes every value and compares it with the committed file bit for bit; it names
each array that differs, how many values, and the largest relative difference with where it
is. scripts/test.sh runs it.
"""
import json
import struct
import sys

import mpmath
import numpy as np
from mpmath import mp, mpf

F32 = np.float32
mp.prec = 200


def f32_bits(x):
    return "%08x" % struct.unpack("<I", struct.pack("<f", float(F32(x))))[0]


def f64_bits(x):
    return "%016x" % struct.unpack("<Q", struct.pack("<d", float(x)))[0]


def from_f32_bits(h):
    return float(struct.unpack("<f", struct.pack("<I", int(h, 16)))[0])


def from_f64_bits(h):
    return struct.unpack("<d", struct.pack("<Q", int(h, 16)))[0]


def logspace(start, stop, num):
    """np.logspace(start, stop, num) with its power taken in mpmath: np.linspace's doubles
    (exact IEEE arithmetic), then 10 ** y correctly rounded (numpy's vectorised power is not
    the same bits on every CPU)."""
    return [float(mpf(10) ** mpf(float(y))) for y in np.linspace(start, stop, num)]


# The paper's set (np.arange(0.05, 1, 0.03) in f32), the midpoint grid, and fractions near
# the ends and the middle (the smallest a U[0, 1) draw of 24 bits gives, 2^-24, is in).
PAPER = [float(t) for t in np.arange(0.05, 1, 0.03).astype(F32)]
GRID = [float(F32((k + 0.5) / 32)) for k in range(32)]
EXTRA = [float(F32(t)) for t in [2.0**-24, 1e-6, 1e-4, 1e-3, 0.01, 0.1, 0.25, 0.4, 0.5, 0.6, 0.9, 0.99, 0.999,
                                 0.9999, 1 - 2.0**-24]]
LOG = [float(F32(t)) for t in logspace(-7, float(mpmath.log10(0.5)), 40)]
TAUS = sorted(set(PAPER + GRID + EXTRA + LOG + [1 - t for t in LOG if 1 - t < 1]))
TAUS = sorted(set(float(F32(t)) for t in TAUS if 0 < float(F32(t)) < 1))

# Each measure at its accepted ends, its neutral value, the IQN paper's values and a few more.
PARAMS = {
    "cvar": [1e-4, 0.1, 0.25, 0.5, 0.75, 1.0],
    "wang": [-6.0, -3.0, -1.5, -0.75, -0.25, 0.0, 0.25, 0.75, 1.5, 6.0],
    "cpw": [0.3, 0.5, 0.71, 1.0, 1.5, 3.0, 10.0],
    "pow": [-10.0, -2.0, -1.0, -0.5, 0.0, 0.5, 2.0, 10.0],
}


def ppf(p):
    """Phi^-1(p) for 0 < p < 1, to the working precision: erfinv, then Newton steps on mpmath's
    Phi until they no longer move it (erfinv alone loses digits next to 1 and 0)."""
    p = mpf(p)
    x = mpmath.sqrt(2) * mpmath.erfinv(2 * p - 1)
    for _ in range(100):
        step = (mpmath.ncdf(x) - p) / mpmath.npdf(x)
        x -= step
        if abs(step) <= abs(x) * mpf(2) ** (-mp.prec + 8):
            return x
    raise ArithmeticError("ppf(%r) does not converge" % p)


def distort(measure, eta, tau):
    """beta_eta(tau), exact f32 inputs (as doubles) in, the nearest double out."""
    eta, tau = mpf(eta), mpf(tau)
    if measure == "cvar":
        beta = eta * tau
    elif measure == "wang":
        beta = mpmath.ncdf(ppf(tau) + eta)
    elif measure == "cpw":
        a, b = tau**eta, (1 - tau) ** eta
        beta = a / (a + b) ** (1 / eta)
    elif measure == "pow":
        if eta >= 0:
            beta = tau ** (1 / (1 + eta))
        else:
            beta = 1 - (1 - tau) ** (1 / (1 - eta))
    else:
        raise ValueError(measure)
    return float(beta)


def document():
    x = [float(F32(k / 100)) for k in range(-1000, 1001)]
    return {
        "generator": "scripts/risk-reference.py, mpmath %s at %d bits, each value rounded once to f64"
        % (mpmath.__version__, mp.prec),
        "taus": [f32_bits(t) for t in TAUS],
        "measures": [
            {
                "measure": m,
                "eta": f32_bits(eta),
                "beta": [f64_bits(distort(m, float(F32(eta)), t)) for t in TAUS],
            }
            for m, etas in PARAMS.items()
            for eta in etas
        ],
        "normal_cdf": {"x": [f32_bits(v) for v in x], "cdf": [f64_bits(mpmath.ncdf(v)) for v in x]},
        "normal_ppf": {"p": [f32_bits(v) for v in TAUS], "ppf": [f64_bits(ppf(v)) for v in TAUS]},
    }


def differences(name, old, new, inputs, parse):
    """One line per array that differs: how many values, the largest relative difference, where."""
    if len(old) != len(new):
        return ["%s: %d values in the file, %d computed" % (name, len(old), len(new))]
    diff = [(i, parse(a), parse(b)) for i, (a, b) in enumerate(zip(old, new)) if a != b]
    if not diff:
        return []
    i, a, b = max(diff, key=lambda d: abs(d[1] - d[2]) / max(abs(d[1]), abs(d[2]), 1e-300))
    rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
    at = "" if inputs is None else " at %r" % inputs[i]
    return ["%s: %d of %d values differ; largest relative difference %.3g (index %d%s: file %r, computed %r)"
            % (name, len(diff), len(old), rel, i, at, a, b)]


def check(path):
    with open(path) as f:
        old = json.load(f)
    new = document()
    bad = []
    bad += differences("taus", old["taus"], new["taus"], None, from_f32_bits)
    taus = [from_f32_bits(h) for h in new["taus"]]
    keys = lambda doc: [(m["measure"], m["eta"]) for m in doc["measures"]]
    if keys(old) != keys(new):
        bad.append("measures: the file has %s, computed %s" % (keys(old), keys(new)))
    else:
        for o, n in zip(old["measures"], new["measures"]):
            name = "beta of %s(%g)" % (o["measure"], from_f32_bits(o["eta"]))
            bad += differences(name, o["beta"], n["beta"], taus, from_f64_bits)
    for key, inp, out in (("normal_cdf", "x", "cdf"), ("normal_ppf", "p", "ppf")):
        bad += differences("%s.%s" % (key, inp), old[key][inp], new[key][inp], None, from_f32_bits)
        inputs = [from_f32_bits(h) for h in new[key][inp]]
        bad += differences("%s.%s" % (key, out), old[key][out], new[key][out], inputs, from_f64_bits)
    if bad:
        print("%s is not current (written by %s; computed by %s):" % (path, old.get("generator"), new["generator"]))
        for line in bad:
            print("  " + line)
        print("regenerate it (see this script's docstring)")
        return 1
    print("%s is current, bit for bit (%s)" % (path, new["generator"]))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--check":
        sys.exit(check(sys.argv[2]))
    json.dump(document(), sys.stdout, indent=0)
    sys.stdout.write("\n")
