"""Test helpers: a tiny GeoFormer checkpoint with reference views, encoded test images."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import torch

from training.geoformer import checkpoint as ckpt
from training.geoformer.config import get_config
from training.geoformer.data import synthetic_world
from training.geoformer.model import GeoFormer


def scene(h: int = 96, w: int = 128, seed: int = 0) -> np.ndarray:
    return np.clip(synthetic_world(h, w, np.random.default_rng(seed)), 0, 255).astype(np.uint8)


def png(rgb: np.ndarray) -> bytes:
    return cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()


def jpeg(rgb: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()


def png_header_only(w: int, h: int) -> bytes:
    """A PNG signature + IHDR claiming w x h (no pixel data): tests header checks before any decode."""
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return b"\x89PNG\r\n\x1a\n" + chunk


def make_checkpoint(path: Path, seed: int = 0, tasks=("task0", "task1")) -> Path:
    cfg = get_config("tiny")
    torch.manual_seed(seed)
    model = GeoFormer(cfg)
    refs = {t: torch.from_numpy(scene(cfg.height, cfg.width, seed=10 + i)).permute(2, 0, 1).contiguous()
            for i, t in enumerate(tasks)}
    ckpt.save_model(path, model, meta={"trained": False, "seed": seed}, references=refs)
    return path
