"""``python -m services.robot_sim``: the MuJoCo bimanual emulator driven by the robot runtime, on the zenoh bus.

Settings: ``EW2D_ROBOT_*`` env vars or flags (``--help``); bus: ``EW2D_ZENOH_*`` (client of the router at
tcp/127.0.0.1:7447 by default). HTTP (``/healthz``, ``/v1/status``; ``--port``, default 8020) serves from the
start; the bus connects in the background with backoff, the control loop starts on it as soon as a router answers
and keeps running across router restarts. Prints ``READY http://HOST:PORT`` once HTTP listens (``READY`` with
``--no-http``, once the control loop runs); SIGTERM / Ctrl-C stop it cleanly (exit 0).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from typing import Callable

import zenoh

from robot_runtime.node import run_node
from services.kit import serve_http
from services.robot_sim.http_app import ServiceState, create_app
from services.robot_sim.settings import RobotSimSettings, parse_args
from shared.bus import BusConnection
from shared.hal import RobotInterface
from shared.keys import Keys

log = logging.getLogger("ew2d.robot_sim")


def mujoco_robot(settings: RobotSimSettings) -> RobotInterface:
    """The simulator backend configured from the service settings."""
    from services.robot_sim.config import SimConfig  # noqa: PLC0415 (mujoco only when the service runs)
    from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: PLC0415
    from services.robot_sim.rendering import limit_raster_threads  # noqa: PLC0415

    limit_raster_threads(settings.render_threads)

    extra = {} if settings.physics_dt is None else {"physics_dt": settings.physics_dt}
    cfg = SimConfig(robot_id=settings.robot_id, task=settings.task, seed=settings.seed, objects=settings.objects,
                    image_hw=(settings.image_height, settings.image_width), cameras=tuple(settings.cameras),
                    control_dt=settings.control_dt, render=settings.render and settings.camera_hz > 0,
                    gl_backend=settings.gl_backend, **extra)
    return MujocoRobot(cfg)


def control_on_bus(robot: RobotInterface, settings: RobotSimSettings, keys: Keys, state: ServiceState,
                   stop: threading.Event):
    """``on_connect`` for the BusConnection: runs the robot runtime on the new session in its own thread."""
    camera_hz = settings.camera_hz if settings.render else 0.0

    def start(session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        node_stop = threading.Event()

        def run() -> None:
            state.control = "running"
            try:
                run_node(robot, session, keys, settings.runtime_config(), camera_hz=camera_hz, stop=node_stop,
                         service="robot_sim", image_format=settings.image_format,
                         jpeg_quality=settings.jpeg_quality, episode_timeout_s=settings.episode_timeout_s,
                         realtime_priority=settings.realtime_priority,
                         gil_switch_interval_s=settings.gil_switch_interval_s, on_status=state.on_status,
                         on_ready=None if settings.http else (lambda: print("READY", flush=True)))
            except Exception:
                log.exception("robot %s: the control loop failed", settings.robot_id)
            finally:
                state.control = "stopped"
                stop.set()  # the service ends with its control loop

        thread = threading.Thread(target=run, name="robot-node", daemon=True)
        thread.start()
        stack.callback(thread.join, 15.0)
        stack.callback(node_stop.set)  # runs first (LIFO): stop the loop, then wait for it

    return start


def main(argv: list[str] | None = None,
         make_robot: Callable[[RobotSimSettings], RobotInterface] = mujoco_robot) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    settings = parse_args(argv)
    keys, stop = Keys.from_env(), threading.Event()
    state = ServiceState(settings.robot_id)
    with make_robot(settings) as robot, BusConnection(
            keys=keys, service="robot_sim", instance=settings.robot_id, declare_token=False,
            on_connect=control_on_bus(robot, settings, keys, state, stop)) as bus:
        if settings.http:
            serve_http(create_app(state, api_key=settings.api_key, bus_state=lambda: bus.state),
                       settings.host, settings.port, stop=stop)
        else:
            signal.signal(signal.SIGTERM, lambda *a: stop.set())
            signal.signal(signal.SIGINT, lambda *a: stop.set())
            stop.wait()
    log.info("robot_sim %s: clean shutdown", settings.robot_id)
    return 0


if __name__ == "__main__":
    sys.exit(main())
