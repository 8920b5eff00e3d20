"""What a robot driver hands the runtime: its configuration, and the sink the runtime's messages go out through."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from shared import action_layout as al
from shared.messages import Observation, RobotStatus, TakeoverEvent

COUNTERS = ("ticks", "tick_errors", "send_errors", "chunks_received", "chunks_accepted", "chunks_rejected",
            "chunks_ignored_teleop", "chunk_steps_skipped", "chunk_steps_blended", "chunk_obs_unknown",
            "teleop_received", "teleop_ignored", "takeover_engaged", "takeover_rejected", "takeover_released",
            "takeover_ignored", "wrong_robot", "watchdog_holds", "safe_stops", "episode_resets", "inputs_superseded",
            "chunks_pre_reset", "obs_held_for_frames")


@dataclass(frozen=True)
class RuntimeConfig:
    robot_id: str = "robot0"
    control_dt: float = al.CONTROL_DT
    hold_after_s: float = 0.1  # no fresh command this long -> hold the last safe command
    stop_after_s: float = 1.0  # ... this long -> safe stop (relax to the measured pose and stay)
    rate_scale: float = 1.0  # per-step rate limit = rate_scale * max_rate * dt
    status_every: int = 3  # publish RobotStatus every N ticks (flags OR-ed over them), and on every mode change
    takeover_arm_tolerance: float = 0.35
    takeover_hand_tolerance: float = 0.35
    preview_window_s: float = 0.5  # a teleop command this recent counts as the operator's preview at a request
    obs_history: int = 512  # published observations remembered for latency-aware chunk starts
    reset_frames_wait: int = 30  # ticks an observation waits after a reset for frames of the new scene, at most
    source: str = "robot_runtime"  # header.source of what the runtime publishes, e.g. "piper_driver/robot0"


class Sink(Protocol):
    """Where the runtime's messages go (``robot_runtime.node.BusSink`` on the bus; a list in tests)."""

    def observation(self, msg: Observation) -> None: ...
    def status(self, msg: RobotStatus) -> None: ...
    def takeover(self, msg: TakeoverEvent) -> None: ...
