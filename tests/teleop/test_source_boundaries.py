"""Input sources keep the logic transport-free: packets, the source interface, hygiene, the gate, the synthetic
operator and the bridge protocol import no transport, web framework, simulator or other service; the Zenoh adapter
no web framework, the websocket adapter no zenoh."""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest

from tests.conftest import REPO

WEB = ("fastapi", "starlette", "uvicorn", "websockets")
HEAVY = ("mujoco", "torch", "kornia", "robot_runtime", "training")
LOGIC = ("packet", "sources", "hygiene", "hygiene_config", "gate", "expert_replay", "synthetic", "bridge_protocol")
ADAPTERS = {"zenoh_source": WEB + HEAVY, "bridge": ("zenoh",) + HEAVY}


def imported(module: str) -> list[str]:
    tree = ast.parse((REPO / "services" / "teleop" / f"{module}.py").read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append(node.module or "")
    return out


@pytest.mark.parametrize("module, forbidden", [(m, ("zenoh",) + WEB + HEAVY) for m in LOGIC]
                         + list(ADAPTERS.items()))
def test_a_module_names_no_forbidden_package_and_no_other_service(module, forbidden):
    bad = [n for n in imported(module) if n.split(".")[0] in forbidden
           or (n.startswith("services.") and not n.startswith(("services.teleop", "services.kit")))]
    assert not bad, f"services/teleop/{module}.py imports {bad}"
    if module in LOGIC:
        assert not [n for n in imported(module) if n.startswith("services.kit")], module


def test_importing_the_logic_pulls_in_no_transport_at_run_time():
    code = ("import sys\n" + "".join(f"import services.teleop.{m}\n" for m in LOGIC)
            + f"bad = sorted({{m.split('.')[0] for m in sys.modules}} & set({('zenoh',) + WEB + HEAVY!r}))\n"
            + "bad += sorted(m for m in sys.modules\n"
            + "              if m.startswith('services.') and not m.startswith('services.teleop'))\n"
            + "print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"the input-source logic imported {out.stdout.strip()}"
