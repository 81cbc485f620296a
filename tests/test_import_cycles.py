"""Import graph of pipeline/, stages/, benchmarks/ (module-level and function-level imports;
imports under `if TYPE_CHECKING:` never run and are left out) and its cycles between files
(strongly connected components of more than one file): there are none.

    python tests/test_import_cycles.py     # prints the graph's size and any cycle
"""
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PKGS = ("pipeline", "stages", "benchmarks")


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PKGS:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _runtime_nodes(tree):
    """Every node except those under `if TYPE_CHECKING:` (annotations only, never imported)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                todo.extend(child.orelse)
                continue
            todo.append(child)


def edges(mods: dict[str, Path]) -> dict[str, set[str]]:
    g = {m: set() for m in mods}
    for m, f in mods.items():
        is_pkg = f.name == "__init__.py"
        for node in _runtime_nodes(ast.parse(f.read_text(), str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = m.split(".") if is_pkg else m.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in mods else mod for a in node.names]
            for t in targets:
                while t and t not in mods:  # `import a.b.c` of a name: its module
                    t = t.rpartition(".")[0]
                if t and t != m:
                    g[m].add(t)
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    index, low, stack, on, out = {}, {}, [], set(), []
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_between_files():
    mods = modules()
    assert {"pipeline.stage", "pipeline.config", "stages.augment", "benchmarks.chaos"} <= set(mods)
    g = edges(mods)
    assert "pipeline.config" in g["pipeline.stage"]  # the graph sees imports
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]  # it finds one
    assert cycles(g) == []


if __name__ == "__main__":
    mods = modules()
    g = edges(mods)
    cyc = cycles(g)
    print(f"{len(mods)} files, {sum(len(v) for v in g.values())} import edges, {len(cyc)} cycle(s)")
    for c in cyc:
        print("  cycle:", " <-> ".join(c))
        for a in c:
            print("    ", a, "->", sorted(set(g[a]) & set(c)))
    sys.exit(1 if cyc else 0)
