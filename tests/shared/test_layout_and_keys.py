"""Action layout (paper eq. (6)) and key expressions."""

from __future__ import annotations

import numpy as np
import pytest

from shared import action_layout as al
from shared.keys import Keys


def test_layout_blocks_are_in_paper_order_and_cover_24():
    assert al.ACTION_DIM == 24 and al.HORIZON == 50 and al.CONTROL_HZ == 30.0
    assert [g.name for g in al.GROUPS] == ["left_arm", "left_hand", "right_arm", "right_hand"]
    assert [(g.slice.start, g.slice.stop) for g in al.GROUPS] == [(0, 6), (6, 12), (12, 18), (18, 24)]
    assert len(al.NAMES) == len(set(al.NAMES)) == 24
    assert al.NAMES[0] == "left_joint1" and al.NAMES[6] == "left_hand_thumb_rotation"
    assert al.NAMES[23] == "right_hand_pinky" and al.UNITS[12] == "rad" and al.UNITS[18].startswith("normalised")


def test_limits_come_from_the_piper_figures_and_hands_are_unit_range():
    np.testing.assert_allclose(al.LOWER[al.LEFT_ARM], [-2.618, 0.0, -2.967, -1.832, -1.22, -3.14])
    np.testing.assert_allclose(al.UPPER[al.RIGHT_ARM], [2.618, 3.14, 0.0, 1.832, 1.22, 3.14])
    assert (al.LOWER[al.LEFT_HAND] == 0).all() and (al.UPPER[al.RIGHT_HAND] == 1).all()
    assert al.within_limits(al.REST)
    with pytest.raises(ValueError):
        al.LOWER[0] = 1.0  # read-only


def test_split_join_clip_and_index():
    a = np.arange(24.0)
    parts = al.split(a)
    np.testing.assert_array_equal(al.join(*parts.values()), a)
    np.testing.assert_array_equal(parts["right_arm"], np.arange(12, 18.0))
    c = al.clip(np.full(24, 10.0))
    assert c[al.index("left_joint3")] == 0.0 and c[al.index("right_hand_index")] == 1.0
    with pytest.raises(KeyError, match="valid: left_joint1"):
        al.index("elbow")
    with pytest.raises(ValueError):
        al.split(np.zeros(23))


def test_keys_follow_the_architecture_table():
    k = Keys()
    assert k.robot_obs("r0") == "ew2d/robot/r0/obs"
    assert k.robot_chunk("*") == "ew2d/robot/*/chunk"
    assert k.robot_teleop_cmd("r0") == "ew2d/robot/r0/cmd/teleop"
    assert k.robot_takeover("r0") == "ew2d/robot/r0/takeover"
    assert k.robot_status("r0") == "ew2d/robot/r0/status"
    assert k.robot_episode("r0") == "ew2d/robot/r0/episode"
    assert k.teleop_input("op1") == "ew2d/teleop/op1/input"
    assert k.alive("inference", "a1") == "ew2d/alive/inference/a1"
    assert Keys("lab/ew2d").robot_obs("r0") == "lab/ew2d/robot/r0/obs"
    assert k.robot_id_of("ew2d/robot/arm-7/obs") == "arm-7"
    assert k.alive_parts("ew2d/alive/teleop/x") == ("teleop", "x")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "r#1", "x" * 65])
def test_keys_reject_ids_that_would_change_the_expression(bad):
    with pytest.raises(ValueError, match="robot_id"):
        Keys().robot_obs(bad)


def test_prefix_from_env(monkeypatch):
    monkeypatch.setenv("EW2D_KEY_PREFIX", "site2")
    assert Keys.from_env().robot_obs("r") == "site2/robot/r/obs"
    with pytest.raises(ValueError):
        Keys("bad prefix")
