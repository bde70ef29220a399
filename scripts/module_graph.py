#!/usr/bin/env python3
"""Lists what each top-level module of src/ imports from the crate (every `crate::` path
outside comments and the tests) and exits 1 if a module reaches itself through them.

usage: scripts/module_graph.py [REPO]
"""
import re
import sys
from pathlib import Path

REPO = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
SRC = REPO / "src"


def module_of(path):
    """The top-level module a source file belongs to (None for lib.rs and main.rs)."""
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts in (["lib"], ["main"]):
        return None
    return parts[0]


def imports(path):
    """Top-level modules named by `crate::` paths in the file's non-test code."""
    code = path.read_text().split("#[cfg(test)]")[0]
    code = "\n".join(line for line in code.splitlines() if not line.strip().startswith("//"))
    names = set(re.findall(r"crate::([a-z_]+)", code))
    for group in re.findall(r"crate::\{([^}]*)\}", code):
        names |= set(re.findall(r"(?:^|[,\s])([a-z_]+)", group))
    return names


def main():
    graph = {}
    for path in sorted(SRC.rglob("*.rs")):
        module = module_of(path)
        if module is not None:
            graph.setdefault(module, set()).update(imports(path))
    for module, names in graph.items():
        names &= set(graph)
        names.discard(module)

    def reachable(start):
        seen, stack = set(), [start]
        while stack:
            for other in graph[stack.pop()]:
                if other not in seen:
                    seen.add(other)
                    stack.append(other)
        return seen

    for module in sorted(graph):
        print(f"{module}: {', '.join(sorted(graph[module])) or '-'}")
    cycle = [module for module in sorted(graph) if module in reachable(module)]
    print("modules in a cycle:", ", ".join(cycle) or "none")
    sys.exit(1 if cycle else 0)


if __name__ == "__main__":
    main()
