"""The operator of a DAgger takeover: a recovery plan replayed by the synthetic operator (``services.teleop``),
through the same operator-side takeover as the teleop service (``TakeoverSession``: preview, request against the
robot's tolerances, pre-alignment, anchoring at t_take, Anchored Delta-Cmd of paper eq. (20), Appendix A).

Why the synthetic operator rather than the expert's joint targets sent as teleop commands: the recovery data
should look like what a person's takeover gives (tracker noise, latency, drops, the filter of paper eq. (22),
the IK, and the takeover anchored at the robot's command), and the takeover path must be the real one; sending
the expert's joints directly would skip retargeting and the anchoring, so the collector would test neither.

    op = RecoveryOperator(plan_actions, start_command, SimClock(), OperatorConfig())
    out = op.session.step(op.source.poll())      # each control tick, as ``services.teleop.node`` does

Two-phase (``RecoveryOperator.holding``): the operator first lines up with the robot and takes over holding
still; the recovery is planned once the robot is held (from its state and the command at t_take), and
``begin_motion`` continues the operator's stream with it. A policy that keeps moving until t_take then does not
shift the recovery: by paper eq. (20) the robot follows the operator's motion since t_take, so the plan is
re-expressed as a motion from the operator's still pose (``relative_to``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.hygiene import HygieneConfig, InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import SessionConfig, TakeoverSession
from services.teleop.synthetic import SyntheticConfig, SyntheticOperator, get_synthetic_config
from shared import action_layout as al


class SimClock:
    """Simulated time for a lock-step loop: ``ns()`` for the input side (sources, hygiene), ``s()`` for the
    session and the robot runtime; ``advance(dt)`` once per control tick."""

    def __init__(self, t0_s: float = 1000.0):
        self.t_ns = int(round(t0_s * 1e9))

    def ns(self) -> int:
        return self.t_ns

    def s(self) -> float:
        return self.t_ns * 1e-9

    def advance(self, dt_s: float) -> None:
        self.t_ns += int(round(dt_s * 1e9))

    def sleep(self, _seconds: float) -> None:
        """A lock-step source never waits: time moves only with the ticks."""


@dataclass(frozen=True)
class OperatorConfig:
    synthetic: str = "realistic"  # a name in services.teleop.synthetic.SYNTHETIC_CONFIGS
    operator_id: str = "dagger"
    still_s: float = 0.3  # the operator holds the plan's first pose this long (the takeover happens meanwhile)
    settle_s: float = 0.5  # ... and its last pose this long after it
    seed: int = 0
    dt: float = al.CONTROL_DT

    def __post_init__(self):
        get_synthetic_config(self.synthetic)  # a clear error listing the valid names
        for name in ("still_s", "settle_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")


def synthetic_retargeter(cfg: SyntheticConfig, dt: float) -> Retargeter:
    """The retargeter that reads the synthetic operator back: its tracking frame, glove and pivots (the teleop
    service's ``build_retargeter`` for ``--source synthetic``)."""
    rc = RetargetConfig(frame=cfg.geometry.robot_frame, hands={side: cfg.calibration for side in al.SIDES})
    return Retargeter(rc.with_dt(dt), pivots={side: np.asarray(cfg.geometry.pivot) for side in al.SIDES})


def plan_trajectory(actions: np.ndarray, start_command, still_s: float, settle_s: float,
                    dt: float = al.CONTROL_DT) -> ExpertTrajectory:
    """The operator's motion: still at the robot's command, the plan's commands, still at the last one."""
    a = np.asarray(actions, float).reshape(-1, al.ACTION_DIM)
    start = np.asarray(start_command, float).reshape(1, al.ACTION_DIM)
    n0, n1 = max(1, int(round(still_s / dt))), max(1, int(round(settle_s / dt)))
    end = a[-1:] if len(a) else start
    return ExpertTrajectory.from_actions(np.vstack([np.repeat(start, n0, 0), a, np.repeat(end, n1, 0)]), dt)


def relative_to(traj: ExpertTrajectory, pose: tuple) -> ExpertTrajectory:
    """``traj`` as the same motion started from ``pose`` = (positions, rotations, hands) per side (the world-frame
    deltas of RelPose, paper eq. (7), and of eq. (20) for the hands)."""
    pos, rot, hands = {}, {}, {}
    for side in al.SIDES:
        p0, r0, h0 = pose[0][side], pose[1][side], pose[2][side]
        q, r, h = traj.positions[side], traj.rotations[side], traj.hands[side]
        pos[side] = p0 + (q - q[0])
        rot[side] = r @ r[0].T @ r0
        hands[side] = np.clip(h0 + (h - h[0]), 0.0, 1.0)
    return ExpertTrajectory(traj.dt, pos, rot, hands)


class RecoveryOperator:
    """A ``SyntheticOperator`` on the plan and the ``TakeoverSession`` it feeds (auto-requesting: no buttons)."""

    def __init__(self, actions: np.ndarray, start_command, clock: SimClock, config: OperatorConfig = OperatorConfig(),
                 session_config: SessionConfig | None = None, hold_s: float | None = None):
        self.config = config
        syn = get_synthetic_config(config.synthetic)
        self.trajectory = (plan_trajectory(actions, start_command, config.still_s, config.settle_s, config.dt)
                           if hold_s is None else plan_trajectory(np.zeros((0, al.ACTION_DIM)), start_command,
                                                                  hold_s, 0.0, config.dt))
        self.source = SyntheticOperator(self.trajectory, syn, config.seed, clock=clock.ns, sleep=clock.sleep,
                                        operator_id=config.operator_id)
        sc = session_config or SessionConfig(operator_id=config.operator_id, auto_request=True, dt=config.dt)
        self.session = TakeoverSession(synthetic_retargeter(syn, config.dt), InputHygiene(HygieneConfig(),
                                                                                          clock=clock.ns),
                                       sc, clock=clock.s)

        self.clock, self.moving = clock, hold_s is None

    @classmethod
    def holding(cls, command, clock: SimClock, config: OperatorConfig = OperatorConfig(), hold_s: float = 10.0
                ) -> "RecoveryOperator":
        """An operator lined up with the robot's ``command``, holding still up to ``hold_s`` (to take over)."""
        return cls(np.zeros((0, al.ACTION_DIM)), command, clock, config, hold_s=hold_s)

    def begin_motion(self, actions: np.ndarray, command_take) -> None:
        """Continue with ``actions`` (the plan from the robot's command at t_take), from the operator's still pose,
        as a new packet stream (a fresh synthetic stream: the hygiene starts its sequence afresh)."""
        still = {s: self.trajectory.at(s, 0.0) for s in al.SIDES}
        plan = plan_trajectory(actions, command_take, 0.0, self.config.settle_s, self.config.dt)
        self.trajectory = relative_to(plan, tuple({s: still[s][i] for s in al.SIDES} for i in range(3)))
        self.source = SyntheticOperator(self.trajectory, get_synthetic_config(self.config.synthetic),
                                        self.config.seed + 1, clock=self.clock.ns, sleep=self.clock.sleep,
                                        operator_id=self.config.operator_id)
        self.moving = True

    @property
    def done(self) -> bool:
        """Every packet of the motion has been delivered."""
        return self.moving and self.source.done
