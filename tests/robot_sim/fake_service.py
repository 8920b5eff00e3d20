"""The robot_sim service entry point (``services.robot_sim.__main__.main``) with the in-process FakeRobot as
backend, for bus tests of the runtime that need no simulator: ``python -m tests.robot_sim.fake_service [flags]``."""

from __future__ import annotations

import sys

from services.robot_sim.__main__ import main
from tests.fakes import FakeRobot

if __name__ == "__main__":
    sys.exit(main(make_robot=lambda s: FakeRobot(s.robot_id, alpha=0.5, cameras=tuple(s.cameras),
                                                 image_hw=(s.image_height, s.image_width))))
