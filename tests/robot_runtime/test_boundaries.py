"""robot_runtime is reusable by any robot service: importing all of it (the bus adapter included) pulls in no
simulator, no service package and no heavy framework; and it never names ``services`` in an import."""

from __future__ import annotations

import ast

from tests.conftest import REPO, imported_top_level

FORBIDDEN = ("services", "mujoco", "torch", "fastapi", "uvicorn", "kornia", "pinocchio")
MODULES = sorted(p.stem for p in (REPO / "robot_runtime").glob("*.py") if p.stem != "__init__")


def test_importing_every_module_pulls_in_no_service_simulator_or_heavy_framework():
    loaded = imported_top_level("robot_runtime", MODULES, FORBIDDEN)
    assert loaded == [], f"robot_runtime imported {loaded}"
    assert {"node", "runtime", "episode", "executor"} <= set(MODULES)


def test_no_module_imports_a_service_even_lazily():
    for path in sorted((REPO / "robot_runtime").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad = [n for n in names if n.split(".")[0] in FORBIDDEN]
            assert not bad, f"{path.name}:{node.lineno} imports {bad}"
