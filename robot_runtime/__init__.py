"""The robot runtime, generic over ``shared.hal.RobotInterface``: one package every robot service reuses (the MuJoCo
emulator ``services.robot_sim`` and a real Piper + Revo2 driver alike; services never import each other).

Chunk executor with overlap blending (paper eq. (19), Appendix A), source mux (policy / teleop takeover), safety
layer and watchdog, deadline scheduler, off-thread camera grabber, episode requests (``shared.hal.EpisodicRobot``
backends only). Nothing here imports zenoh except ``robot_runtime.node``, the thin bus adapter (``BusSink``,
``run_node``); nothing imports ``services``, mujoco, torch or fastapi.

    with MyDriver(...) as robot, open_session(BusSettings()) as session:
        run_node(robot, session, Keys.from_env(), RuntimeConfig(robot_id="robot0", source="piper_driver/robot0"),
                 service="piper_driver", camera_hz=30.0, stop=stop)
"""

from robot_runtime.blending import blend_chunks, overlap_steps
from robot_runtime.config import RuntimeConfig, Sink
from robot_runtime.episode import EpisodeRequest, parse_request
from robot_runtime.executor import ChunkExecutor, SubmitResult
from robot_runtime.frames import FrameGrabber
from robot_runtime.mux import SourceMux, TakeoverDecision
from robot_runtime.runtime import RobotRuntime
from robot_runtime.safety import SafetyLayer, SafetyReport, Watchdog
from robot_runtime.scheduler import DeadlineScheduler, TickStats

__all__ = [
    "ChunkExecutor",
    "DeadlineScheduler",
    "EpisodeRequest",
    "FrameGrabber",
    "RobotRuntime",
    "RuntimeConfig",
    "SafetyLayer",
    "SafetyReport",
    "Sink",
    "SourceMux",
    "SubmitResult",
    "TakeoverDecision",
    "TickStats",
    "Watchdog",
    "blend_chunks",
    "overlap_steps",
    "parse_request",
]
