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
    assert "stack.model.robot" in graph["stack.controllers.base"]
    # a function-level import is an edge too (the CLI imports the plots lazily)
    assert any("stack.plots" in targets for targets in graph.values())


def test_no_import_cycles_in_stack():
    assert cycles(import_graph()) == []


LOWER = ("stack.model", "stack.task_space", "stack.kinematics", "stack.trajectories",
         "stack.reference")
UPPER = ("stack.controllers", "stack.sim", "stack.output", "stack.viz", "stack.live",
         "stack.cli", "stack.sweep", "stack.identification", "stack.scenario", "stack.presets",
         "stack.bench", "stack.batch")
# a run's output (its log, files and signals) sits above the model, below everything that runs
OUTPUT_UPPER = tuple(u for u in UPPER if u != "stack.output")
MAX_TOP_LEVEL_MODULES = 12
MAX_CPP_LINES = 400


@pytest.mark.parametrize("lower", LOWER)
def test_lower_floors_do_not_import_upper_ones(lower):
    graph = import_graph()
    for module, targets in graph.items():
        if module == lower or module.startswith(lower + "."):
            upward = sorted(t for t in targets if t.startswith(UPPER))
            assert not upward, f"{module} imports {upward}"


def test_a_runs_output_imports_nothing_that_runs():
    for module, targets in import_graph().items():
        if module.startswith("stack.output"):
            upward = sorted(t for t in targets if t.startswith(OUTPUT_UPPER))
            assert not upward, f"{module} imports {upward}"


def test_the_library_never_imports_the_benchmarks():
    for module, targets in import_graph().items():
        if not module.startswith("stack.bench"):
            bench = sorted(t for t in targets if t == "stack.bench" or
                           t.startswith("stack.bench."))
            assert not bench, f"{module} imports {bench}"


def test_the_top_level_shows_the_floors():
    modules = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(modules) <= MAX_TOP_LEVEL_MODULES, modules
    for init in PACKAGE.glob("*/__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc, f"{init.parent.name}/__init__.py says nothing of what it holds"


def test_no_cpp_source_is_over_400_lines():
    sources = list(PACKAGE.rglob("*.cpp")) + list(PACKAGE.rglob("*.hpp"))
    assert sources
    long = {p.name: n for p in sources if (n := len(p.read_text().splitlines())) > MAX_CPP_LINES}
    assert not long, long
