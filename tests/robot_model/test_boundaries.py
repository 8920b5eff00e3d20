"""robot_model is the robot description every part imports (robot_sim, teleop, training): importing all of it
pulls in numpy, pinocchio and ``shared`` only; no simulator, no learning framework, no service, no transport."""

from __future__ import annotations

import ast
import sys

from tests.conftest import REPO, imported_top_level

FORBIDDEN = ("services", "training", "mujoco", "torch", "fastapi", "uvicorn", "kornia", "zenoh", "robot_runtime")
MODULES = sorted(p.stem for p in (REPO / "robot_model").glob("*.py") if p.stem != "__init__")


def test_importing_every_module_pulls_in_no_simulator_service_or_heavy_framework():
    loaded = imported_top_level("robot_model", MODULES, FORBIDDEN)
    assert loaded == [], f"robot_model imported {loaded}"
    assert {"figures", "kinematics"} <= set(MODULES)


def test_modules_import_only_numpy_pinocchio_shared_and_the_standard_library():
    allowed = {"numpy", "pinocchio", "shared", "robot_model"} | set(sys.stdlib_module_names)
    for path in sorted((REPO / "robot_model").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            bad = [n for n in names if n.split(".")[0] not in allowed]
            assert not bad, f"{path.name}:{node.lineno} imports {bad}"
