#!/usr/bin/env python3
"""The house rules of eddy's import graph (ARCHITECTURE.md, "Who may import whom"), checked.

1. Crates: every eddy crate's dependencies (normal and build; dev-dependencies for eddy-tests)
   are on a strictly lower floor of FLOORS. A crate that lives inside another crate's folder
   (a fuzzer, say) depends on that crate and on nothing that crate may not depend on.
2. Files: inside every crate, the files' `use` / path imports (`crate::a::b`, `super::x`,
   `self::y`) form no circle (test modules, `#[cfg(test)] mod ... { }`, left out).

Reads every Cargo.toml git tracks and every .rs file under a crate's src/. Exits 1 with one
line per broken rule; prints a one-line summary otherwise. Run by .ci/run.
  usage: scripts/check-layers.py [--repo DIR]
"""

import argparse
import pathlib
import re
import subprocess
import sys
import tomllib

# Floor of each crate: a crate may depend only on crates of a lower floor.
FLOORS = {
    "eddy-core": 0,
    "eddy-jobs": 0,
    "eddy-link": 1,
    "eddy-capi": 1,
    "eddy-mav": 2,
    "eddy-sim": 2,
    "eddy-hil": 3,
    "eddy-plot": 3,
    "eddy-ros": 3,
    "eddy-firmware": 3,
    "eddy-trainer": 4,
    "eddy-sim-cli": 5,
    "eddy-python": 5,
    "eddy-tests": 6,
    "eddy-core-nopanic": 6,
    "eddy-card-measure": 6,
    "eddy-card-measure-m4": 6,
    "eddy-core-fuzz": 6,
    "eddy-link-fuzz": 6,
    "eddy-mav-fuzz": 6,
    "eddy-sim-fuzz": 6,
    "eddy-ros-fuzz": 6,
}


def eddy_deps(manifest, sections):
    return sorted({k for s in sections for k in manifest.get(s, {}) if k.startswith("eddy")})


def check_crates(repo, problems):
    manifests = subprocess.run(
        ["git", "-C", str(repo), "ls-files", "*Cargo.toml"], check=True, capture_output=True, text=True
    ).stdout.split()
    crates = {}
    for rel in manifests:
        data = tomllib.loads((repo / rel).read_text())
        name = data.get("package", {}).get("name")
        if name is None:
            continue
        if name not in FLOORS:
            problems.append(f"{rel}: crate {name} has no floor in scripts/check-layers.py FLOORS")
            continue
        sections = ["dependencies", "build-dependencies"] + (["dev-dependencies"] if name == "eddy-tests" else [])
        crates[name] = (pathlib.PurePosixPath(rel).parent, eddy_deps(data, sections))
    for name, (folder, deps) in crates.items():
        for dep in deps:
            if dep not in FLOORS:
                problems.append(f"{name} depends on {dep}, which has no floor")
            elif FLOORS[dep] >= FLOORS[name]:
                problems.append(f"{name} (floor {FLOORS[name]}) depends on {dep} (floor {FLOORS[dep]}): an arrow up")
        # A crate inside another crate's folder stays within what that crate may use.
        for other, (other_folder, other_deps) in crates.items():
            if other != name and str(other_folder) != "." and folder.is_relative_to(other_folder):
                allowed = set(other_deps) | {other}
                for dep in deps:
                    if dep not in allowed:
                        problems.append(
                            f"{name} lives in {other_folder}/ ({other}) but depends on {dep}, which {other} does not"
                        )
    return crates


USE = re.compile(r"\buse\s+([^;]+);", re.S)
PATH = re.compile(r"\b(crate|super|self)((?:::[A-Za-z_][A-Za-z0-9_]*)+)")


def module_files(src):
    """{module path tuple: file} for every .rs file under src (lib.rs / main.rs = ())."""
    files = {}
    for path in src.rglob("*.rs"):
        rel = path.relative_to(src).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] in ("mod", "lib", "main"):
            parts = parts[:-1]
        files[tuple(parts)] = path
    return files


def resolve(files, module, head, rest):
    """The file that `head::rest` (head: crate/super/self) names from `module`."""
    if head == "crate":
        base = []
    elif head == "super":
        base = list(module[:-1])
    else:
        base = list(module)
    parts = base + rest
    while parts and tuple(parts) not in files:
        parts.pop()
    return files.get(tuple(parts))


def expand(tree):
    """`a::{b, c::{d}}` -> [[a, b], [a, c, d]] (names only; `self`, globs and aliases dropped)."""
    tree = re.sub(r"\s+as\s+\w+", "", tree).replace(" ", "").replace("\n", "")
    out = []

    def walk(prefix, text):
        depth, start, items = 0, 0, []
        for i, ch in enumerate(text):
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            elif ch == "," and depth == 0:
                items.append(text[start:i])
                start = i + 1
        items.append(text[start:])
        for item in filter(None, items):
            if "{" in item:
                head, inner = item.split("{", 1)
                walk(prefix + [p for p in head.split("::") if p], inner[:-1])
            else:
                out.append(prefix + [p for p in item.split("::") if p and p not in ("self", "*")])

    walk([], tree)
    return out


def check_files(repo, crates, problems):
    circles = 0
    for name, (folder, _) in sorted(crates.items()):
        src = repo / folder / "src"
        if not src.is_dir():
            continue
        files = module_files(src)
        module_of = {f: m for m, f in files.items()}
        edges = {f: set() for f in files.values()}
        for path, module in module_of.items():
            text = strip_tests(re.sub(r"//[^\n]*", "", path.read_text()))
            paths = []
            for tree in USE.findall(text):
                for p in expand(tree):
                    if p and p[0] in ("crate", "super", "self"):
                        paths.append(p)
            for head, rest in PATH.findall(text):
                paths.append([head] + rest.strip(":").split("::"))
            for p in paths:
                head, rest, mod = p[0], p[1:], module
                while rest and rest[0] == "super":  # super::super::x
                    mod, rest = mod[:-1], rest[1:]
                target = resolve(files, mod, head, rest)
                if target is not None and target != path:
                    edges[path].add(target)
        for cycle in strongly_connected(edges):
            circles += 1
            names = ", ".join(sorted(str(f.relative_to(repo)) for f in cycle))
            problems.append(f"{name}: files import each other in a circle: {names}")
    return circles


def strip_tests(text):
    """The text without its `#[cfg(test)]` items (a test module may use anything)."""
    out, i = [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", text):
        if m.start() < i:
            continue
        out.append(text[i : m.start()])
        depth, j = 1, m.end()
        while j < len(text) and depth:
            depth += {"{": 1, "}": -1}.get(text[j], 0)
            j += 1
        i = j
    out.append(text[i:])
    return "".join(out)


def strongly_connected(edges):
    """Tarjan's algorithm: the components of more than one file."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    sys.setrecursionlimit(10000)
    for v in edges:
        if v not in index:
            visit(v)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", type=pathlib.Path, default=pathlib.Path(__file__).resolve().parent.parent)
    repo = parser.parse_args().repo.resolve()
    problems = []
    crates = check_crates(repo, problems)
    check_files(repo, crates, problems)
    for p in problems:
        print(f"check-layers: {p}")
    if problems:
        sys.exit(1)
    print(f"check-layers: {len(crates)} crates, every dependency one floor down or more, no file circle in any crate")


if __name__ == "__main__":
    main()
