"""No import circles in mavformation/ or sitl_shim/ (issue 28).

Every module is parsed with ``ast`` (nothing is imported), and every import of a module of
either package is an edge: at the top, inside a function, or under ``if TYPE_CHECKING:``
(a circle a type checker needs is still two modules that cannot be read one without the
other). ``from .pkg import name`` points at ``pkg.name`` when that is a module, else at
``pkg``. A circle is a strongly connected set of modules; the test names one path round it.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mavformation", "sitl_shim")

# Circles known and owned elsewhere. Each is to be fixed by whoever owns those modules,
# who then removes it here (test_known_cycles_still_exist says when). None is left: the
# last, runtime/controller <-> runtime/mapfeed, went when the map feed took a LiveMoment.
KNOWN_CYCLES: set[frozenset[str]] = set()


def module_files() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = f
    return out


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def imports_of(name: str, path: Path, modules: set[str]) -> set[str]:
    """The package modules that module ``name`` (file ``path``) imports, anywhere in it."""
    here = name if _is_package(path) else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")[: len(here.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
            found.update(subs)
            if len(subs) < len(node.names):
                found.add(target)
    resolved = set()
    for mod in found:  # `import a.b.c` of a name that is no module: its nearest module
        while mod and mod not in modules:
            mod = mod.rpartition(".")[0]
        if mod and mod != name:
            resolved.add(mod)
    return resolved


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    return {name: imports_of(name, path, set(files)) for name, path in files.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[set[str]]:
    """Tarjan's components with more than one module (no module imports itself here)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def one_cycle(graph: dict[str, set[str]], comp: set[str]) -> list[str]:
    """A path round the component, from its first module back to it."""
    start = min(comp)
    paths = {start: [start]}
    frontier = [start]
    while frontier:  # breadth first inside the component: the shortest way back to start
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & comp):
                if w == start:
                    return paths[v] + [start]
                if w not in paths:
                    paths[w] = paths[v] + [w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{sorted(comp)} is no cycle")


def test_the_graph_sees_the_packages():
    graph = import_graph()
    assert "mavformation.mission" in graph and "sitl_shim.world" in graph
    assert "mavformation.mission" in graph["mavformation.plan"]  # top-level, relative
    assert "mavformation.laws.formation" in graph["mavformation.plan"]  # `from .laws.formation import x`


def test_no_import_cycles():
    graph = import_graph()
    cycles = [c for c in strongly_connected(graph) if frozenset(c) not in KNOWN_CYCLES]
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(one_cycle(graph, c)) for c in cycles)


def test_known_cycles_still_exist():
    """A known circle that is gone is to be removed from KNOWN_CYCLES, so it cannot come back unseen."""
    found = {frozenset(c) for c in strongly_connected(import_graph())}
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"no longer a cycle, remove from KNOWN_CYCLES in {Path(__file__).name}: {gone}"
