"""Host-side image preprocessing shared by serving and training: camera frames -> the encoder's input size.

``resize_image`` (OpenCV area interpolation when shrinking) is what the inference server applies before the model;
a training data loader should call it too, so both feed the network identical pixels. The model itself also
resizes any other size it is given (``ImageEncoder.preprocess``, torch bilinear with antialiasing, e.g. on GPU),
which is slower on CPU and numerically slightly different.
"""

from __future__ import annotations

import cv2
import numpy as np


def resize_image(img: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    """RGB uint8 (H, W, 3) -> (hw[0], hw[1], 3) uint8; a no-op (no copy) when the size already matches."""
    h, w = int(hw[0]), int(hw[1])
    if img.shape[0] == h and img.shape[1] == w:
        return img
    shrink = img.shape[0] >= h and img.shape[1] >= w
    return cv2.resize(np.ascontiguousarray(img), (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
