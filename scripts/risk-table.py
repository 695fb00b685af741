#!/usr/bin/env python3
"""The risk-measure tables of RESULTS.md from the JSON files scripts/risk-table.sh writes.

    python3 scripts/risk-table.py DIR [--results RESULTS.md]

DIR holds one `eddy-sim eval --json` file per network, scenario set, test case and mode:
`{net}-{set}-{case}-{mode}.json` with set `val` (the validation scenarios, seed 101) or
`test` (the paper's, seed 15). Prints the Markdown; with --results, replaces what lies
between the markers `<!-- risk-table:begin -->` and `<!-- risk-table:end -->` of that file.

Statistics (standard library only): success, out of bounds and collision rates with Wilson
95 % intervals; time and energy over successful episodes, mean with a normal 95 % interval
(1.96 standard errors). The rule is chosen on validation only: the highest mean success over
the validation cells (both test cases, compat and strict) of the network, ties broken by the
lower mean out-of-bounds rate. Differences against the paper's rule (adaptive CVaR,
`cvar:0..1`) on the same scenarios are tested with McNemar's exact test on the paired
outcomes (success or not), pooled over the cells.
"""
import glob
import json
import math
import os
import re
import sys

Z = 1.959963984540054
REFERENCE = "cvar:0..1"  # the paper's adaptive rule (phi = d / 10)
NETS = {"authors": "the authors' network (iqn_seed3)", "ours": "our network (weights/iqn.eddy)"}
CASES = ["tc1", "tc2"]
MODES = ["compat", "strict"]


def wilson(k, n):
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + Z * Z / n
    c = (p + Z * Z / (2 * n)) / d
    h = Z * math.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def mean_ci(xs):
    if not xs:
        return (float("nan"), float("nan"))
    m = sum(xs) / len(xs)
    if len(xs) < 2:
        return (m, float("nan"))
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))
    return (m, Z * sd / math.sqrt(len(xs)))


def mcnemar(b, c):
    """Two-sided exact McNemar p-value for b and c discordant pairs."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    # Exact integers: 2.0**n overflows a float from n = 1024 on.
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / (1 << n))


def rule_of(planner):
    m = re.search(r"risk=([^,]+)", planner)
    return m.group(1) if m else planner


def load(directory):
    """{(net, set, case, mode): {rule: {scenario: episode}}}"""
    cells = {}
    for path in sorted(glob.glob(os.path.join(directory, "*-*-*-*.json"))):
        net, split, case, mode = os.path.basename(path)[: -len(".json")].split("-")
        with open(path) as f:
            doc = json.load(f)
        cell = cells.setdefault((net, split, case, mode), {})
        for e in doc["episodes"]:
            cell.setdefault(rule_of(e["planner"]), {})[e["scenario"]] = e
    return cells


def stats(episodes):
    eps = list(episodes.values())
    n = len(eps)
    count = lambda o: sum(1 for e in eps if e["outcome"] == o)
    wins = [e for e in eps if e["outcome"] == "goal"]
    return {
        "n": n,
        "success": (count("goal") / n, wilson(count("goal"), n)),
        "oob": (count("out_of_bounds") / n, wilson(count("out_of_bounds"), n)),
        "collision": (count("collision") / n, wilson(count("collision"), n)),
        "time": mean_ci([e["time"] for e in wins]),
        "energy": mean_ci([e["energy"] for e in wins]),
    }


def paired(a, b):
    """Discordant pairs (a succeeds and b not, b succeeds and a not) over shared scenarios."""
    x = y = 0
    for s, ea in a.items():
        eb = b.get(s)
        if eb is None:
            continue
        wa, wb = ea["outcome"] == "goal", eb["outcome"] == "goal"
        x += wa and not wb
        y += wb and not wa
    return x, y


def rate(v):
    p, (lo, hi) = v
    return "%.3f (%.3f-%.3f)" % (p, lo, hi)


def mean(v):
    m, h = v
    if math.isnan(m):
        return "-"
    return "%.2f +- %.2f" % (m, h) if not math.isnan(h) else "%.2f" % m


def rules_in_order(cells):
    seen = []
    for cell in cells.values():
        for r in cell:
            if r not in seen:
                seen.append(r)
    return seen


def choose(cells, net, rules):
    """Mean validation success (and out of bounds) of each rule over the network's cells."""
    scores = []
    for r in rules:
        s = [stats(cells[(net, "val", c, m)][r]) for c in CASES for m in MODES if (net, "val", c, m) in cells]
        if not s:
            continue
        succ = sum(x["success"][0] for x in s) / len(s)
        oob = sum(x["oob"][0] for x in s) / len(s)
        scores.append((succ, -oob, r))
    scores.sort(reverse=True)
    return scores


def pooled_vs_reference(cells, net, split, rule):
    b = c = 0
    for case in CASES:
        for mode in MODES:
            cell = cells.get((net, split, case, mode))
            if cell and rule in cell and REFERENCE in cell:
                x, y = paired(cell[rule], cell[REFERENCE])
                b, c = b + x, c + y
    return b, c, mcnemar(b, c)


