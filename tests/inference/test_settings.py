"""Settings: env prefix EW2D_INFER_, flags override env, bad values name the field; image preprocessing."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from services.inference.__main__ import build_settings
from services.inference.settings import InferenceSettings
from training.policy.encoders import resize_image


def test_env_then_flags(monkeypatch):
    monkeypatch.setenv("EW2D_INFER_PORT", "9001")
    monkeypatch.setenv("EW2D_INFER_SERVE_MODES", "policy,hold")
    monkeypatch.setenv("EW2D_INFER_API_KEY", "abc")
    s = InferenceSettings()
    assert s.port == 9001 and s.serve_modes == ["policy", "hold"] and s.api_key == "abc"
    s = build_settings(["--port", "9002", "--checkpoint", "/x/p.safetensors", "--no-zenoh", "--cadence", "every_k"])
    assert s.port == 9002 and str(s.checkpoint) == "/x/p.safetensors" and s.zenoh is False
    assert s.cadence == "every_k" and s.api_key == "abc" and s.http is True
    assert s.ws_port == 9003  # the HTTP port + 1 unless given


def test_websocket_port():
    assert InferenceSettings().ws_port == 8001
    assert InferenceSettings(port=0).ws_port == 0  # any free port, as HTTP's
    assert build_settings(["--port", "0", "--ws-port", "9100"]).ws_port == 9100
    assert build_settings(["--ws-port", "0"]).ws_port == 0
    with pytest.raises(SystemExit):
        build_settings(["--ws-port", "70000"])


def test_bad_settings_name_the_field(monkeypatch):
    monkeypatch.setenv("EW2D_INFER_SERVE_MODES", "policy,dancing")
    with pytest.raises(ValidationError, match="dancing"):
        InferenceSettings()
    monkeypatch.delenv("EW2D_INFER_SERVE_MODES")
    with pytest.raises(ValidationError, match="cadence"):
        InferenceSettings(cadence="sometimes")
    with pytest.raises(ValidationError, match="instance"):
        InferenceSettings(instance="has space")


def test_resize_image():
    img = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    assert resize_image(img, (240, 320)) is img
    small = resize_image(img, (96, 128))
    assert small.shape == (96, 128, 3) and small.dtype == np.uint8
    flat = np.full((240, 320, 3), 77, np.uint8)  # area interpolation keeps a constant image constant
    assert (resize_image(flat, (96, 128)) == 77).all()
    assert resize_image(img[:48, :64], (96, 128)).shape == (96, 128, 3)  # upscaling works too
