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


def ours(algo):
    stretches = {}
    with open(os.path.join(out, f"eddy-{algo}.txt")) as f:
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
            if w[0] == "layer_gmacs":
                layers.append((w[1], w[2], float(w[3])))
            else:
                values[w[0]] = float(w[1])
    return values, layers


with open(os.path.join(out, "machine.txt")) as f:
    print("".join(f"    {line}" for line in f))

runs = {(side, algo): (authors if side == "authors" else ours)(algo)
        for side in ["authors", "eddy"] for algo in ["iqn", "dqn"]}
print("| trainer | steps/s before learning starts (wall / CPU) | steps/s while learning (wall / CPU) "
      "| ours / theirs while learning (wall / CPU) |")
print("|---|---:|---:|---:|")
for algo in ["iqn", "dqn"]:
    for side in ["authors", "eddy"]:
        b, w = runs[(side, algo)]
        name = {"authors": f"authors' {algo.upper()}" + (" (SB3)" if algo == "dqn" else ""),
                "eddy": f"eddy-train --algo {algo}"}[side]
        ratio = ""
        if side == "eddy":
            a = runs[("authors", algo)][1]
            ratio = f"{w['steps_per_s'] / a['steps_per_s']:.1f}x / {w['cpu_steps_per_s'] / a['cpu_steps_per_s']:.1f}x"
        print(f"| {name} | {b['steps_per_s']:,.0f} / {b['cpu_steps_per_s']:,.0f} "
              f"| {w['steps_per_s']:,.0f} / {w['cpu_steps_per_s']:,.0f} | {ratio} |")

print("\nWhere the time goes while learning, microseconds per environment step (wall clock):\n")
order = [("authors", "iqn"), ("eddy", "iqn"), ("authors", "dqn"), ("eddy", "dqn")]
print("| phase | " + " | ".join(f"{'authors' if s == 'authors' else 'eddy'} {a.upper()}" for s, a in order) + " |")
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

values, layers = floor()
print("\nThe IQN gradient step against its arithmetic floor:\n")
print(f"- one thread, burn flex, 1024 x 1024 x 1024 f32 multiply: {values['matmul_1024_gmacs']:.1f} G multiply-adds/s")
print(f"- multiply-adds per step: {values['step_macs_total']:,.0f} (target forward {values['step_macs_target_forward']:,.0f}, "
      f"online forward {values['step_macs_online_forward']:,.0f}, backward {values['step_macs_backward']:,.0f})")
print(f"- floor {values['floor_us']:.0f} us; measured step (update + sync to eddy-core) {values['step_us']:.0f} us "
      f"= {values['step_over_floor']:.2f}x the floor ({values['step_gmacs']:.1f} G multiply-adds/s)")
print("- the same multiply at each layer's shape (G multiply-adds/s): "
      + ", ".join(f"{n} {s} {r:.1f}" for n, s, r in layers))