def markdown(cells):
    rules = rules_in_order(cells)
    out = []
    nets = [n for n in NETS if any(k[0] == n for k in cells)]
    out.append("#### Choosing the rule on validation (paper stream at seed 101, 500 + 500 scenarios)\n")
    out.append(
        "Mean success over the four validation cells (TC1, TC2; compat, strict), and the pooled paired "
        "comparison with the paper's adaptive CVaR (`%s`): scenarios where only the rule succeeds / only "
        "the paper's does, McNemar's exact p.\n" % REFERENCE
    )
    chosen = {}
    for net in nets:
        scores = choose(cells, net, rules)
        if not scores:
            continue
        out.append("%s:\n" % NETS[net].capitalize())
        out.append("| rank | rule | mean success | mean out of bounds | only rule / only paper's | p |")
        out.append("|---:|---|---:|---:|---|---:|")
        for i, (succ, noob, r) in enumerate(scores, 1):
            b, c, p = pooled_vs_reference(cells, net, "val", r)
            out.append("| %d | `%s` | %.3f | %.3f | %d / %d | %s |" % (i, r, succ, -noob, b, c, "-" if r == REFERENCE else "%.3g" % p))
        chosen[net] = scores[0][2]
        out.append("")
    m = max(1, len(rules) - 1)  # comparisons with the paper's rule
    for net, r in chosen.items():
        b, c, p = pooled_vs_reference(cells, net, "val", r)
        if r == REFERENCE:
            out.append("- %s: best on validation is the paper's rule `%s`." % (NETS[net], r))
            continue
        verdict = "beyond noise" if min(1.0, p * m) < 0.05 else "within noise"
        out.append("- %s: best on validation `%s`; against `%s`: %d / %d discordant, p = %.3g, %.3g after "
                   "Bonferroni over the %d rules compared: %s." % (NETS[net], r, REFERENCE, b, c, p, min(1.0, p * m), m,
                                                                   verdict))
    # The recommendation: over both networks' validation cells, the best rule if it beats the
    # paper's beyond noise (Bonferroni-corrected McNemar, pooled), else the paper's rule.
    pooled = []
    for r in rules:
        s_all = [stats(cells[k][r]) for k in cells if k[1] == "val" and r in cells[k]]
        if s_all:
            pooled.append((sum(x["success"][0] for x in s_all) / len(s_all),
                           -sum(x["oob"][0] for x in s_all) / len(s_all), r))
    pooled.sort(reverse=True)
    if pooled:
        best = pooled[0][2]
        b = c = 0
        for net in nets:
            x, y, _ = pooled_vs_reference(cells, net, "val", best)
            b, c = b + x, c + y
        p = mcnemar(b, c)
        ref_score = next((x[0] for x in pooled if x[2] == REFERENCE), float("nan"))
        if best != REFERENCE and min(1.0, p * m) < 0.05:
            out.append("- **Recommended: `%s`**: best mean validation success over both networks (%.3f against %.3f "
                       "for `%s`), %d / %d discordant, Bonferroni-corrected p = %.3g." % (best, pooled[0][0], ref_score,
                                                                                       REFERENCE, b, c, min(1.0, p * m)))
        else:
            out.append("- **Recommended: `%s`** (the paper's rule, eddy's default): the best on validation over both "
                       "networks, `%s` (%.3f against %.3f), is not better beyond noise (%d / %d discordant, p = %.3g, "
                       "Bonferroni-corrected %.3g); the paper's rule is bit for bit the paper's and needs no "
                       "distortion step." % (REFERENCE, best, pooled[0][0], ref_score, b, c, p, min(1.0, p * m)))
    out.append("")
    out.append("#### The paper's scenarios (seed 15, the test set), reported once for information\n")
    for net in nets:
        for mode in MODES:
            for case in CASES:
                cell = cells.get((net, "test", case, mode))
                if not cell:
                    continue
                out.append("%s, %s, %s mode (%d scenarios):\n" % (NETS[net].capitalize(), case.upper(), mode,
                                                                   stats(next(iter(cell.values())))["n"]))
                out.append("| rule | success (95% CI) | out of bounds | collision | time (s) | energy |")
                out.append("|---|---|---|---|---|---|")
                for r in rules:
                    if r not in cell:
                        continue
                    s = stats(cell[r])
                    mark = " **(chosen)**" if chosen.get(net) == r else ""
                    out.append("| `%s`%s | %s | %s | %s | %s | %s |" % (r, mark, rate(s["success"]), rate(s["oob"]),
                                                                    rate(s["collision"]), mean(s["time"]), mean(s["energy"])))
                out.append("")
        if net in chosen:
            b, c, p = pooled_vs_reference(cells, net, "test", chosen[net])
            out.append("Test set, %s: `%s` against `%s`, pooled over both cases and modes: %d / %d discordant, "
                       "McNemar p = %.3g.\n" % (NETS[net], chosen[net], REFERENCE, b, c, p))
    return "\n".join(out)


def main(argv):
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    cells = load(argv[1])
    if not cells:
        print("no {net}-{set}-{case}-{mode}.json files in %s" % argv[1], file=sys.stderr)
        return 1
    text = markdown(cells)
    print(text)
    if len(argv) == 4 and argv[2] == "--results":
        path = argv[3]
        with open(path) as f:
            doc = f.read()
        begin, end = "<!-- risk-table:begin -->", "<!-- risk-table:end -->"
        if begin not in doc or end not in doc:
            print("%s has no %s ... %s markers" % (path, begin, end), file=sys.stderr)
            return 1
        head, rest = doc.split(begin, 1)
        _, tail = rest.split(end, 1)
        with open(path, "w") as f:
            f.write(head + begin + "\n" + text + "\n" + end + tail)
        print("updated %s" % path, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
