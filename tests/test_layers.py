"""The tree is the architecture: which package may import which, no module imports back up, no cycles.

Imports are read with `ast` from every module of the six packages, those inside functions included
(an import hidden in a function still ties the two modules together).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {
    "steady_shared": ROOT / "shared" / "steady_shared",
    "steady_actor": ROOT / "services" / "actor" / "steady_actor",
    "steady_learner": ROOT / "services" / "learner" / "steady_learner",
    "steady_api": ROOT / "services" / "api" / "steady_api",
    "steady_launcher": ROOT / "services" / "launcher" / "steady_launcher",
    "steady_cli": ROOT / "services" / "cli" / "steady_cli",
}
MAY_IMPORT = {
    "steady_shared": set(),
    "steady_actor": {"steady_shared"},
    "steady_learner": {"steady_shared"},
    "steady_cli": {"steady_shared"},
    "steady_api": {"steady_shared", "steady_actor"},
    "steady_launcher": {"steady_shared", "steady_actor", "steady_learner", "steady_api"},
}
"""Packages each package may import besides itself (the robot installs shared and actor only)."""

LEARNER_ROLES = ("intake", "sac", "on_policy")
"""Folders of the learner that import none of each other; `common` imports none of them."""


def modules() -> dict[str, Path]:
    found = {}
    for package, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            if "migrations" in path.parts:
                continue
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([package, *parts])] = path
    return found


MODULES = modules()


def imported(name: str, path: Path) -> Iterator[str]:
    """Every steady module `name` imports (a `from package import module` names the module)."""
    is_package = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target
            for alias in node.names:
                if f"{target}.{alias.name}" in MODULES:
                    yield f"{target}.{alias.name}"


def graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        targets = set()
        for target in imported(name, path):
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                targets.add(target)
        edges[name] = targets
    return edges


GRAPH = graph()


def test_the_modules_are_found() -> None:
    assert "steady_learner.intake.inbox" in MODULES
    assert "steady_shared.protocol.codec" in MODULES
    assert "steady_learner.intake.ingest" in GRAPH["steady_learner.intake.inbox"]
    assert "steady_actor.envs.errors" in GRAPH["steady_actor.allowlist"]  # an import inside a function
    assert "steady_learner.checkpoint" in GRAPH["steady_learner.sac.algorithm"]  # from package import module


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_a_package_imports_only_what_lies_below_it(package: str) -> None:
    wrong = sorted(
        f"{name} -> {target}"
        for name, targets in GRAPH.items()
        if name.split(".")[0] == package
        for target in targets
        if target.split(".")[0] not in MAY_IMPORT[package] | {package}
    )
    assert wrong == []


def test_the_learner_roles_stay_apart() -> None:
    def role(module: str) -> str | None:
        parts = module.split(".")
        return parts[1] if parts[0] == "steady_learner" and len(parts) > 2 else None

    wrong = []
    for name, targets in GRAPH.items():
        mine = role(name)
        for target in targets:
            theirs = role(target)
            if mine in LEARNER_ROLES and theirs in LEARNER_ROLES and theirs != mine:
                wrong.append(f"{name} -> {target}")
            if mine == "common" and target.startswith("steady_learner.") and theirs != "common":
                wrong.append(f"{name} -> {target}")
    assert sorted(wrong) == []


def test_no_import_cycles() -> None:
    """Tarjan's strongly connected components over the module graph: every one is a single module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in GRAPH[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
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

    for node in sorted(GRAPH):
        if node not in index:
            visit(node)
    assert cycles == []
