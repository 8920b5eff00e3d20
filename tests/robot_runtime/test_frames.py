"""FrameGrabber.invalidate: frames rendered (or being rendered) before it are never handed out after it."""

from __future__ import annotations

import threading

import numpy as np

from robot_runtime.frames import FrameGrabber


class SlowCameras:
    """read_cameras returns the scene's current value, after waiting for ``go`` (a render in progress)."""

    def __init__(self):
        self.scene, self.go, self.started = 0, threading.Event(), threading.Event()

    def camera_names(self):
        return ("top",)

    def read_cameras(self):
        scene = self.scene
        self.started.set()
        self.go.wait(5)
        return {"top": np.full((2, 2, 3), scene, np.uint8)}


def test_a_render_begun_before_invalidate_is_dropped():
    cams = SlowCameras()
    g = FrameGrabber(cams, hz=0)
    cams.go.set()
    g.grab_once()
    assert g.latest()[0]["top"][0, 0, 0] == 0
    cams.go.clear()
    t = threading.Thread(target=g.grab_once)
    t.start()
    assert cams.started.wait(5)  # rendering the old scene
    cams.scene = 1
    g.invalidate()  # the episode reset
    assert g.latest()[0] == {}
    cams.go.set()
    t.join(5)
    assert g.latest()[0] == {}  # the old scene's render finished after the reset: thrown away
    g.grab_once()
    assert g.latest()[0]["top"][0, 0, 0] == 1
