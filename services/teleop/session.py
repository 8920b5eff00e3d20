"""The operator side of takeover (transport-free, clock injected): what the teleop loop sends each control tick.

``TakeoverSession.step(packets)`` runs once per robot control tick: packets -> ``InputHygiene`` (validation, the
tracking gate) -> ``Retargeter`` -> ``Output(command, events)``; the node publishes ``command`` as a JointCommand
on ``cmd/teleop`` and each event as a TakeoverEvent. What comes back from the robot goes in through
``on_observation`` (its executed command) and ``on_event`` (its decisions); ``request()`` / ``release()`` are the
operator's wishes from HTTP (buttons ``engage`` / ``release`` in the packets do the same). ``calibration`` runs
the controller-pivot routine (``calibration_routine.CalibrationControl``: ``POST /v1/calibration`` or the
``calibrate`` button) while the robot is not held; no takeover is requested while it runs.

Phases (``phase``):

    idle        no robot command or no good input yet (or since a release by tracking loss): nothing is sent
    preview     arms anchored at the robot's command at t0 (``Retargeter.start``, paper eq. (7), Appendix A), the
                operator's relative motion streamed as the preview; the robot only stores it (its mux executes
                teleop commands only while engaged) and judges a request against it
    requested   ``request`` sent with the preview just before it; waiting for ``engaged`` / ``rejected``; nothing
                is sent meanwhile (a preview arriving after the robot engaged would be executed as a command)
    anchoring   ``engaged``: waiting for the robot's first observation in mode teleop, whose ``last_command`` is the
                robot's command at t_take (it holds it until our first command); nothing is sent meanwhile
    engaged     Anchored Delta-Cmd (``Retargeter.take_over``, paper eq. (20), Appendix A): the first command is
                the robot's command exactly, then the operator's motion since t_take

    idle -> preview -> requested -> anchoring -> engaged -> (release: button / HTTP) -> preview
    requested -(rejected: reason kept in ``last_reason``, retry after ``retry_after_s``)-> preview
    any -(hygiene RELEASE: prolonged tracking loss)-> released sent if the robot was held -> idle

While the hygiene holds (a gap longer than its budget), ``engaged`` re-sends the last safe command every tick; the
preview stops. ``auto_request`` sends a request whenever the preview is within the tolerances of the robot's
command (the mux's own check), for operators without buttons (the synthetic one). Such an operator cannot see
the robot either: with ``auto_request``, a preview misaligned for ``realign_after_s`` (a policy moved the robot
since t0) is re-anchored at the robot's current command, hands included (eq. (20)), as a person lines their hands up with the robot before
pressing engage (paper Appendix A, pre-alignment); the takeover itself is anchored at t_take either way.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, NamedTuple

import numpy as np

from services.teleop.calibration_routine import CalibrationControl
from services.teleop.hygiene import Decision, InputHygiene
from services.teleop.packet import OperatorPacket
from services.teleop.retarget import Retargeter
from shared import action_layout as al

PHASES = ("idle", "preview", "requested", "anchoring", "engaged")
HELD = ("requested", "anchoring", "engaged")  # the robot may be ours: a tracking-loss release must be sent


@dataclass(frozen=True)
class SessionConfig:
    operator_id: str = "operator"
    arm_tolerance: float = 0.35  # rad: the robot's takeover tolerance (auto_request asks only within it)
    hand_tolerance: float = 0.35  # normalised
    auto_request: bool = False  # request whenever aligned (no buttons needed)
    realign_after_s: float = 1.0  # auto_request only: re-anchor a preview misaligned this long
    retry_after_s: float = 1.0  # after a rejection or an unanswered request
    reply_timeout_s: float = 1.0  # a request unanswered this long is given up (counted)
    request_wait_s: float = 1.0  # an operator's request waits this long for a usable preview (input held, no
    # robot command yet), then expires with a reason (counted): never dropped silently
    anchor_timeout_s: float = 0.5  # no teleop-mode observation this long after engaged: anchor at the latest one
    button_threshold: float = 0.5  # a button value at or above this is pressed
    dt: float = al.CONTROL_DT  # the robot's control period
    calibration_file: str | None = None  # where the pivot routine's result is kept (None: memory only)
    rate_scale: float = 0.99  # engaged commands move at most rate_scale * MAX_RATE * dt per tick (the robot's
    # safety layer allows 1.0: a margin for the float32 of the message, so its limiter never has to act)


class Output(NamedTuple):
    command: np.ndarray | None  # (24,) to send on cmd/teleop this tick, or None
    events: tuple[tuple[str, str], ...]  # (kind, reason) TakeoverEvents to send: "request" | "released"


def misalignment(command: np.ndarray, preview: np.ndarray, arm_tol: float, hand_tol: float) -> str:
    """The first group where ``preview`` is farther from ``command`` than its tolerance ('' when aligned)."""
    for group in al.GROUPS:
        tol = arm_tol if group.kind == "arm" else hand_tol
        diff = np.abs(np.asarray(preview)[group.slice] - np.asarray(command)[group.slice])
        if diff.max() > tol:
            return f"{al.NAMES[group.slice.start + int(np.argmax(diff))]} off by {diff.max():.3f} (tolerance {tol})"
    return ""


class TakeoverSession:
    def __init__(self, retargeter: Retargeter, hygiene: InputHygiene, config: SessionConfig = SessionConfig(),
                 clock: Callable[[], float] = time.monotonic):
        self.retargeter, self.hygiene, self.config, self.clock = retargeter, hygiene, config, clock
        self.phase = "idle"
        self.counters: collections.Counter[str] = collections.Counter()
        self.last_reason = ""  # the robot's last rejection (or why the session released)
        self.robot_command: np.ndarray | None = None  # the robot's latest executed command
        self.robot_mode = ""
        self.preview: np.ndarray | None = None
        self.decision: Decision | None = None  # the hygiene's, this tick
        self._obs_count = 0
        self._mode = ""  # robot_mode as of this tick
        self._since = 0.0  # when the current phase began
        self._retry_at = -np.inf
        self._anchor_after = 0  # observation count at ``engaged``
        self._realign = False  # the next preview anchors hands too (auto_request's line-up)
        self._request_since: float | None = None  # an operator's request not yet sent (HTTP / button)
        self._wishes: collections.deque[str] = collections.deque()  # "request" / "release" (any thread)
        self._events: collections.deque[tuple[str, str]] = collections.deque()  # robot decisions (any thread)
        self._buttons: dict[str, bool] = {}
        self._sent: np.ndarray | None = None  # the last engaged command
        self._limit = config.rate_scale * al.MAX_RATE * config.dt
        self._lock = threading.Lock()
        self.calibration = CalibrationControl(config.operator_id, clock, config.calibration_file)

    # ---- inputs from the robot and the operator (any thread)
    def on_observation(self, last_command, mode: str) -> None:
        with self._lock:
            self.robot_command = np.asarray(last_command, np.float64).copy()
            self.robot_mode = mode
            self._obs_count += 1

    def on_event(self, kind: str, operator_id: str, reason: str = "") -> None:
        """A robot decision (``engaged`` / ``rejected`` / ``released``); other operators' are ignored."""
        if operator_id == self.config.operator_id and kind in ("engaged", "rejected", "released"):
            with self._lock:
                self._events.append((kind, reason))

    def request(self) -> None:
        with self._lock:
            self._wishes.append("request")

    def release(self) -> None:
        with self._lock:
            self._wishes.append("release")

    # ---- the control tick
    def step(self, packets: Iterable[OperatorPacket]) -> Output:
        d = self.decision = self.hygiene.step(packets)
        now = self.clock()
        with self._lock:
            wishes, self._wishes = list(self._wishes), collections.deque()
            events, self._events = list(self._events), collections.deque()
            robot, obs_count, self._mode = self.robot_command, self._obs_count, self.robot_mode
        wishes += self._pressed(d.packet)
        self._keep_request(wishes, now)
        out: list[tuple[str, str]] = []
        for kind, reason in events:
            self._robot_decided(kind, reason, now, obs_count)
        self._calibrate(wishes, d, now)
        if d.state == "released":
            if self.phase in HELD:
                out.append(("released", "tracking lost"))
                self.last_reason = "released: tracking lost"
                self.counters["released_tracking"] += 1
            self._enter("idle", now)
            self.hygiene.rearm()
            return Output(None, tuple(out))
        if self.phase == "idle" and d.inputs is not None and robot is not None:
            if self._realign:  # arms and hands anchored at the robot's command (eq. (20)): lined up exactly
                self.preview, self._realign = self.retargeter.take_over(robot, d.inputs).action, False
            else:
                self.preview = self.retargeter.start(robot, d.inputs).action
            self._enter("preview", now)
            return Output(self.preview, ())
        if "release" in wishes and self.phase in HELD:
            return self._released_by_operator(now)
        if self.phase == "anchoring":
            return self._anchor(d.inputs, robot, obs_count, now)
        if self.phase == "engaged":
            if d.inputs is None:  # HOLD: the last safe command again
                self.counters["held"] += 1
                return Output(self._sent.copy(), ())
            self.counters["commands"] += 1
            return Output(self._rate_limited(self.retargeter.step(d.inputs).action), ())
        if self.phase in ("preview", "requested") and d.inputs is not None:
            waiting = self.phase == "requested"
            self.preview = self.retargeter.step(d.inputs).action
            if self.phase == "requested" and now - self._since > self.config.reply_timeout_s:
                self.counters["request_timeouts"] += 1
                self._retry_at = now + self.config.retry_after_s
                self._enter("preview", now)
            if self.phase == "preview" and robot is not None and self._should_request(robot, now):
                self.counters["requests"] += 1
                self._request_since = None
                self._enter("requested", now)
                out.append(("request", ""))
            if waiting and self.phase == "requested":  # the robot judges the preview sent with the request; a
                return Output(None, tuple(out))  # later one reaching it after it engaged would be executed
            return Output(self.preview, tuple(out))
        return Output(None, ())

    # ---- helpers
    def _calibrate(self, wishes: list[str], d: Decision, now: float) -> None:
        """The pivot routine (``calibration_routine``): on success the new pivots are used from the next sample,
        and a preview is re-anchored (its filters and anchor were made with the old pivot)."""
        if "calibrate" in wishes and not self.calibration.running:
            self.calibration.start()
        result = self.calibration.tick(d.packet, now, self.phase in HELD)
        if result is None:
            return
        for side, cal in result.items():
            self.retargeter.set_pivot(side, cal.rho)
        self.counters["calibrations"] += 1
        if self.phase == "preview":
            self._enter("idle", now)

    def _should_request(self, robot: np.ndarray, now: float) -> bool:
        if self.calibration.running:
            return False  # the hand is turning about the wrist: not an operator ready to take over
        if self._request_since is not None:
            return True
        c = self.config
        if not c.auto_request or now < self._retry_at:
            return False
        if not misalignment(robot, self.preview, c.arm_tolerance, c.hand_tolerance):
            return True
        if now - self._since >= c.realign_after_s:  # line up with the robot where it is now, hands included
            self.counters["realigned"] += 1
            self._realign = True
            self._enter("idle", now)
        return False

    def _keep_request(self, wishes: list[str], now: float) -> None:
        """An operator's request (HTTP or the engage button) stays pending until a tick with a usable preview sends
        it: one landing on a tick where the input is held or the preview is not up yet is not lost. A release
        cancels it; past ``request_wait_s`` it expires, counted, with the reason in ``last_reason``."""
        if "request" in wishes and self._request_since is None:
            self._request_since = now
        if self._request_since is None:
            return
        if "release" in wishes or self.phase in HELD:
            self._request_since = None
        elif now - self._request_since > self.config.request_wait_s:
            self._request_since = None
            self.counters["requests_expired"] += 1
            self.last_reason = (f"request expired: no usable operator input or robot command for "
                                f"{self.config.request_wait_s:.1f} s (phase {self.phase})")

    def _robot_decided(self, kind: str, reason: str, now: float, obs_count: int) -> None:
        self.counters[f"robot_{kind}"] += 1
        if kind == "engaged" and self.phase in ("requested", "preview"):
            self._anchor_after = obs_count
            self._enter("anchoring", now)
        elif kind == "rejected" and self.phase == "requested":
            self.last_reason = f"rejected: {reason}"
            self._retry_at = now + self.config.retry_after_s
            if reason.startswith("not aligned"):  # the robot moved since the preview's t0 (a policy drove it):
                self.counters["realigned"] += 1  # line the preview up with it, hands too, for the next press
                self._realign = True
                self._enter("idle", now)
            else:
                self._enter("preview", now)
        elif kind == "released" and self.phase in HELD:  # the robot let go (episode reset, another reason)
            self.last_reason = f"released by the robot: {reason}" if reason else "released by the robot"
            self._enter("idle", now)  # re-anchor the preview at the robot's new command

    def _anchor(self, inputs, robot, obs_count: int, now: float) -> Output:
        fresh = obs_count > self._anchor_after and self._mode == "teleop"
        if inputs is None or robot is None or not (fresh or now - self._since > self.config.anchor_timeout_s):
            return Output(None, ())
        cmd = self.retargeter.take_over(robot, inputs).action  # = the robot's command at t_take
        self._sent = cmd.copy()
        self.counters["engagements"] += 1
        self.last_reason = ""
        self._enter("engaged", now)
        return Output(cmd, ())

    def _rate_limited(self, cmd: np.ndarray) -> np.ndarray:
        """At most rate_scale * MAX_RATE * dt from the last command sent (the retargeter's IK already keeps the
        arms within it; hand commands by eq. (20) follow the glove as fast as it moves)."""
        step = np.clip(cmd - self._sent, -self._limit, self._limit)
        self.counters["rate_limited"] += bool(np.any(step != cmd - self._sent))
        self._sent = self._sent + step
        return self._sent.copy()

    def _released_by_operator(self, now: float) -> Output:
        self.counters["released_operator"] += 1
        self._retry_at = now + self.config.retry_after_s  # auto_request must not take it straight back
        self._enter("preview", now)  # the preview goes on from the command the operator left the robot at
        return Output(None, (("released", "operator"),))

    def _pressed(self, packet: OperatorPacket | None) -> list[str]:
        """Rising edges of the ``engage`` / ``release`` / ``calibrate`` buttons."""
        out = []
        buttons = {} if packet is None else packet.buttons
        for name, wish in (("engage", "request"), ("release", "release"), ("calibrate", "calibrate")):
            down = float(buttons.get(name, 0.0)) >= self.config.button_threshold
            if down and not self._buttons.get(name, False):
                out.append(wish)
            self._buttons[name] = down
        return out

    def _enter(self, phase: str, now: float) -> None:
        self.phase, self._since = phase, now

    def stats(self) -> dict:
        return {"phase": self.phase, "last_reason": self.last_reason, "robot_mode": self.robot_mode,
                "calibration": self.calibration.status(),
                **{k: int(v) for k, v in sorted(self.counters.items())}}


@dataclass
class ServiceState:
    """What the HTTP side reads: the loop's phase and its newest snapshot (takeover, hygiene, source), written
    by the control loop once per tick."""

    robot_id: str
    operator_id: str
    source: str
    loop: str = "waiting_for_bus"  # waiting_for_bus | running | stopped
    _snapshot: dict = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def update(self, snapshot: dict) -> None:
        with self._lock:
            self._snapshot = snapshot

    def snapshot(self) -> dict:
        with self._lock:
            return dict(self._snapshot)

    @property
    def phase(self) -> str:
        return self.snapshot().get("takeover", {}).get("phase", "idle")
