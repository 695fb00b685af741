#!/usr/bin/env python3
"""Are two `eddy-sim eval` runs the same run? For restructurings that must change no result.

  usage: scripts/same-run.py BEFORE.txt AFTER.txt [BEFORE.json AFTER.json]

The text (what `eval` printed, e.g. the main job's `scripts/paper-tables.sh`) must be equal
byte for byte outside the rows of Table III, whose mean / median / p99 / max and over-budget
columns are host wall-clock decision times (no two runs share them, and a descheduled thread
can push one decision past the 20 ms budget); in Table III the planner and the decision count
must be equal. The JSON (`--json`) must be equal in
every value but `decision_ns` (the same wall-clock times), compared as parsed numbers and
strings, in order. Prints what it compared; exits 1 at the first difference, naming it.
"""

import json
import sys


def table_iii_row(line):
    """(planner, decisions) of a Table III row, else None."""
    cells = [c.strip() for c in line.strip().strip("|").split("|")]
    if len(cells) == 7:
        try:
            int(cells[1]), float(cells[2]), int(cells[6])
        except ValueError:
            return None
        return (cells[0], cells[1])
    return None


def compare_text(a_path, b_path):
    a, b = open(a_path).read().splitlines(), open(b_path).read().splitlines()
    if len(a) != len(b):
        sys.exit(f"same-run: {a_path} has {len(a)} lines, {b_path} {len(b)}")
    in_iii, timed, equal = False, 0, 0
    for n, (x, y) in enumerate(zip(a, b), 1):
        if x.startswith("### "):
            in_iii = x.startswith("### Table III: decision time")
        if in_iii and table_iii_row(x) is not None:
            if table_iii_row(x) != table_iii_row(y):
                sys.exit(f"same-run: line {n} (Table III) differs beyond the wall-clock times:\n  {x}\n  {y}")
            timed += 1
        elif x != y:
            sys.exit(f"same-run: line {n} differs:\n  {x}\n  {y}")
        else:
            equal += 1
    print(f"same-run: text: {equal} lines equal byte for byte, {timed} Table III rows equal but for the wall-clock times")


def walk(a, b, path, counts):
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            sys.exit(f"same-run: {path}: keys {list(a)} against {list(b)}")
        for k in a:
            if k == "decision_ns":
                counts["skipped"] += 1
                continue
            walk(a[k], b[k], f"{path}.{k}", counts)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            sys.exit(f"same-run: {path}: {len(a)} items against {len(b)}")
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", counts)
    else:
        if type(a) is not type(b) or a != b:
            sys.exit(f"same-run: {path}: {a!r} against {b!r}")
        counts["values"] += 1


def compare_json(a_path, b_path):
    counts = {"values": 0, "skipped": 0}
    walk(json.load(open(a_path)), json.load(open(b_path)), "$", counts)
    print(f"same-run: JSON: {counts['values']} values equal, {counts['skipped']} decision_ns objects not compared")


def main():
    if len(sys.argv) not in (3, 5):
        sys.exit(__doc__)
    compare_text(sys.argv[1], sys.argv[2])
    if len(sys.argv) == 5:
        compare_json(sys.argv[3], sys.argv[4])


if __name__ == "__main__":
    main()
