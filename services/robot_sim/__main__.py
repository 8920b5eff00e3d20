"""``python -m services.robot_sim``: the MuJoCo bimanual emulator driven by the robot runtime, on the zenoh bus.

Settings: ``EW2D_ROBOT_*`` env vars or flags (``--help``); bus: ``EW2D_ZENOH_*`` (client of the router at
tcp/127.0.0.1:7447 by default). Prints READY once it serves; SIGTERM / Ctrl-C stop it cleanly.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from typing import Callable

from robot_runtime.node import run_node
from services.robot_sim.settings import RobotSimSettings, parse_args
from shared.bus import BusSettings, open_session
from shared.hal import RobotInterface
from shared.keys import Keys

log = logging.getLogger("ew2d.robot_sim")


def mujoco_robot(settings: RobotSimSettings) -> RobotInterface:
    """The simulator backend configured from the service settings."""
    from services.robot_sim.config import SimConfig  # noqa: PLC0415 (mujoco only when the service runs)
    from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: PLC0415

    extra = {} if settings.physics_dt is None else {"physics_dt": settings.physics_dt}
    cfg = SimConfig(robot_id=settings.robot_id, task=settings.task, seed=settings.seed,
                    image_hw=(settings.image_height, settings.image_width), cameras=tuple(settings.cameras),
                    control_dt=settings.control_dt, render=settings.render and settings.camera_hz > 0,
                    gl_backend=settings.gl_backend, **extra)
    return MujocoRobot(cfg)


def main(argv: list[str] | None = None,
         make_robot: Callable[[RobotSimSettings], RobotInterface] = mujoco_robot) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = parse_args(argv)
    bus, keys = BusSettings(), Keys.from_env()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    camera_hz = settings.camera_hz if settings.render else 0.0
    with make_robot(settings) as robot, open_session(bus) as session:
        run_node(robot, session, keys, settings.runtime_config(), camera_hz=camera_hz, stop=stop,
                 image_format=settings.image_format, jpeg_quality=settings.jpeg_quality,
                 episode_timeout_s=settings.episode_timeout_s, realtime_priority=settings.realtime_priority,
                 gil_switch_interval_s=settings.gil_switch_interval_s, on_ready=lambda: print("READY", flush=True))
    log.info("robot_sim %s: clean shutdown", settings.robot_id)
    return 0


if __name__ == "__main__":
    sys.exit(main())
