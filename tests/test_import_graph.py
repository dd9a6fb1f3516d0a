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


def _top_level_names(path: Path) -> set[str]:
    """Names a module defines or imports at its top level (what ``from it import name`` can take)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            out.add(node.id)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            out.update((a.asname or a.name).split(".")[0] for a in node.names)
    return out


def unresolved_imports(files: list[Path], mods: dict[str, Path]) -> list[str]:
    """Imports of the project's packages that name no module and no name in one (a stale path)."""
    names = {m: _top_level_names(p) for m, p in mods.items()}
    by_path = {p: m for m, p in mods.items()}
    bad = []
    for f in files:
        name = by_path.get(f, "")
        package = name.split(".") if f.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                bad += [f"{f.name}:{node.lineno} import {a.name}" for a in node.names
                        if a.name.split(".")[0] in PACKAGES and a.name not in mods]
            elif isinstance(node, ast.ImportFrom):
                base = package[:len(package) - node.level + 1] if node.level else []
                module = ".".join(base + ([node.module] if node.module else []))
                if module.split(".")[0] not in PACKAGES:
                    continue
                if module not in mods:
                    bad.append(f"{f.name}:{node.lineno} from {module}")
                    continue
                bad += [f"{f.name}:{node.lineno} from {module} import {a.name}" for a in node.names
                        if a.name != "*" and f"{module}.{a.name}" not in mods and a.name not in names[module]]
    return bad


def test_the_resolver_finds_a_stale_import(tmp_path):
    stale = tmp_path / "stale.py"
    stale.write_text("def f():\n    from smajoint_mj import fast\n    from smajoint_mj.core.params import Nope\n")
    mods = project_modules()
    assert unresolved_imports([stale], mods) == ["stale.py:2 from smajoint_mj import fast",
                                                 "stale.py:3 from smajoint_mj.core.params import Nope"]


def test_every_import_of_the_project_resolves():
    """A moved module leaves no import of its old path behind (in functions, tests and scripts too)."""
    mods = project_modules()
    files = [*mods.values(), *sorted((ROOT / "tests").glob("*.py")), *sorted((ROOT / "scripts").glob("*.py"))]
    assert unresolved_imports(files, mods) == []
