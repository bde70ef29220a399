#!/usr/bin/env python3
"""Lists the longest functions of src/ (outside the tests) and exits 1 if one is longer
than LIMIT lines, from its `fn` line to its closing brace: each step on one screen.

usage: scripts/function_lengths.py [--limit N] [--top K] [REPO]
"""
import argparse
import re
from pathlib import Path

FN = re.compile(r"^\s*(?:pub(?:\([a-z]+\))?\s+)?(?:const\s+)?(?:unsafe\s+)?(?:extern\s+\"C\"\s+)?fn\s+([A-Za-z_][A-Za-z0-9_]*)")


def code_of(line):
    """The line without its string and char literals and its comment, for brace counting."""
    line = re.sub(r'"(?:[^"\\]|\\.)*"', '""', line)
    line = re.sub(r"'(?:[^'\\]|\\.)'", "''", line)
    return line.split("//", 1)[0]


def functions(path):
    """(name, first line, lines) of every function outside the file's tests."""
    lines = path.read_text().splitlines()
    if "#[cfg(test)]" in lines:
        lines = lines[: lines.index("#[cfg(test)]")]
    found = []
    i = 0
    while i < len(lines):
        match = FN.match(lines[i])
        if not match:
            i += 1
            continue
        depth, opened, j = 0, False, i
        while j < len(lines):
            code = code_of(lines[j])
            if not opened and ";" in code and "{" not in code:
                break  # a declaration without a body (a trait's)
            depth += code.count("{") - code.count("}")
            opened = opened or "{" in code
            if opened and depth <= 0:
                found.append((match.group(1), i + 1, j - i + 1))
                break
            j += 1
        i += 1
    return found


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("repo", nargs="?", default=Path(__file__).resolve().parent.parent, type=Path)
    parser.add_argument("--limit", type=int, default=120)
    parser.add_argument("--top", type=int, default=5)
    args = parser.parse_args()
    src = args.repo / "src"
    every = []
    for path in sorted(src.rglob("*.rs")):
        if path.name == "petsc_bindings.rs":
            continue
        for name, line, length in functions(path):
            every.append((length, f"{path.relative_to(args.repo)}:{line}", name))
    every.sort(reverse=True)
    for length, place, name in every[: args.top]:
        print(f"{length:4d} lines  {name}  ({place})")
    long = [entry for entry in every if entry[0] > args.limit]
    for length, place, name in long:
        print(f"error: {name} ({place}) has {length} lines, more than {args.limit}")
    raise SystemExit(1 if long else 0)


if __name__ == "__main__":
    main()
