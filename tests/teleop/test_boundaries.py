"""The retargeting library is logic only (training imports it for human demonstrations): importing every module
of services/teleop pulls in no transport, web framework, simulator, learning framework or other service."""

from __future__ import annotations

import ast
import subprocess
import sys

from tests.conftest import REPO

FORBIDDEN = ("zenoh", "fastapi", "uvicorn", "mujoco", "torch", "kornia", "robot_runtime", "training")
LIBRARY = ("anchored", "calibration", "filters", "hand", "ik", "poses", "relpose", "retarget")


def test_importing_the_library_pulls_in_no_transport_simulator_or_other_service():
    code = (
        "import sys\n"
        + "".join(f"import services.teleop.{m}\n" for m in LIBRARY)
        + f"bad = sorted({{m.split('.')[0] for m in sys.modules}} & set({FORBIDDEN!r}))\n"
        + "bad += sorted(m for m in sys.modules if m.startswith('services.') and not m.startswith('services.teleop'))\n"
        + "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"services.teleop imported {out.stdout.strip()}"


def test_no_library_module_names_a_forbidden_package_or_another_service():
    for name in LIBRARY:
        path = REPO / "services" / "teleop" / f"{name}.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad = [n for n in names if n.split(".")[0] in FORBIDDEN
                   or (n.startswith("services.") and not n.startswith("services.teleop"))]
            assert not bad, f"{path.name}:{node.lineno} imports {bad}"
