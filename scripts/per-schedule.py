#!/usr/bin/env python3
"""Success per schedule (vessel count) pooled over several `eddy-sim eval --json` files of
multi-vessel scenarios: for each planner, successes / episodes at each vessel count (the
episode's `success`: every vessel reached its goal) and over all, as a Markdown table.

    scripts/per-schedule.py EVAL.json [EVAL.json ...]

Each file is the `--json` output of `eddy-sim eval --scenarios FILE --planner ...` on a
multi-vessel scenario file; planners are matched across files by their spec string.
"""
import argparse
import json
import sys
from collections import defaultdict


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", help="eddy-sim eval --json outputs")
    args = parser.parse_args()
    table: dict = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for path in args.files:
        try:
            with open(path) as f:
                episodes = json.load(f)["episodes"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"error: {path}: not an eddy-sim eval --json output ({e})", file=sys.stderr)
            return 1
        for i, e in enumerate(episodes):
            # eddy-sim's own verdict (`success`: every vessel at its goal), not re-derived here.
            try:
                planner, vessels, success = e["planner"], e["vessels"], e["success"]
            except (KeyError, TypeError):
                print(f"error: {path}: episode {i} lacks planner, vessels[] or success", file=sys.stderr)
                return 1
            if not vessels:
                print(f"error: {path}: episode {i} has no vessels (a single-vessel run?)", file=sys.stderr)
                return 1
            cell = table[planner][len(vessels)]
            cell[0] += bool(success)
            cell[1] += 1
    counts = sorted({n for t in table.values() for n in t})
    print("| planner | " + " | ".join(f"{n} vessels" for n in counts) + " | pooled |")
    print("|---|" + "---:|" * (len(counts) + 1))
    for planner, t in table.items():
        wins = sum(c[0] for c in t.values())
        total = sum(c[1] for c in t.values())
        cells = " | ".join(f"{t[n][0]}/{t[n][1]}" if n in t else "-" for n in counts)
        print(f"| `{planner}` | {cells} | {wins}/{total} = {wins / total:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
