#!/usr/bin/env python3
"""Checks the layers of src/: lists what each module imports from the crate (every
`crate::` path outside comments and the tests), and exits 1 if

- a layer (a folder of src/, or cli.rs) imports one that is not below it in LAYERS, or
- a module (a file or folder inside a layer, such as physics::kernel or schemes::isph)
  reaches itself through its imports.

usage: scripts/module_graph.py [REPO]
"""
import re
import sys
from pathlib import Path

REPO = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
SRC = REPO / "src"

# Bottom first: a layer may import only the layers before it.
LAYERS = ["physics", "petsc", "parallel", "boundary", "schemes", "case", "io", "run", "cli"]


def module_of(path):
    """(layer, module) of a source file, e.g. ("physics", "physics::kernel"); None for
    lib.rs and main.rs."""
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts in (["lib"], ["main"]):
        return None
    if len(parts) == 1 or parts[1] == "mod":
        return parts[0], parts[0]
    return parts[0], f"{parts[0]}::{parts[1]}"


def imports(path):
    """Modules named by `crate::` paths in the file's non-test code, as layer::module
    (or the layer alone when the path names nothing inside it)."""
    code = path.read_text().split("#[cfg(test)]")[0]
    code = "\n".join(line for line in code.splitlines() if not line.strip().startswith("//"))
    names = set()
    for layer, rest in re.findall(r"crate::([a-z_]+)((?:::[a-z_]+)?)", code):
        names.add(f"{layer}{rest}")
    for layer, group in re.findall(r"crate::([a-z_]+)::\{([^}]*)\}", code):
        for inner in re.findall(r"(?:^|[,\s{])([a-z_]+)(?=::|\s*[,}]|$)", group):
            names.add(f"{layer}::{inner}")
    for group in re.findall(r"crate::\{([^}]*)\}", code):
        names |= set(re.findall(r"(?:^|[,\s])([a-z_]+)", group))
    return names


def main():
    graph, layers = {}, {}
    for path in sorted(SRC.rglob("*.rs")):
        found = module_of(path)
        if found is None:
            continue
        layer, module = found
        layers.setdefault(layer, set())
        graph.setdefault(module, set())
        for name in imports(path):
            target_layer = name.split("::")[0]
            layers[layer].add(target_layer)
            graph[module].add(name)
    modules = set(graph)
    for module, names in graph.items():
        # A path into a module that is a file of its layer, or the layer itself.
        resolved = set()
        for name in names:
            parts = name.split("::")
            if name in modules:
                resolved.add(name)
            elif parts[0] in modules:
                resolved.add(parts[0])
        resolved.discard(module)
        graph[module] = resolved

    failures = []
    for layer in sorted(layers):
        below = set(LAYERS[: LAYERS.index(layer)]) if layer in LAYERS else set()
        if layer not in LAYERS:
            failures.append(f"{layer}: not a layer of scripts/module_graph.py's LAYERS")
        above = sorted(layers[layer] - below - {layer})
        print(f"{layer}: {', '.join(sorted(layers[layer] - {layer})) or '-'}")
        if above:
            failures.append(f"{layer} imports {', '.join(above)}, not below it")

    def reachable(start):
        seen, stack = set(), [start]
        while stack:
            for other in graph.get(stack.pop(), ()):
                if other not in seen:
                    seen.add(other)
                    stack.append(other)
        return seen

    cycle = [module for module in sorted(graph) if module in reachable(module)]
    print("modules in a cycle:", ", ".join(cycle) or "none")
    for failure in failures:
        print("error:", failure)
    sys.exit(1 if cycle or failures else 0)


if __name__ == "__main__":
    main()
