"""Objects following a human hand, kinematically (human demos have no physics of their own).

A hand *grasps* when its fingers close (mean of the four finger channels above ``close``) with its palm point within
``reach`` of a movable thing; it lets go when they open below ``open``. While held:
  - a free body (a block, a toy) keeps the pose it had relative to the palm when the grasp began;
  - a slide joint (the box lid) follows the palm's displacement along the joint axis, within its range.
A released free body drops straight onto whatever is below (the table, or the top of another object: stacking).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from shared import action_layout as al

CLOSE, OPEN, REACH_M = 0.55, 0.35, 0.07


def _closure(m6) -> float:
    return float(np.mean(np.asarray(m6, float)[2:6]))


class KinematicGrasp:
    """``step(palms, hands)`` once per frame, after ``HumanScene.pose``-style palm inputs; updates ``data``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, exclude_prefix: str = "avatar_"):
        self.model, self.data = model, data
        free, slides = [], []
        for j in range(model.njnt):
            body = model.jnt_bodyid[j]
            if model.body(body).name.startswith(exclude_prefix):
                continue
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                free.append(j)
            elif model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE:
                slides.append(j)
        self.free, self.slides = free, slides
        self.held: dict[str, tuple] = {}  # side -> ("free", joint, rel SE3) | ("slide", joint, q0, palm0)
        self.grasps = 0

    def _free_pose(self, j: int) -> pin.SE3:
        a = self.model.jnt_qposadr[j]
        w, x, y, z = self.data.qpos[a + 3:a + 7]
        return pin.SE3(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix(), self.data.qpos[a:a + 3].copy())

    def _set_free(self, j: int, pose: pin.SE3) -> None:
        a = self.model.jnt_qposadr[j]
        x, y, z, w = pin.Quaternion(pose.rotation).coeffs()
        self.data.qpos[a:a + 3] = pose.translation
        self.data.qpos[a + 3:a + 7] = (w, x, y, z)

    def _slide_point(self, j: int) -> np.ndarray:
        """A point on the body the slide moves (its geoms' centre), in the world."""
        b = self.model.jnt_bodyid[j]
        geoms = [g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] == b]
        return np.mean([self.data.geom_xpos[g] for g in geoms], axis=0) if geoms else self.data.xpos[b].copy()

    def _nearest(self, palm: np.ndarray):
        best, dist = None, REACH_M
        taken = {h[1] for h in self.held.values()}
        for j in self.free:
            d = float(np.linalg.norm(self._free_pose(j).translation - palm))
            if j not in taken and d < dist:
                best, dist = ("free", j), d
        for j in self.slides:
            d = float(np.linalg.norm(self._handle(j) - palm))
            if j not in taken and d < dist:
                best, dist = ("slide", j), d
        return best

    def _handle(self, j: int) -> np.ndarray:
        b = self.model.jnt_bodyid[j]
        geoms = [g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] == b]
        return max((self.data.geom_xpos[g] for g in geoms), key=lambda p: p[2]) if geoms else self.data.xpos[b]

    def step(self, palms: dict, hands: dict) -> None:
        m, d = self.model, self.data
        for side in al.SIDES:
            pos, rot = np.asarray(palms[side][0], float), np.asarray(palms[side][1], float)
            palm = pin.SE3(rot, pos)
            c = _closure(hands[side])
            held = self.held.get(side)
            if held is None and c > CLOSE:
                hit = self._nearest(pos)
                if hit is not None:
                    kind, j = hit
                    self.grasps += 1
                    if kind == "free":
                        self.held[side] = ("free", j, palm.inverse() * self._free_pose(j))
                    else:
                        self.held[side] = ("slide", j, float(d.qpos[m.jnt_qposadr[j]]), pos.copy())
            elif held is not None and c < OPEN:
                del self.held[side]
                if held[0] == "free":
                    self._drop(held[1])
            held = self.held.get(side)
            if held is not None and held[0] == "free":
                self._set_free(held[1], palm * held[2])
            elif held is not None:
                j, q0, p0 = held[1], held[2], held[3]
                axis = d.xmat[m.jnt_bodyid[j]].reshape(3, 3) @ m.jnt_axis[j]
                lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf)
                d.qpos[m.jnt_qposadr[j]] = float(np.clip(q0 + np.dot(pos - p0, axis), lo, hi))
        mujoco.mj_kinematics(m, d)

    def _drop(self, j: int) -> None:
        """Put a released body down: upright about z (its yaw kept), resting on the highest surface below it."""
        pose = self._free_pose(j)
        r = pose.rotation
        yaw = np.arctan2(r[1, 0], r[0, 0]) if abs(r[2, 2]) > 0.5 else np.arctan2(r[1, 2], r[0, 2])
        half_z = self._half_height(j)
        floor = 0.0
        for k in self.free:
            if k == j:
                continue
            other = self._free_pose(k).translation
            if np.linalg.norm(other[:2] - pose.translation[:2]) < 0.04 and other[2] < pose.translation[2]:
                floor = max(floor, other[2] + self._half_height(k))
        pos = np.array([pose.translation[0], pose.translation[1], floor + half_z])
        self._set_free(j, pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, yaw), pos))

    def _half_height(self, j: int) -> float:
        b = self.model.jnt_bodyid[j]
        g = [k for k in range(self.model.ngeom) if self.model.geom_bodyid[k] == b][0]
        t, s = self.model.geom_type[g], self.model.geom_size[g]
        return float(s[2] if t == mujoco.mjtGeom.mjGEOM_BOX else s[1] if t == mujoco.mjtGeom.mjGEOM_CYLINDER else s[0])
