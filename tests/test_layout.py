"""The package layout as a specification: dependencies point one way (docs/layout.md).

The import graph is read from the source with ``ast`` (every ``import``, also inside functions,
is an edge; imports under ``if TYPE_CHECKING:`` are edges for the layer rules but not for
cycles, since they never run). From the bottom up:

    dvsa_gym  <-  agents.classical  <-  agents.evaluation  <-  agents.residual  <-  agents.policies
                                                                                  <-  CLIs
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dvsa_gym", "agents")
SCRIPTS = ("train.py", "evaluate.py")
LEARNING = ("stable_baselines3", "torch", "sb3_contrib", "rl_zoo3", "ray")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[_module_name(path)] = path
    for script in SCRIPTS:
        found[script.removesuffix(".py")] = ROOT / script
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        found[f"benchmarks.{path.stem}"] = path
    return found


MODULES = _modules()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(path: Path, module: str) -> list[tuple[str, bool]]:
    """(imported module, runs at import time or call time) for every import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[str, bool]] = []

    def visit(node: ast.AST, runtime: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.body:
                visit(child, False)
            for child in node.orelse:
                visit(child, runtime)
            return
        if isinstance(node, ast.Import):
            found.extend((alias.name, runtime) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            for alias in node.names:
                candidate = f"{source}.{alias.name}"
                found.append((candidate if candidate in MODULES else source, runtime))
        for child in ast.iter_child_nodes(node):
            visit(child, runtime)

    visit(tree, True)
    return found


GRAPH = {module: _imports(path, module) for module, path in MODULES.items()}


def _within(name: str, *prefixes: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_the_import_graph_sees_every_package():
    for expected in (
        "dvsa_gym.env",
        "dvsa_gym.scenarios.schema",
        "agents.classical.drc",
        "agents.evaluation.runner",
        "agents.residual.engine",
        "agents.policies",
    ):
        assert expected in GRAPH
    assert ("dvsa_gym.task", True) in GRAPH["dvsa_gym.env"]


def test_no_import_cycle_among_the_projects_modules():
    runtime = {
        m: sorted({t for t, run in edges if run and t in GRAPH and t != m})
        for m, edges in GRAPH.items()
    }
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def connect(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in runtime[node]:
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in runtime:
        if node not in index:
            connect(node)
    assert cycles == []


LAYER_RULES = [
    # (modules, what they must not import, why)
    (("dvsa_gym",), ("agents", "train", "evaluate", "benchmarks", *LEARNING), "the env"),
    (
        ("agents.classical",),
        ("gymnasium", "agents.evaluation", "agents.residual", "agents.policies", *LEARNING),
        "the classical controllers",
    ),
    (
        ("agents.evaluation",),
        ("agents.classical", "agents.residual", "agents.policies", *LEARNING),
        "the evaluation harness (it depends on the predict() protocol only)",
    ),
    (("agents.residual",), ("agents.policies",), "the residual policy"),
    (("agents",), ("train", "evaluate", "benchmarks"), "the library"),
]


@pytest.mark.parametrize("layer, forbidden, what", LAYER_RULES, ids=[r[0][0] for r in LAYER_RULES])
def test_no_upward_import(layer, forbidden, what):
    upward = [
        f"{module} imports {target}"
        for module, edges in GRAPH.items()
        if _within(module, *layer)
        for target, _ in edges
        if _within(target, *forbidden)
    ]
    assert upward == [], f"{what} must not import {forbidden}"


def test_the_clis_stay_thin():
    for script in SCRIPTS:
        tree = ast.parse((ROOT / script).read_text(encoding="utf-8"))
        classes = [node.name for node in tree.body if isinstance(node, ast.ClassDef)]
        assert classes == [], f"{script} defines classes {classes}; they belong in a package"
