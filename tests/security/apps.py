"""The four HTTP services' FastAPI apps built in-process over real engines (a scripted policy, a tiny GeoFormer
checkpoint, a teleop takeover session with its input bridge, robot_sim's service state), with or without an API
key, and the routes that stay open by design."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from fastapi import FastAPI

from services.alignment.app import create_app as alignment_app
from services.alignment.engine import AlignmentEngine
from services.inference.app import create_app as inference_app
from services.inference.host import PolicyHost
from services.robot_sim.http_app import ServiceState as RobotState
from services.robot_sim.http_app import create_app as robot_app
from services.teleop.app import create_app as teleop_app
from services.teleop.hygiene import InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import ServiceState as TeleopState
from services.teleop.session import SessionConfig, TakeoverSession
from services.teleop.sources import QueuedSource
from shared.messages import RobotStatus
from tests.alignment.helpers import make_checkpoint
from tests.inference.helpers import ScriptedExpert

# open by design: liveness and Prometheus scraping (no secrets in either)
PUBLIC = {"/healthz", "/metrics"}
# websockets that check the key at the handshake themselves (services.kit.websocket_authorized), tested apart
WEBSOCKETS = {"inference": {"/", "/ws"}, "teleop": {"/v1/teleop/events", "/v1/teleop/ws"}}


def build(name: str, folder: Path, api_key: str | None) -> FastAPI:
    """The app of service ``name`` (inference | alignment | robot_sim | teleop); ``folder`` holds its files."""
    return BUILDERS[name](folder, api_key)


def _inference(folder: Path, api_key: str | None) -> FastAPI:
    root = folder / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    return inference_app(PolicyHost(ScriptedExpert()), api_key=api_key, checkpoint_root=root,
                         bus_state=lambda: "connecting", max_body_bytes=1 << 20)


def _alignment(folder: Path, api_key: str | None) -> FastAPI:
    path = folder / "models" / "tiny-geo.safetensors"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        make_checkpoint(path)
    engine = AlignmentEngine("cpu", model_dir=path.parent, max_image_side=256, max_batch=2)
    engine.load("tiny-geo")
    return alignment_app(engine, api_key=api_key, max_body_bytes=1 << 20, bus_state=lambda: "connecting")


def _robot_sim(folder: Path, api_key: str | None) -> FastAPI:
    state = RobotState("robot0", control="running")  # as once the control loop has published (else /v1/status: 503)
    state.on_status(RobotStatus.create(seq=1, source="test", robot_id="robot0", mode="policy", tick=3))
    return robot_app(state, api_key=api_key, bus_state=lambda: "connecting")


def _teleop(folder: Path, api_key: str | None) -> FastAPI:
    state = TeleopState("robot0", "op1", "bridge")
    session = TakeoverSession(Retargeter(RetargetConfig().with_dt(1 / 30)), InputHygiene(),
                              SessionConfig(operator_id="op1"))
    return teleop_app(state, session, api_key=api_key, bus_state=lambda: "connecting", bridge=QueuedSource())


BUILDERS: dict[str, Callable[[Path, str | None], FastAPI]] = {
    "inference": _inference, "alignment": _alignment, "robot_sim": _robot_sim, "teleop": _teleop}
SERVICES = tuple(BUILDERS)
