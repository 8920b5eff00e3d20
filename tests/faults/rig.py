"""Process rig of the fault tests: a router, the MuJoCo robot_sim service and the inference service serving an
untrained test-tiny checkpoint (48 x 64 cameras rendered at 10 Hz: cheap on shared cores), every one a real OS
process, and a test-side bus client that keeps every observation, status, takeover event and chunk.

The robot's safe stop is set past the longest outage a test causes (``--stop-after-s 30``): the inference service
serves robots in idle / policy / hold / teleop, not a stopped one (a stopped robot waits for a reset, by design),
so "the loop recovers" means the restart falls inside the watchdog's hold. Hold -> safe stop is covered by the
teleop kill tests (``tests/teleop``)."""

from __future__ import annotations

import os
import signal
import threading
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field

from shared.bus import Subscriber
from shared.messages import ActionChunk
from tests.conftest import router_env, spawn, start_router, stop, wait_line
from tests.robot_sim.bus_client import KEYS, Collector, client

ROBOT = "fault0"
HOLD_AFTER_S = 0.2
ROBOT_FLAGS = ("--robot-id", ROBOT, "--image-height", "48", "--image-width", "64", "--camera-hz", "10",
               "--status-hz", "30", "--no-http", "--hold-after-s", str(HOLD_AFTER_S), "--stop-after-s", "30")
RENDER_ENV = {"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}


def counter(col: Collector, name: str) -> int:
    """The robot's latest counter (inside ``col.wait`` predicates, which hold the lock)."""
    return col.status[-1].counters.get(name, 0) if col.status else 0


def counter_now(col: Collector, name: str) -> int:
    with col.lock:
        return counter(col, name)


class ChunkLog:
    """Every ActionChunk published for the robot, as the test client received it."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.chunks: list[ActionChunk] = []
        self._sub = Subscriber(session, KEYS.robot_chunk(ROBOT), ActionChunk, self._add)

    def _add(self, msg, _key):
        with self.lock:
            self.chunks.append(msg)

    def snapshot(self) -> list[ActionChunk]:
        with self.lock:
            return list(self.chunks)

    def close(self):
        self._sub.close()


@dataclass
class Stack:
    router_port: int
    service_port: int  # where the services connect: the router, or a relay in front of it
    checkpoint: str
    procs: dict = field(default_factory=dict)
    col: Collector | None = None
    chunks: ChunkLog | None = None
    session: object = None
    url: str = ""  # the inference HTTP URL when started with inference_http

    @property
    def service_env(self) -> dict[str, str]:
        return {**router_env(self.service_port), **RENDER_ENV}

    def start_router(self):
        self.procs["router"] = start_router(self.router_port)

    def start_inference(self, *flags: str, http: bool = False) -> str:
        """The inference service (instance ``faults``); the HTTP URL when ``http``, else ''."""
        args = ("--checkpoint", self.checkpoint, "--device", "cpu", "--instance", "faults",
                *(("--port", "0") if http else ("--no-http",)), *flags)
        proc = self.procs["inference"] = spawn("services.inference", *args, env=self.service_env)
        line = wait_line(proc, "READY", timeout=120)
        return line.split()[1] if http else ""

    def kill(self, name: str) -> None:
        """SIGKILL: no clean shutdown, no release, no liveliness undeclare."""
        proc = self.procs.pop(name)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        stop(proc)

    def policy_driving(self, min_accepted: int = 3, timeout: float = 90.0) -> int:
        """Wait for the policy driving the robot; its chunks_accepted then."""
        st = self.col.wait(lambda c: c.status[-1] if c.status and c.status[-1].mode == "policy"
                           and counter(c, "chunks_accepted") >= min_accepted else None, timeout,
                           "the policy driving the robot")
        return st.counters["chunks_accepted"]

    def alive(self) -> dict[str, int | None]:
        return {n: p.poll() for n, p in self.procs.items()}


@contextmanager
def running_stack(port: int, checkpoint: str, *, service_port: int | None = None, inference_http: bool = False,
                  before_services=None):
    """Router on ``port`` + robot_sim + inference (connected to ``service_port``, default the router); the test
    client connects to the router directly. ``before_services(stack)`` runs once the router is up."""
    stack = Stack(port, service_port or port, str(checkpoint))
    with ExitStack() as es:
        es.callback(lambda: [stop(p) for p in reversed(list(stack.procs.values()))])
        stack.start_router()
        if before_services is not None:
            before_services(stack)
        stack.procs["robot_sim"] = spawn("services.robot_sim", *ROBOT_FLAGS, env=stack.service_env)
        stack.url = stack.start_inference(http=inference_http)
        wait_line(stack.procs["robot_sim"], "READY", timeout=120)
        stack.session, stack.col = es.enter_context(client(f"tcp/127.0.0.1:{port}", ROBOT))
        stack.chunks = ChunkLog(stack.session)
        es.callback(stack.chunks.close)
        yield stack
