"""The package's import graph: no cycles (imports inside functions count too), and the
lower floors (robot, task space, trajectories) never import the upper ones."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "stack"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module → the package's modules it imports anywhere in its body."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {m: set() for m in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = name.split(".") if is_package else name.split(".")[:-1]
                    parts = parts[: len(parts) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                # `from X import m` depends on module X.m where m is one, else on X
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in modules:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, on_stack, stack, found = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_walker_sees_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    graph = import_graph()
    assert "stack.controllers.registry" in graph["stack.controllers"]
    assert "stack.robot" in graph["stack.controllers.base"]
    # a function-level import is an edge too (the CLI imports the plots lazily)
    assert any("stack.plots" in targets for targets in graph.values())


def test_no_import_cycles_in_stack():
    assert cycles(import_graph()) == []


LOWER = ("stack.robot", "stack.catalogue", "stack.task_space", "stack.kinematics",
         "stack.trajectories", "stack.reference")
UPPER = ("stack.controllers", "stack.sim", "stack.viz", "stack.cli", "stack.sweep",
         "stack.scenario", "stack.presets", "stack.bench", "stack.batch")


@pytest.mark.parametrize("lower", LOWER)
def test_lower_floors_do_not_import_upper_ones(lower):
    graph = import_graph()
    for module, targets in graph.items():
        if module == lower or module.startswith(lower + "."):
            upward = sorted(t for t in targets if t.startswith(UPPER))
            assert not upward, f"{module} imports {upward}"
