"""Reads run.sh's raw outputs (DIR/authors-*.json, DIR/eddy-*.txt, DIR/floor.txt,
DIR/machine.txt) and prints the Markdown tables: `python3 summarise.py DIR`."""

import json
import os
import sys

out = sys.argv[1]

# Row label, then the phases (ours' and theirs' names) summed into it.
ROWS = [
    ("environment step", ["env"]),
    ("acting (forward for the action, epsilon)", ["act"]),
    ("replay (store + sample)", ["replay_push", "replay_sample"]),
    ("target forward + TD targets", ["target_forward"]),
    ("online forward + loss", ["online_forward", "online_forward_loss", "loss"]),
    ("backward", ["backward"]),
    ("gradient clipping", ["clip"]),
    ("optimiser (Adam)", ["optimizer"]),
    ("weights to eddy-core (ours) / target copy", ["sync", "target_copy"]),
    ("other (loop, logging, timers)", ["other"]),
]


def authors(algo):
    with open(os.path.join(out, f"authors-{algo}.json")) as f:
        return json.loads(f.read().strip().splitlines()[-1])["stretches"]


PATHS = ["burn", "host"]


def ours(algo, path):
    stretches = {}
    with open(os.path.join(out, f"eddy-{algo}-{path}.txt")) as f:
        for line in f:
            w = line.split()
            if not w or w[0] != "profile":
                continue
            s = stretches.setdefault(w[1], {"phases": {}})
            if w[2] == "steps":
                s.update(steps=int(w[3]), seconds=float(w[5]), steps_per_s=float(w[7]),
                         cpu_seconds=float(w[9]), cpu_steps_per_s=float(w[11]))
            elif w[2] == "phase":
                s["phases"][w[3]] = float(w[7])
    return [stretches["before_learning"], stretches["while_learning"]]


def floor():
    values, layers = {}, []
    with open(os.path.join(out, "floor.txt")) as f:
        for line in f:
            w = line.split()
            if w[0] in ("layer_gmacs", "layer_gmacs_matrixmultiply"):
                layers.append((w[0], w[1], w[2], float(w[3])))
            else:
                values[w[0]] = float(w[1])
    return values, layers


with open(os.path.join(out, "machine.txt")) as f:
    print("".join(f"    {line}" for line in f))

runs = {("authors", algo): authors(algo) for algo in ["iqn", "dqn"]}
runs.update({(path, algo): ours(algo, path) for path in PATHS for algo in ["iqn", "dqn"]})
print("| trainer | steps/s before learning starts (wall / CPU) | steps/s while learning (wall / CPU) "
      "| ours / theirs while learning (wall / CPU) |")
print("|---|---:|---:|---:|")
for algo in ["iqn", "dqn"]:
    for side in ["authors"] + PATHS:
        b, w = runs[(side, algo)]
        name = (f"authors' {algo.upper()}" + (" (SB3)" if algo == "dqn" else "") if side == "authors"
                else f"eddy-train --algo {algo} --gradient {side}")
        ratio = ""
        if side != "authors":
            a = runs[("authors", algo)][1]
            ratio = f"{w['steps_per_s'] / a['steps_per_s']:.1f}x / {w['cpu_steps_per_s'] / a['cpu_steps_per_s']:.1f}x"
        print(f"| {name} | {b['steps_per_s']:,.0f} / {b['cpu_steps_per_s']:,.0f} "
              f"| {w['steps_per_s']:,.0f} / {w['cpu_steps_per_s']:,.0f} | {ratio} |")


def phase_table(order, heads):
    print("| phase | " + " | ".join(heads) + " |")
    print("|---|" + "---:|" * len(order))
    for label, names in ROWS:
        cells = []
        for key in order:
            w = runs[key][1]
            us = 1e6 * sum(w["phases"].get(n, 0.0) for n in names) / w["steps"]
            cells.append(f"{us:,.1f} ({100 * us * w['steps'] / 1e6 / w['seconds']:.0f} %)")
        print(f"| {label} | " + " | ".join(cells) + " |")
    cells = [f"{1e6 * runs[k][1]['seconds'] / runs[k][1]['steps']:,.1f}" for k in order]
    print("| total | " + " | ".join(cells) + " |")


print("\nWhere the time goes while learning, microseconds per environment step (wall clock):\n")
order = [(side, algo) for algo in ["iqn", "dqn"] for side in ["authors"] + PATHS]
phase_table(order, [("authors" if s == "authors" else f"eddy {s}") + f" {a.upper()}" for s, a in order])

multi = [p for p in PATHS if os.path.exists(os.path.join(out, f"eddy-multi-iqn-{p}.txt"))]
if multi:
    for p in multi:
        runs[(p, "multi-iqn")] = ours("multi-iqn", p)
    print("\nThe multi-vessel IQN (ours), steps/s while learning (wall / CPU) and microseconds per "
          "environment step:\n")
    for p in multi:
        b, w = runs[(p, "multi-iqn")]
        print(f"- --gradient {p}: {w['steps_per_s']:,.0f} / {w['cpu_steps_per_s']:,.0f} steps/s, "
              f"{1e6 * w['seconds'] / w['steps']:,.1f} us per step ({w['steps']} steps while learning)")
    print()
    phase_table([(p, "multi-iqn") for p in multi], [f"eddy {p} multi-IQN" for p in multi])

values, layers = floor()
print("\nThe IQN gradient step against its arithmetic floor:\n")
print(f"- one thread, burn flex, 1024 x 1024 x 1024 f32 multiply: {values['matmul_1024_gmacs']:.1f} G multiply-adds/s"
      f" (matrixmultiply: {values.get('matmul_1024_gmacs_matrixmultiply', float('nan')):.1f})")
print(f"- multiply-adds per step: {values['step_macs_total']:,.0f} (target forward {values['step_macs_target_forward']:,.0f}, "
      f"online forward {values['step_macs_online_forward']:,.0f}, backward {values['step_macs_backward']:,.0f})")
for p in PATHS:
    print(f"- floor {values['floor_us']:.0f} us; measured step on the {p} path (update + sync to eddy-core, median of "
          f"{values['step_samples']:.0f}) {values['step_us_' + p]:.0f} us = {values['step_over_floor_' + p]:.2f}x the floor "
          f"({values['step_gmacs_' + p]:.1f} G multiply-adds/s)")
print("- the same multiply at each layer's shape (G multiply-adds/s, burn flex / matrixmultiply): "
      + ", ".join(f"{n} {s} {r:.1f}" for k, n, s, r in layers if k == "layer_gmacs")
      + " / " + ", ".join(f"{n} {r:.1f}" for k, n, s, r in layers if k != "layer_gmacs"))
