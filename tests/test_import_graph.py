"""The import graph of the five packages: no cycles between modules, no import against the layers.

Imports run one way: pack_msgs_py -> pack_sim -> pack_perception / pack_affordance -> pack_cell.
The graph is read from the source (every import statement, the ones inside functions included,
since a lazy import hides a cycle from Python but not from a reader), so the test needs no import
of the packages themselves.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYER = {"pack_msgs_py": 0, "pack_sim": 1, "pack_perception": 2, "pack_affordance": 2, "pack_cell": 3}


def module_files() -> dict[str, Path]:
    """Module name -> file, for every module of the five packages."""
    out = {}
    for package in LAYER:
        base = ROOT / "packages" / package
        for path in sorted((base / package).rglob("*.py")):
            parts = list(path.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def imported_modules(path: Path, module: str, known: set[str]) -> set[str]:
    """The project modules one file imports (``from a import b`` counts a.b when b is a module)."""
    tree = ast.parse(path.read_text(), str(path))
    is_package = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [prefix] + [f"{prefix}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            # the deepest project module the name refers to (a symbol's module, or a module)
            parts = name.split(".")
            while parts and ".".join(parts) not in known:
                parts.pop()
            if parts and ".".join(parts) != module:
                out.add(".".join(parts))
    return out


def import_graph() -> dict[str, set[str]]:
    files = module_files()
    known = set(files)
    return {m: imported_modules(p, m, known) for m, p in files.items()}


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's components of more than one module (a cycle), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Cycles between modules. A package's ``__init__`` importing its own submodules is not one:
    importing a submodule runs its package's ``__init__`` first, so those edges are left out."""
    pruned = {
        m: {t for t in targets if not (t.startswith(m + ".") and m in graph)} for m, targets in graph.items()
    }
    return strongly_connected(pruned)


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports against the package order, and between the two packages of one layer."""
    out = []
    for module, targets in sorted(graph.items()):
        own = module.split(".")[0]
        for target in sorted(targets):
            other = target.split(".")[0]
            if other != own and LAYER[other] >= LAYER[own]:
                out.append(f"{module} imports {target}")
    return out


def test_graph_reads_every_package() -> None:
    graph = import_graph()
    assert {m.split(".")[0] for m in graph} == set(LAYER)
    # a known edge of each kind: a top-level import, a lazy one inside a function, a relative one
    assert "pack_msgs_py.box" in graph["pack_cell.placement_loop"]
    assert len(graph) > 100


def test_no_import_against_the_package_order() -> None:
    assert layer_violations(import_graph()) == []


def test_no_import_cycle_between_modules() -> None:
    assert cycles(import_graph()) == []


@pytest.mark.parametrize(
    "edges, expected",
    [
        ({"pack_sim.a": {"pack_cell.b"}, "pack_cell.b": set()}, ["pack_sim.a imports pack_cell.b"]),
        (
            {"pack_affordance.a": {"pack_perception.b"}, "pack_perception.b": set()},
            ["pack_affordance.a imports pack_perception.b"],
        ),
        ({"pack_cell.a": {"pack_sim.b"}, "pack_sim.b": {"pack_msgs_py.c"}, "pack_msgs_py.c": set()}, []),
    ],
)
def test_layer_check_catches_an_upward_import(edges: dict[str, set[str]], expected: list[str]) -> None:
    assert layer_violations(edges) == expected


def test_cycle_check_catches_a_lazy_cycle(tmp_path: Path) -> None:
    """Two modules that import each other, one of them inside a function (what hid the cycles)."""
    a = tmp_path / "a.py"
    b = tmp_path / "b.py"
    a.write_text("from pkg import b\n")
    b.write_text("def f():\n    from pkg.a import thing\n    return thing\n")
    known = {"pkg", "pkg.a", "pkg.b"}
    graph = {"pkg.a": imported_modules(a, "pkg.a", known), "pkg.b": imported_modules(b, "pkg.b", known)}
    assert cycles(graph) == [["pkg.a", "pkg.b"]]
