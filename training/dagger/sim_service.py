"""``python -m training.dagger.sim_service [robot_sim flags]``: the robot_sim service itself (its ``main``, runtime,
node and HTTP app), with a MuJoCo backend whose task status also carries what the DAgger loop needs to plan a
recovery from the robot's current state: ``held`` (the task's object touched by the robot), ``arm_gap_m`` (the
commanded-vs-measured palm distance the detector's ``blocked`` rule reads, ``scene.arm_gap``) and ``scene``
(``training.dagger.scene.SceneState``: the physics state, latched subtasks, the command). The episode API's
``{"op": "status"}`` reply returns ``task_status()``, so a client reads both over Zenoh.

(A ``GET /v1/scene`` route on robot_sim's HTTP app would need ``services/robot_sim/__main__.py`` to hand the robot
to the app: that file is not this package's.)
"""

from __future__ import annotations

import sys

from services.robot_sim.__main__ import main as robot_sim_main, mujoco_robot
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.settings import RobotSimSettings
from training.dagger.scene import capture, object_held, robot_arm_gap


class SceneReportingRobot(MujocoRobot):
    def task_status(self) -> dict:
        with self.lock:
            status = super().task_status()
            return {**status, "held": object_held(self), "arm_gap_m": robot_arm_gap(self),
                    "scene": capture(self, status=status).to_dict()}


def scene_robot(settings: RobotSimSettings) -> SceneReportingRobot:
    """The robot_sim backend exactly as ``services.robot_sim.__main__.mujoco_robot`` configures it (its SimConfig
    is taken from the robot that function builds, so a new setting reaches this one too), reporting its scene."""
    with mujoco_robot(settings) as plain:
        config: SimConfig = plain.config
    return SceneReportingRobot(config)


if __name__ == "__main__":
    sys.exit(robot_sim_main(sys.argv[1:], make_robot=scene_robot))
