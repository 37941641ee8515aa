"""Holds the package lines of DESIGN.md: who may import whom."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = {"bridge", "planner", "agent", "mock_sim", "lanechange"}

# package -> project packages it may import
ALLOWED = {
    "mock_sim": set(),
    "planner": set(),
    "bridge": {"planner"},
    "agent": {"planner", "mock_sim"},
    "lanechange": PROJECT,
}
# third-party modules only one package may import
EXCLUSIVE = {"torch": {"agent"}, "uvicorn": {"bridge"}}
FORBIDDEN_IN_PLANNER = {"torch", "asyncio", "websockets", "uvicorn"}


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def package_files() -> list[tuple[str, Path]]:
    return [(pkg, f) for pkg in sorted(ALLOWED) for f in sorted((ROOT / pkg).rglob("*.py"))]


@pytest.mark.parametrize(("package", "path"), package_files(), ids=lambda v: str(v))
def test_package_imports_respect_layers(package: str, path: Path) -> None:
    names = imports_of(path)
    project_imports = (names & PROJECT) - {package}
    assert project_imports <= ALLOWED[package], (
        f"{path} imports {project_imports - ALLOWED[package]}"
    )
    for module, owners in EXCLUSIVE.items():
        if module in names:
            assert package in owners, f"{path} imports {module}, reserved for {owners}"
    if package == "planner":
        assert not names & FORBIDDEN_IN_PLANNER, f"{path} imports {names & FORBIDDEN_IN_PLANNER}"
