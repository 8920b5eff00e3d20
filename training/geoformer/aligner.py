"""GeoFormer inference on images: the ``Aligner`` the alignment service and the evaluation use.

It predicts the robot-to-ego warp T at the model resolution (the fused cascade by default) and applies the inverse
alignment of paper eq. (5) (= eq. (14), Appendix A), I_ego^align = Warp(M_T * I_ego; T^-1), at the ego frame's own
resolution. RGB uint8 arrays (H, W, 3) of any size in, RGB uint8 out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from training.device import select_device
from training.geoformer.checkpoint import load_model
from training.geoformer.fused import FusedCascade
from training.geoformer.model import GeoFormer
from training.geoformer.sl3 import sl3_exp_series_lean
from training.geoformer.warp import inverse_align_lean

# the model that ships with the repository (found from this package, not the current directory)
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[2] / "models" / "geoformer-default.safetensors"


class Aligner:
    def __init__(self, model: GeoFormer, device: str | torch.device | None = "auto", fused: bool = True,
                 references: dict[str, torch.Tensor] | None = None, meta: dict | None = None):
        self.device = select_device(device)
        self.model = model.to(self.device).eval()
        self.cfg = model.cfg
        self.engine = FusedCascade(self.model) if fused else None
        self.references = references or {}
        self.meta = meta or {}

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device | None = "auto",
                        fused: bool = True) -> "Aligner":
        model, meta, refs = load_model(path, "cpu")
        return cls(model, device, fused, refs, meta)

    def to_model_batch(self, images: list) -> torch.Tensor:
        """RGB uint8 arrays or (3, h, w) uint8 tensors -> (B, 3, H_img, W_img) float in [0, 1] on the device."""
        out = []
        for img in images:
            t = img if torch.is_tensor(img) else torch.from_numpy(img).permute(2, 0, 1)
            out.append(self.model.resize(t[None].to(self.device, torch.float32) / 255.0))
        return torch.cat(out)

    @torch.no_grad()
    def predict_p(self, ego: torch.Tensor, rob: torch.Tensor) -> torch.Tensor:
        """p_N (B, 8) for model-resolution batches, no perturbation: the fused cascade, or the eager one."""
        return self.engine(ego, rob) if self.engine is not None else self.model(ego, rob)[0]

    @torch.no_grad()
    def homographies(self, egos: list, robots: list) -> torch.Tensor:
        """Normalized robot-to-ego warps T (B, 3, 3) for paired lists of images (any sizes)."""
        p = self.predict_p(self.to_model_batch(egos), self.to_model_batch(robots))
        return sl3_exp_series_lean(p, self.cfg.exp_terms) if self.engine is not None else self.model.transform(p)

    @staticmethod
    def apply(ego: np.ndarray, T: torch.Tensor) -> np.ndarray:
        """Paper eq. (5) on one RGB uint8 frame with a normalized T (1, 3, 3) -> aligned RGB uint8, same size."""
        return Aligner.apply_many(ego[None], T[:1])[0]

    @staticmethod
    def apply_many(egos: np.ndarray, T: torch.Tensor) -> np.ndarray:
        """Paper eq. (5) on a stack of same-size RGB uint8 frames (B, H, W, 3) with normalized T (B, 3, 3) -> the
        aligned frames (B, H, W, 3) uint8; each frame comes out as ``apply`` gives it alone (the lean form of
        ``warp.inverse_align``: the same within float rounding)."""
        t = torch.from_numpy(np.ascontiguousarray(egos)).permute(0, 3, 1, 2).to(T.device, torch.float32)
        out = inverse_align_lean(t, T.to(torch.float32)).permute(0, 2, 3, 1)
        return out.round().clamp(0, 255).to(torch.uint8).cpu().numpy()

    @staticmethod
    def fill_many(aligned: np.ndarray, T: torch.Tensor, reference: np.ndarray) -> np.ndarray:
        """Paper eq. (5)'s output (B, H, W, 3) uint8 with the pixels it leaves empty filled from a robot view
        ``reference`` (H, W, 3) uint8 of the same scene, as eq. (4) composites: aligned + (1 - S) * reference, S
        the warped support of eq. (5) (``aligned`` is already premultiplied by S)."""
        ones = np.full(aligned.shape, 255, np.uint8)
        support = Aligner.apply_many(ones, T).astype(np.float32) / 255.0
        out = aligned.astype(np.float32) + (1.0 - support) * reference.astype(np.float32)[None]
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)

    def align(self, ego: np.ndarray, robot) -> tuple[np.ndarray, torch.Tensor]:
        """-> (aligned ego RGB uint8 at the ego's resolution, T (1, 3, 3))."""
        T = self.homographies([ego], [robot])
        return self.apply(ego, T), T
