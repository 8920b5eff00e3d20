"""Failure detection on the task-status stream of a policy rollout (pure logic: no simulator, no transport).

A ``FailureDetector`` is fed one ``TaskSample`` per control tick (or per status message; ``step`` is the episode
step, so a stream that skips ticks works too) and fires once with a ``Failure`` naming the first rule that holds:

- ``stalled``: the score (the latched subtask points, and the set of latched subtasks) has not changed for
  ``stall_s`` seconds of episode time;
- ``dropped``: the task's object was grasped (the subtask whose condition needs it held has latched, or the
  object was seen held for ``grasp_confirm_s``), the next subtask is not done, and the object has not been held
  for ``drop_s`` (it fell, or it was let go somewhere that is not the goal);
- ``out_of_order``: the robot touches the task's object while a subtask ordered before ``hold_subtask`` has not
  latched (open_box: the right hand reaches the toy while the lid is not open yet -- traced, a policy that knocked
  the toy about inside a half-open box and then carried nothing to the pad; the expert never touches it early);
- ``blocked``: an arm is stopped short of its command -- the palm where the commanded joints put it is more than
  ``blocked_m`` from where the measured joints put it for ``blocked_s`` seconds (``TaskSample.arm_gap_m``; no rule
  without it). Traced on the shipped open_box policy: most of its failures at score 4 are a right hand whose finger
  lands on the box's back-wall rim 4-5 cm above the grasp height; the arm keeps commanding the grasp height, the
  hand closes on nothing "on time", lifts and holds still -- the stall rule saw it 10 s later. The scripted expert
  with operator variation holds at most 0.047 m for 0.5 s (open_box, 24 seeds, all solved: it presses its fingers
  onto the box floor; pick_place 0.037 m over 12); the stuck policy 0.07-0.08 m;
- ``timeout``: ``timeout_fraction`` of the task's ``max_steps`` have passed without success.

Nothing fires after success. ``DETECTOR_CONFIGS`` holds per-task defaults; ``detector_config(task)`` lists the
valid names on a miss.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping

from shared.action_layout import CONTROL_DT

REASONS = ("stalled", "dropped", "out_of_order", "blocked", "timeout")


@dataclass(frozen=True)
class DetectorConfig:
    stall_s: float = 4.0  # no score progress this long -> stalled
    drop_s: float = 0.5  # the grasped object not held this long -> dropped
    grasp_confirm_s: float = 0.3  # held this long counts as grasped (before the hold subtask latches)
    timeout_fraction: float = 0.5  # of max_steps without success -> timeout
    blocked_m: float = 0.06  # commanded-vs-measured palm distance beyond this ...
    blocked_s: float = 0.5  # ... for this long -> blocked
    hold_subtask: str | None = None  # the subtask whose condition needs the object held (None: no drop rule)
    dt: float = CONTROL_DT  # seconds per episode step
    rules: tuple[str, ...] = REASONS  # the rules that may fire

    def __post_init__(self):
        for name in ("stall_s", "drop_s", "grasp_confirm_s", "dt", "blocked_m", "blocked_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not 0.0 < self.timeout_fraction <= 1.0:
            raise ValueError(f"timeout_fraction: must be in (0, 1], got {self.timeout_fraction}")
        bad = [r for r in self.rules if r not in REASONS]
        if bad or not self.rules:
            raise ValueError(f"rules: a non-empty subset of {REASONS}, got {self.rules}")

    def with_(self, **changes) -> "DetectorConfig":
        return replace(self, **changes)


# Set from the scripted expert with operator variation (12 seeds per task, measured): its longest wait between
# subtask latches is 4.7 s (pick_place) and 6.9 s (open_box), and it finishes by 329 of 330 / 603 of 900 steps.
# stall_s is 1.5x that wait and the timeout leaves the expert's slowest finish, so the detector does not fire on
# a demonstrator doing the task (tested) -- earlier values (3 s / 5 s, timeout at 0.5) fired on the expert itself.
DETECTOR_CONFIGS: dict[str, DetectorConfig] = {
    "pick_place": DetectorConfig(stall_s=7.0, timeout_fraction=1.0, hold_subtask="grasp_lift"),
    "open_box": DetectorConfig(stall_s=10.0, timeout_fraction=0.8, hold_subtask="take_out"),
}


def detector_config(task: str) -> DetectorConfig:
    try:
        return DETECTOR_CONFIGS[task]
    except KeyError:
        raise KeyError(f"no detector config for task {task!r}; valid: {', '.join(sorted(DETECTOR_CONFIGS))}") from None


@dataclass(frozen=True)
class TaskSample:
    """What the detector sees of one tick: the task status (``MujocoRobot.task_status()``: step, score, success,
    latched subtasks in order), whether the robot holds the task's object now, and the largest distance over the
    arms between the palm at the commanded and at the measured joints [m] (``scene.arm_gap``; None: unknown)."""

    step: int
    score: int
    success: bool
    subtasks: Mapping[str, bool] = field(default_factory=dict)
    held: bool | None = None
    arm_gap_m: float | None = None

    @classmethod
    def from_status(cls, status: Mapping, held: bool | None = None, arm_gap_m: float | None = None) -> "TaskSample":
        """From a task-status dict (the robot's ``task_status()`` or the episode API's status reply)."""
        for name in ("step", "score", "success", "subtasks"):
            if name not in status:
                raise ValueError(f"status.{name}: missing (got keys {sorted(status)})")
        gap = arm_gap_m if arm_gap_m is not None else status.get("arm_gap_m")
        if gap is not None and (isinstance(gap, bool) or not isinstance(gap, (int, float)) or not gap >= 0):
            raise ValueError(f"status.arm_gap_m: a distance >= 0 in metres or null, got {gap!r}")
        return cls(int(status["step"]), int(status["score"]), bool(status["success"]), dict(status["subtasks"]),
                   held if held is not None else status.get("held"), None if gap is None else float(gap))


@dataclass(frozen=True)
class Failure:
    reason: str  # one of REASONS
    step: int  # the episode step it fired at
    detail: str


class FailureDetector:
    def __init__(self, config: DetectorConfig, max_steps: int):
        if max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        self.config, self.max_steps = config, int(max_steps)
        self.reset()

    def reset(self) -> None:
        self.failure: Failure | None = None
        self._progress: tuple | None = None  # (score, latched subtasks) last seen changing
        self._progress_step = 0
        self._held_since: int | None = None  # step the current hold began
        self._grasped = False
        self._last_held: int | None = None  # last step the object was held (after the grasp)
        self._gap_since: int | None = None  # step the arm gap first exceeded blocked_m (this time)

    def update(self, s: TaskSample) -> Failure | None:
        """Feed one sample; the Failure the first time a rule holds (and the same one after), else None."""
        if self.failure is not None or s.success:
            return self.failure
        c, rules = self.config, self.config.rules
        progress = (s.score, tuple(k for k, v in s.subtasks.items() if v))
        if progress != self._progress:
            self._progress, self._progress_step = progress, s.step
        self._track_hold(s)
        if "dropped" in rules and self._dropped(s):
            held_ago = (s.step - self._last_held) * c.dt
            return self._fire("dropped", s, f"the object has not been held for {held_ago:.2f} s after the grasp "
                                            f"(score {s.score})")
        early = self._not_yet_done(s) if "out_of_order" in rules and s.held else []
        if early:
            return self._fire("out_of_order", s, f"the object touched before {', '.join(early)} (score {s.score})")
        if "blocked" in rules and self._blocked(s):
            return self._fire("blocked", s, f"an arm {s.arm_gap_m:.3f} m short of its command since step "
                                            f"{self._gap_since} (> {c.blocked_m:g} m for >= {c.blocked_s:g} s; "
                                            f"score {s.score})")
        if "stalled" in rules and (s.step - self._progress_step) * c.dt >= c.stall_s:
            return self._fire("stalled", s, f"score {s.score} unchanged since step {self._progress_step} "
                                            f"({(s.step - self._progress_step) * c.dt:.2f} s >= {c.stall_s} s)")
        if "timeout" in rules and s.step >= c.timeout_fraction * self.max_steps:
            return self._fire("timeout", s, f"step {s.step} >= {c.timeout_fraction:g} x {self.max_steps} max steps "
                                            f"without success (score {s.score})")
        return None

    def _track_hold(self, s: TaskSample) -> None:
        c = self.config
        if s.held:
            self._held_since = s.step if self._held_since is None else self._held_since
            if (s.step - self._held_since) * c.dt >= c.grasp_confirm_s:
                self._grasped = True
        else:
            self._held_since = None
        if c.hold_subtask is not None and s.subtasks.get(c.hold_subtask):
            self._grasped = True
        if self._grasped and (s.held or self._last_held is None):
            self._last_held = s.step

    def _blocked(self, s: TaskSample) -> bool:
        c = self.config
        if s.arm_gap_m is None or s.arm_gap_m <= c.blocked_m:
            self._gap_since = None
            return False
        self._gap_since = s.step if self._gap_since is None else self._gap_since
        return (s.step - self._gap_since) * c.dt >= c.blocked_s

    def _around_hold(self, s: TaskSample) -> tuple[list[str], list[str]]:
        """The subtasks ordered before and after the hold subtask (both empty when it is not among them)."""
        names = list(s.subtasks)
        if self.config.hold_subtask not in names:
            return [], []
        i = names.index(self.config.hold_subtask)
        return names[:i], names[i + 1:]

    def _not_yet_done(self, s: TaskSample) -> list[str]:
        """The subtasks ordered before the hold subtask that have not latched."""
        return [n for n in self._around_hold(s)[0] if not s.subtasks[n]]

    def _dropped(self, s: TaskSample) -> bool:
        c = self.config
        if not self._grasped or s.held is None or s.held or c.hold_subtask is None:
            return False
        later = self._around_hold(s)[1]
        if later and all(s.subtasks[n] for n in later):
            return False  # placed: letting go was the point
        return (s.step - self._last_held) * c.dt >= c.drop_s

    def _fire(self, reason: str, s: TaskSample, detail: str) -> Failure:
        self.failure = Failure(reason, s.step, detail)
        return self.failure
