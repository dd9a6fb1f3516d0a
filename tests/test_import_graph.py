"""The project's import graph has no circle and never points up a layer, counting imports inside
functions too (the layer order is :data:`smajoint_mj.layers.LAYERS`).

A lazy import hides a circle rather than removing it (the hardware CLI used to import the main
CLI inside its functions for that reason): this reads every module's imports with ``ast``,
top-level and nested, and looks for a cycle.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("smajoint_mj", "controllers", "hardware")


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = f.relative_to(ROOT).with_suffix("").parts
            mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return mods


def imports_of(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            targets = [module] + [f"{module}.{a.name}" for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in mods and t != name)
    return out


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1 = on the stack, 2 = done

    def visit(node: str, stack: list[str]) -> list[str] | None:
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state and (cycle := visit(dep, stack + [dep])):
                return cycle
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node, [node])):
            return cycle
    return None


def test_the_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_project_import_graph_has_no_cycle():
    mods = project_modules()
    graph = {name: imports_of(name, path, mods) for name, path in mods.items()}
    assert "smajoint_mj.cli.hardware" in graph["smajoint_mj.cli.main"]  # the reader sees the imports at all
    assert "smajoint_mj.cli.common" in graph["smajoint_mj.cli.hardware"]
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_layer_rule_refuses_an_upward_import():
    from smajoint_mj.layers import may_import

    assert may_import("smajoint_mj.cli.main", "smajoint_mj.core.params")
    assert may_import("smajoint_mj.sim.joint", "smajoint_mj.sim.model")  # within a layer
    assert may_import("hardware.cosim", "smajoint_mj.sim.joint")
    assert not may_import("smajoint_mj.core.params", "smajoint_mj.sim.model")
    assert not may_import("controllers.pi", "smajoint_mj.experiments.paper")
    assert not may_import("hardware.serial_plant", "smajoint_mj.cli.common")
    assert not may_import("smajoint_mj.studies.sweep", "smajoint_mj.envs.env")  # side by side: apart
    assert not may_import("smajoint_mj.envs.env", "smajoint_mj.studies.sweep")


def test_every_module_has_a_layer_and_imports_only_downwards():
    from smajoint_mj.layers import layer_of, may_import

    mods = project_modules()
    unlisted = sorted(m for m in mods if m != "smajoint_mj" and layer_of(m) is None)
    assert not unlisted, f"modules in no layer of smajoint_mj.layers.LAYERS: {unlisted}"
    upward = sorted(f"{m} -> {dep}" for m, path in mods.items() for dep in imports_of(m, path, mods)
                    if m != "smajoint_mj" and not may_import(m, dep))
    assert "smajoint_mj.studies.sweep" in mods and imports_of("smajoint_mj.studies.sweep",
                                                              mods["smajoint_mj.studies.sweep"], mods)
    assert not upward, "imports that point up a layer:\n" + "\n".join(upward)
