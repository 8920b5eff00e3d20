"""The launcher's ``--episodes N``: seeded episodes over robot_sim's episode queryable once the policy drives.

``EpisodeRunner.poll(statuses)`` is called by the launcher's loop; once a robot reports mode "policy" it starts a
thread that runs the episodes one after another (``training.eval.services.drive_episode``), logs each one's score
and success, then runs ``after(results)`` (the run report's scripted takeover and ego alignment) and sets
``stop``.
"""

from __future__ import annotations

import logging
import os
import threading
from typing import Callable

from shared.keys import Keys
from shared.messages import RobotStatus
from training.eval.services import drive_episode

log = logging.getLogger("ew2d.launcher")


class EpisodeRunner:
    def __init__(self, session, keys: Keys, n: int, seed_base: int, stop: threading.Event,
                 max_steps: int | None = None, after: Callable[[str, list[dict]], None] | None = None):
        self.session, self.keys, self.n, self.seed_base, self.stop = session, keys, n, seed_base, stop
        self.max_steps, self.after = max_steps, after
        self.task = os.environ.get("EW2D_ROBOT_TASK", "open_box")
        self.results: list[dict] = []
        self.finished = False
        self.error = ""
        self._thread: threading.Thread | None = None

    def poll(self, statuses: dict[str, RobotStatus]) -> None:
        if self._thread is None:
            robot = next((r for r, st in statuses.items() if st.mode == "policy"), None)
            if robot is not None:
                self._thread = threading.Thread(target=self._run, args=(robot,), daemon=True, name="episodes")
                self._thread.start()

    def join(self, timeout: float) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def _run(self, robot: str) -> None:
        try:
            for i in range(self.n):
                if self.stop.is_set():
                    return
                r = drive_episode(self.session, self.keys, robot, self.task, self.seed_base + i,
                                  max_steps=self.max_steps)
                self.results.append(r)
                log.info("episode %d/%d (%s, seed %d): score %d/10, success %s, %d steps", i + 1, self.n,
                         self.task, r["seed"], r["score"], "yes" if r["success"] else "no", r["steps"])
            n_ok = sum(r["success"] for r in self.results)
            mean = sum(r["score"] for r in self.results) / max(1, len(self.results))
            log.info("episodes: %d/%d succeeded, mean score %.2f", n_ok, self.n, mean)
            self.finished = True
            if self.after is not None:
                self.after(robot, self.results)
        except Exception as e:  # noqa: BLE001 - reported, and the loop stops with exit 1
            self.error = f"{type(e).__name__}: {e}"
            if self.stop.is_set():  # the loop is stopping (Ctrl-C, --duration): the services went away
                log.info("episodes interrupted: %s", e)
            else:
                log.error("episodes stopped: %s", e)
        finally:
            self.stop.set()
