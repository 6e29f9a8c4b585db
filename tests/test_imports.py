"""The import rules of docs/architecture.md, read from the source (an AST walk, nothing is
imported):

* no import cycle among the modules of firmware_model, codegen and hil, counting module-level
  and function-level imports alike;
* no upward import: each package imports only the packages below it (``LAYERS``);
* a function-level import of a project module says why it is late: a comment containing
  ``lazy`` on its line or the line above (a heavy optional dependency: matplotlib, dask,
  cvxpy, blark, the process pool), except in ``hil.cli``, whose subcommand modules import
  their work when they run so that ``tmv-ftc --help`` and bad input stay fast (one rule,
  written in ``hil/cli/__init__.py``).

Run by hand: ``python tests/test_imports.py`` prints the modules, the arrows and any
violation (exit status 1 on one).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("firmware_model", "codegen", "hil")

#: package -> the packages it may import (besides itself); the picture is in
#: docs/architecture.md, "What may import what"
LAYERS = {
    "firmware_model": set(),
    "codegen": {"firmware_model"},
    "hil.sim": {"firmware_model", "codegen"},
    "hil.can": {"firmware_model", "codegen", "hil.sim"},
    "hil.campaign": {"firmware_model", "codegen", "hil.sim", "hil.can"},
    "hil.report": {"firmware_model", "codegen", "hil.sim", "hil.can", "hil.campaign"},
    "hil.cli": {"firmware_model", "codegen", "hil.sim", "hil.can", "hil.campaign",
                "hil.report"},
    "hil": set(),
}


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def _resolve(name: str, mods) -> str | None:
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def imports(mods) -> list[tuple[str, str, int, bool, Path]]:
    """(importer, imported module, line, inside a function or class, file) for every import
    of a project module."""
    edges = []
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package[:len(package) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base
                           for a in node.names]
            for t in targets:
                r = _resolve(t, mods)
                if r is not None and r != mod:
                    edges.append((mod, r, node.lineno, node.col_offset > 0, path))
    return edges


def layer(mod: str) -> str:
    parts = mod.split(".")
    if parts[0] == "hil" and len(parts) > 1:
        return "hil." + parts[1] if f"hil.{parts[1]}" in LAYERS else "hil"
    return parts[0]


def cycles(mods, edges) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    graph = {m: sorted({b for a, b, *_ in edges if a == m}) for m in mods}
    index, low, stack, on, out, count = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = count[0]
        count[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    for v in graph:
        if v not in index:
            visit(v)
    return out


def upward(edges) -> list[str]:
    bad = []
    for a, b, line, _, path in edges:
        la, lb = layer(a), layer(b)
        if la != lb and lb not in LAYERS[la]:
            bad.append(f"{path.relative_to(ROOT)}:{line}: {a} ({la}) imports {b} ({lb})")
    return bad


def unexplained_late(edges) -> list[str]:
    bad = []
    lines: dict[Path, list[str]] = {}
    for a, b, line, late, path in edges:
        if not late or layer(a) == "hil.cli":
            continue
        text = lines.setdefault(path, path.read_text(encoding="utf-8").splitlines())
        here = text[line - 1] + (text[line - 2] if line > 1 else "")
        if "lazy" not in here:
            bad.append(f"{path.relative_to(ROOT)}:{line}: {a} imports {b} inside a function "
                       f"without a 'lazy' comment")
    return bad


MODS = modules()
EDGES = imports(MODS)


def test_the_walk_sees_the_project():
    # the walk must find the packages and their arrows, or the checks below prove nothing
    assert {"hil.cli", "hil.sim.plant", "firmware_model.fixed.ir", "codegen.emitter"} <= set(MODS)
    assert ("hil.sim.runner", "hil.sim.plants") in {(a, b) for a, b, *_ in EDGES}
    assert layer("hil.campaign.run") == "hil.campaign" and layer("hil") == "hil"


def test_no_import_cycle():
    assert cycles(MODS, EDGES) == []


def test_a_cycle_is_found():
    fake = [("a.x", "a.y", 1, True, ROOT), ("a.y", "a.x", 1, False, ROOT)]
    assert cycles({"a.x": ROOT, "a.y": ROOT}, fake) == [["a.x", "a.y"]]


def test_no_upward_import():
    assert upward(EDGES) == []
    fake = [("hil.sim.plant", "hil.cli.common", 3, False, ROOT / "hil/sim/plant.py")]
    assert upward(fake)  # the rule can fail


def test_function_level_imports_say_why():
    assert unexplained_late(EDGES) == []


def main() -> int:
    layers = sorted({layer(m) for m in MODS})
    print(f"{len(MODS)} modules in {', '.join(layers)}; {len(EDGES)} import arrows "
          f"({sum(e[3] for e in EDGES)} inside functions)")
    found = cycles(MODS, EDGES)
    bad = upward(EDGES)
    late = unexplained_late(EDGES)
    print(f"cycles: {len(found)}")
    for c in found:
        print("  " + " <-> ".join(c))
    print(f"upward imports: {len(bad)}")
    for b in bad:
        print("  " + b)
    print(f"function-level imports without a reason: {len(late)}")
    for b in late:
        print("  " + b)
    return 1 if found or bad or late else 0


if __name__ == "__main__":
    sys.exit(main())
