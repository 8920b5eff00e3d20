"""``python -m services.teleop``: operator input -> robot commands, and the operator side of takeover.

Settings: ``EW2D_TELEOP_*`` env vars or flags (``--help``); bus: ``EW2D_ZENOH_*``. HTTP (``/healthz``,
``/v1/takeover``, ``/v1/release``, the websocket bridge with ``--source bridge``; ``--port``, default 8030) serves
from the start; the bus connects in the background with backoff and the control loop (``node.TeleopNode``, at the
robot's 30 Hz) starts on it as soon as a router answers. Sources: ``zenoh`` (OperatorInput on
``teleop/<operator>/input``), ``bridge`` (headset apps over the websocket), ``synthetic`` (an expert episode of
``--expert-store`` replayed as a tracked person from the robot's first observation; ``--auto-request`` lets it
take over without buttons). Prints ``READY http://HOST:PORT`` once HTTP listens; SIGTERM / Ctrl-C stop it
cleanly (a held robot is released first; exit 0).
"""

from __future__ import annotations

import contextlib
import logging
import sys
import threading
import time
from typing import Callable

import numpy as np
import zenoh

from services.kit import serve_http
from services.teleop.app import create_app
from services.teleop.calibration_routine import load_calibration
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.hygiene import InputHygiene
from services.teleop.node import TeleopNode
from services.teleop.recorder import DaggerRecorder
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import ServiceState, TakeoverSession
from services.teleop.settings import TeleopSettings, parse_args
from services.teleop.sources import InputSource, QueuedSource
from services.teleop.synthetic import SyntheticOperator, get_synthetic_config
from services.teleop.zenoh_source import ZenohSource
from shared import action_layout as al
from shared.bus import BusConnection
from shared.episodes import EpisodeStore
from shared.keys import Keys

log = logging.getLogger("ew2d.teleop")
SYNTHETIC_LEAD_S = 0.5


def build_retargeter(s: TeleopSettings) -> Retargeter:
    """The synthetic operator's geometry (tracking frame, pivot, glove) when it is the source; else the pivots of
    ``--calibration-file`` when it exists (zero pivots until the operator runs the routine), identity frame."""
    cfg = RetargetConfig().with_dt(s.control_dt)
    if s.source != "synthetic":
        pivots = {}
        if s.calibration_file is not None and s.calibration_file.exists():
            try:
                pivots = load_calibration(s.calibration_file)
            except ValueError as e:
                raise SystemExit(f"calibration_file: {e}") from None
            log.info("pivots from %s: %s", s.calibration_file, {k: np.round(v, 4).tolist() for k, v in pivots.items()})
        elif s.calibration_file is not None:
            log.warning("calibration_file %s does not exist yet: zero pivots until POST /v1/calibration",
                        s.calibration_file)
        return Retargeter(cfg, pivots=pivots)
    syn = get_synthetic_config(s.synthetic)
    cfg = RetargetConfig(frame=syn.geometry.robot_frame, hands={side: syn.calibration for side in al.SIDES})
    return Retargeter(cfg.with_dt(s.control_dt), pivots={side: np.asarray(syn.geometry.pivot) for side in al.SIDES})


def expert_trajectory(s: TeleopSettings) -> ExpertTrajectory:
    try:
        store = EpisodeStore(s.expert_store, create=False)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"expert_store: {e}") from None
    if s.expert_episode not in store.episode_indices():
        raise SystemExit(f"expert_episode: {s.expert_episode} is not in {s.expert_store} "
                         f"(episodes: {store.episode_indices()[:20]})")
    actions = np.asarray(store.load(s.expert_episode).action, np.float64)
    dt = 1.0 / float(store.info.get("fps", al.CONTROL_HZ)) / s.synthetic_speed  # the episode's step interval
    n = int(round(s.synthetic_still_s / dt))  # still at the first pose (to take over), and at the last (to settle)
    return ExpertTrajectory.from_actions(np.vstack([np.repeat(actions[:1], n, axis=0), actions,
                                                    np.repeat(actions[-1:], n, axis=0)]), dt)


def source_factory(s: TeleopSettings, keys: Keys, bridge: QueuedSource | None,
                   trajectory: ExpertTrajectory | None) -> Callable[[zenoh.Session], Callable[[], InputSource]]:
    def on_session(session: zenoh.Session) -> Callable[[], InputSource]:
        if s.source == "zenoh":
            return lambda: ZenohSource(session, keys, s.operator_id)
        if s.source == "bridge":
            return lambda: bridge
        # its first packet a moment after it is made: synthesizing the episode takes a while, and packets
        # scheduled during it would all be stale on arrival
        return lambda: SyntheticOperator(trajectory, s.synthetic, s.synthetic_seed, operator_id=s.operator_id,
                                         start_ns=time.monotonic_ns() + int(SYNTHETIC_LEAD_S * 1e9))

    return on_session


def make_recorder(s: TeleopSettings) -> DaggerRecorder | None:
    """DAgger: one intervention episode per engagement into the EpisodeStore at ``--record``."""
    return None if s.record is None else DaggerRecorder(s.record, fps=s.control_hz)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    s = parse_args(argv)
    keys, stop = Keys.from_env(), threading.Event()
    trajectory = expert_trajectory(s) if s.source == "synthetic" else None
    bridge = QueuedSource(f"bridge:{s.operator_id}") if s.source == "bridge" else None
    takeover = TakeoverSession(build_retargeter(s), InputHygiene(s.hygiene_config()), s.session_config())
    state = ServiceState(s.robot_id, s.operator_id, s.source)
    sources = source_factory(s, keys, bridge, trajectory)
    recorder = make_recorder(s)

    def on_connect(session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        node = stack.enter_context(TeleopNode(session, keys, takeover, robot_id=s.robot_id,
                                              control_dt=s.control_dt, make_source=sources(session), state=state,
                                              start_with_robot=s.source == "synthetic", recorder=recorder))
        node_stop = threading.Event()
        thread = threading.Thread(target=node.run, args=(node_stop,), name="teleop-loop", daemon=True)
        thread.start()
        stack.callback(thread.join, 5.0)
        stack.callback(node_stop.set)  # runs first (LIFO): stop the loop (it releases a held robot), then wait
        log.info("teleop %s -> robot %s: loop at %.0f Hz, source %s", s.operator_id, s.robot_id, s.control_hz,
                 s.source)

    with BusConnection(keys=keys, service="teleop", instance=s.operator_id, on_connect=on_connect) as bus:
        serve_http(create_app(state, takeover, api_key=s.api_key, bus_state=lambda: bus.state, bridge=bridge),
                   s.host, s.port, stop=stop)
    log.info("teleop %s: clean shutdown", s.operator_id)
    return 0


if __name__ == "__main__":
    sys.exit(main())
