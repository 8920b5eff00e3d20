"""Recovery plans: the scripted expert planned from where a policy left the scene, tried in a shadow simulator
first, so the operator only replays a plan that works from this state.

``Expert(robot)`` plans from the robot's current state and the objects' poses, and its plans read the scene
as they go (the lid's pull is what is left of its travel, a pick goes to where the object lies now). What they
do not handle is a hand still closed on something, or an object lying where the plan's approach sweeps it away.
So ``plan_recovery`` tries strategies in order on a shadow copy of the scene (``scene.restore``) and keeps the
first whose expert run reaches success within the budget:

- ``direct``: the task's expert plan from the robot's command (not the measured joints: the takeover anchors at
  the command, paper eq. (20), Appendix A, so the operator's motion must start from it);
- ``carry``: only while the robot holds the task's object (a policy grasped it but stalled or lost its way):
  the hand keeps it, lifts it straight up and places it as the plan's last moves do (the other arm rests);
- ``retreat``: both hands open and both palms rise ``RETREAT_M`` first (letting go of a lid handle or of an
  object the policy holds badly), then the expert plan from there.

When none succeeds the plan is returned with ``ok`` False and what the best try reached: the collector records
that the recovery cannot apply instead of handing the operator a motion that fails.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from services.robot_sim.expert import ARM_SLICES, HAND_SLICES, Expert
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.tasks import open_box, open_box_plan, pick_place, plans
from services.robot_sim.tasks.grasp import place
from services.robot_sim.tasks.script import HAND_OPEN, ArmScript, Waypoint
from shared import action_layout as al
from training.dagger.scene import SceneState, object_held, restore

STRATEGIES = ("direct", "carry", "retreat")
RETREAT_M = 0.08
TAIL_S = 0.5  # the plan goes on this long past success (the hand leaves the object) before the release


@dataclass(frozen=True, eq=False)
class RecoveryPlan:
    ok: bool
    strategy: str  # the strategy of ``actions`` (the successful one, or the best failed one)
    actions: np.ndarray  # (T, 24) the expert's commands from the state on, as the shadow executed them
    success_step: int  # index into ``actions`` where the shadow's task succeeded (-1: never)
    score: int  # the shadow's score at the end
    tried: tuple[str, ...]
    detail: str


def expert_from(robot: MujocoRobot, q_start: np.ndarray, scripts: dict | None = None) -> Expert:
    """An ``Expert`` on ``robot`` whose plan starts at ``q_start`` (the robot's command), with the task's
    scripts, or ``scripts`` ({side: [Waypoint, ...]}) instead."""
    e = Expert(robot)
    q = al.clip(np.asarray(q_start, float))
    e.q_cmd = q.copy()
    starts = {s: (e.kin[s].fk(q[ARM_SLICES[s]]), q[HAND_SLICES[s]]) for s in al.SIDES}
    wps = scripts if scripts is not None else plans.make(robot.task.name, e.scene, starts)
    e.scene.scripts = {s: ArmScript(w, *starts[s]) for s, w in wps.items()}
    return e


def _rise(dz: float):
    def pose(scene) -> pin.SE3:
        cur = scene.current_pose
        return pin.SE3(cur.rotation, cur.translation + np.array([0.0, 0.0, dz]))
    return pose


# per task: (lift to z, object centre height when placed, carry height) of the plan's place moves
CARRY = {"pick_place": (0.14, pick_place.BLOCK_HALF[2], 0.14),
         "open_box": (open_box.WALL_H + open_box.TOY_HALF[2] + 0.12, open_box.TOY_HALF[2], open_box_plan.CARRY_Z)}
HELD = {"open_box": open_box_plan.HELD}  # the body the place moves aim at the pad (pick_place aims the palm)


def _raised_to(z: float):
    def pose(scene) -> pin.SE3:
        cur = scene.current_pose
        return pin.SE3(cur.rotation, np.array([cur.translation[0], cur.translation[1], max(z, cur.translation[2])]))
    return pose


def carry_scripts(task: str) -> dict:
    """The right hand keeps what it holds, lifts and places it on the pad; the left rests."""
    if task not in CARRY:
        raise KeyError(f"no carry moves for task {task!r}; valid: {', '.join(sorted(CARRY))}")
    lift_z, rest_z, carry_z = CARRY[task]
    pad = lambda s: s.task.pad_xy(s.robot.data)  # noqa: E731
    return {"left": [Waypoint(0.5, None, None, "rest")],
            "right": [Waypoint(1.0, _raised_to(lift_z), None, "lift"),
                      *place(pad, rest_z, carry_z, body=HELD.get(task))]}


def retreat_scripts() -> dict:
    return {s: [Waypoint(0.5, None, HAND_OPEN, "let_go"), Waypoint(0.7, _rise(RETREAT_M), None, "rise")]
            for s in al.SIDES}


def _run(shadow: MujocoRobot, expert: Expert, actions: list, budget: int, tail: int) -> int:
    """Step the expert until its script ends, the budget is spent or ``tail`` steps past success."""
    success_at = -1
    while len(actions) < budget and not expert.done:
        actions.append(np.asarray(shadow.send_joint_target(expert.act()), float))
        if success_at < 0 and shadow.task_status()["success"]:
            success_at = len(actions) - 1
        if success_at >= 0 and len(actions) - 1 - success_at >= tail:
            break
    return success_at


def try_strategy(shadow: MujocoRobot, state: SceneState, strategy: str, budget: int, tail: int
                 ) -> tuple[list, int]:
    restore(shadow, state)
    if not shadow.is_connected:
        shadow.connect()
    actions: list[np.ndarray] = []
    q = np.asarray(state.command, float)
    if shadow.task_status()["success"]:
        return actions, 0
    if strategy == "carry":
        if not object_held(shadow):
            return actions, -1
        return actions, _run(shadow, expert_from(shadow, q, carry_scripts(state.task)), actions, budget, tail)
    if strategy == "retreat":
        _run(shadow, expert_from(shadow, q, retreat_scripts()), actions, budget, tail)
        q = actions[-1] if actions else q
    elif strategy != "direct":
        raise ValueError(f"strategy: unknown {strategy!r}; valid: {', '.join(STRATEGIES)}")
    return actions, _run(shadow, expert_from(shadow, q), actions, budget, tail)


def plan_recovery(shadow: MujocoRobot, state: SceneState, budget_steps: int,
                  strategies: tuple[str, ...] = STRATEGIES, tail_s: float = TAIL_S) -> RecoveryPlan:
    """The first strategy that succeeds from ``state`` on ``shadow`` (a MujocoRobot of the same task; it is
    reset and overwritten), within ``budget_steps`` control steps."""
    if not strategies:
        raise ValueError("strategies: give at least one of " + ", ".join(STRATEGIES))
    tail = int(round(tail_s / shadow.control_dt))
    best = None
    for i, strategy in enumerate(strategies):
        actions, success_at = try_strategy(shadow, state, strategy, budget_steps, tail)
        score = int(shadow.task_status()["score"])
        plan = RecoveryPlan(success_at >= 0, strategy, np.array(actions).reshape(-1, al.ACTION_DIM), success_at,
                            score, tuple(strategies[:i + 1]),
                            f"{strategy}: {'success' if success_at >= 0 else 'no success'} after "
                            f"{len(actions)} steps (score {score})")
        if plan.ok:
            return plan
        if best is None or plan.score > best.score:
            best = plan
    return RecoveryPlan(False, best.strategy, best.actions, -1, best.score, tuple(strategies),
                        "no strategy succeeded from this state: " + best.detail)
