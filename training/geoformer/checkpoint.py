"""GeoFormer checkpoints in safetensors (no pickle). Every file carries its ``GeoFormerConfig`` as JSON metadata.

Two kinds:
  - model checkpoints (``save_model`` / ``load_model``): predictor weights, config, free-form meta, and optional
    robot reference views per task (uint8 (3, H, W)) that the service pairs ego frames with when the caller sends
    no robot image;
  - training checkpoints (``save_training`` / ``load_training``): also the critic, both Adam states, the history
    buffer, the step and the sampling generator's state, so a resumed run takes exactly the same next step.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from training.geoformer.config import GeoFormerConfig
from training.geoformer.model import GeoFormer
from training.optim_state import optimizer_state, optimizer_tensors

KIND_MODEL = "geoformer-model"
KIND_TRAINING = "geoformer-training"


def _write(path: str | Path, tensors: dict[str, torch.Tensor], meta: dict[str, str]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp), metadata=meta)
    os.replace(tmp, path)  # atomic: a crash never leaves a half-written checkpoint


def _read(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if "config" not in meta:
        raise ValueError(f"{path}: not a GeoFormer checkpoint (no config in its metadata)")
    return tensors, meta


def save_model(path: str | Path, model: GeoFormer, meta: dict | None = None,
               references: dict[str, torch.Tensor] | None = None, dtype: torch.dtype | None = None) -> None:
    """``dtype`` (e.g. ``torch.float16``): store the weights in it to halve the file; ``load_model`` always
    returns a float32 model."""
    tensors = {f"model.{k}": (v.to(dtype) if dtype is not None and v.is_floating_point() else v)
               for k, v in model.state_dict().items()}
    for task, img in (references or {}).items():
        if img.dtype != torch.uint8 or img.ndim != 3 or img.shape[0] != 3:
            raise ValueError(f"reference view {task!r} must be uint8 (3, H, W), got {img.dtype} {tuple(img.shape)}")
        tensors[f"ref.{task}"] = img
    _write(path, tensors, {"kind": KIND_MODEL, "config": model.cfg.to_json(), "meta": json.dumps(meta or {})})


def load_model(path: str | Path, device: str | torch.device = "cpu"
               ) -> tuple[GeoFormer, dict, dict[str, torch.Tensor]]:
    """-> (model in eval mode on ``device``, meta, reference views by task). Accepts both checkpoint kinds."""
    tensors, meta = _read(path)
    cfg = GeoFormerConfig.from_json(meta["config"])
    model = GeoFormer(cfg)
    model.load_state_dict({k[6:]: v.float() for k, v in tensors.items() if k.startswith("model.")})
    refs = {k[4:]: v for k, v in tensors.items() if k.startswith("ref.")}
    return model.to(device).eval(), json.loads(meta.get("meta", "{}")), refs


def save_training(path: str | Path, cfg: GeoFormerConfig, step: int, model: torch.nn.Module,
                  critic: torch.nn.Module, opt_g: torch.optim.Optimizer, opt_c: torch.optim.Optimizer,
                  history: torch.Tensor, generator: torch.Generator, extra: dict | None = None,
                  ema: torch.nn.Module | None = None) -> None:
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    tensors |= {f"ema.{k}": v for k, v in (ema.state_dict().items() if ema is not None else ())}
    tensors |= {f"critic.{k}": v for k, v in critic.state_dict().items()}
    g_t, g_groups = optimizer_tensors("opt_g", opt_g)
    c_t, c_groups = optimizer_tensors("opt_c", opt_c)
    tensors |= g_t | c_t
    tensors["history"] = history
    tensors["rng"] = generator.get_state()
    meta = {"kind": KIND_TRAINING, "config": cfg.to_json(), "step": str(step), "opt_g_groups": g_groups,
            "opt_c_groups": c_groups, "meta": json.dumps(extra or {})}
    _write(path, tensors, meta)


def load_training(path: str | Path) -> dict:
    """-> {cfg, step, model, critic, ema (None if not saved), opt_g, opt_c (state dicts), history, rng, meta};
    tensors on the CPU."""
    tensors, meta = _read(path)
    if meta.get("kind") != KIND_TRAINING:
        raise ValueError(f"{path}: a {meta.get('kind')!r} checkpoint cannot resume training")
    return {
        "cfg": GeoFormerConfig.from_json(meta["config"]),
        "step": int(meta["step"]),
        "model": {k[6:]: v for k, v in tensors.items() if k.startswith("model.")},
        "critic": {k[7:]: v for k, v in tensors.items() if k.startswith("critic.")},
        "ema": {k[4:]: v for k, v in tensors.items() if k.startswith("ema.")} or None,
        "opt_g": optimizer_state("opt_g", tensors, meta["opt_g_groups"]),
        "opt_c": optimizer_state("opt_c", tensors, meta["opt_c_groups"]),
        "history": tensors["history"],
        "rng": tensors["rng"],
        "meta": json.loads(meta.get("meta", "{}")),
    }
