"""The robot runtime, generic over ``shared.hal.RobotInterface``: chunk executor with overlap blending (eq. 17),
source mux (policy / teleop takeover), safety layer and watchdog, deadline scheduler, off-thread camera grabber.

Nothing here imports zenoh: ``services.robot_sim.node`` is the thin bus adapter. A real robot driver reuses all of it.
"""

from services.robot_sim.runtime.blending import blend_chunks, overlap_steps
from services.robot_sim.runtime.executor import ChunkExecutor, SubmitResult
from services.robot_sim.runtime.mux import SourceMux, TakeoverDecision
from services.robot_sim.runtime.runtime import RobotRuntime, RuntimeConfig
from services.robot_sim.runtime.safety import SafetyLayer, Watchdog
from services.robot_sim.runtime.scheduler import DeadlineScheduler

__all__ = [
    "ChunkExecutor",
    "DeadlineScheduler",
    "RobotRuntime",
    "RuntimeConfig",
    "SafetyLayer",
    "SourceMux",
    "SubmitResult",
    "TakeoverDecision",
    "Watchdog",
    "blend_chunks",
    "overlap_steps",
]
