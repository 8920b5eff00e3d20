"""render_threads caps Mesa's software rasteriser through LP_NUM_THREADS, leaving a user's own setting alone."""

from services.robot_sim.rendering import limit_raster_threads
from services.robot_sim.settings import RobotSimSettings


def test_sets_lp_num_threads_when_unset():
    env: dict = {}
    assert limit_raster_threads(1, env) == "1" and env == {"LP_NUM_THREADS": "1"}


def test_user_setting_wins():
    env = {"LP_NUM_THREADS": "4"}
    assert limit_raster_threads(1, env) == "4" and env["LP_NUM_THREADS"] == "4"


def test_zero_keeps_mesa_default():
    env: dict = {}
    assert limit_raster_threads(0, env) is None and env == {}


def test_default_setting_is_one_thread(monkeypatch):
    monkeypatch.delenv("EW2D_ROBOT_RENDER_THREADS", raising=False)
    assert RobotSimSettings().render_threads == 1
    monkeypatch.setenv("EW2D_ROBOT_RENDER_THREADS", "0")
    assert RobotSimSettings().render_threads == 0
