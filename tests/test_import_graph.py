"""The layering of the package, read from the source: qpjax's module import graph
(``envs/`` as ``qpjax.envs``) has no cycle, and the solver stack imports nothing
robot-side (only itself and ``qpjax.errors``)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _modules() -> dict[str, Path]:
    out = {}
    for folder, prefix in (("qpjax", ()), ("envs", ("qpjax", "envs"))):
        for path in (ROOT / folder).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            parts = prefix + parts[1:] if prefix else parts
            out[".".join(parts).removesuffix(".__init__")] = path
    return out


def _graph() -> dict[str, set[str]]:
    """Module -> the qpjax modules it imports (``from a import b`` is ``a.b`` when that is a module)."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("qpjax"):
                deps |= {
                    f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                    for a in node.names
                }
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("qpjax")}
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_import_graph_has_no_cycle():
    graph = _graph()
    assert {"qpjax.solver.hierarchy", "qpjax.controllers.base", "qpjax.envs.action_layer"} <= set(graph)
    state, cycles = {}, []

    def visit(u, stack):
        state[u] = "open"
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == "open":
                cycles.append(stack[stack.index(v) :] + [v])
            elif v not in state:
                visit(v, stack)
        stack.pop()
        state[u] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [])
    assert cycles == []


def test_solver_imports_nothing_robot_side():
    graph = _graph()
    solver = {m: deps for m, deps in graph.items() if m == "qpjax.solver" or m.startswith("qpjax.solver.")}
    assert len(solver) >= 8
    outside = {
        m: sorted(d for d in deps if not d.startswith("qpjax.solver") and d != "qpjax.errors")
        for m, deps in solver.items()
    }
    assert all(not v for v in outside.values()), outside
