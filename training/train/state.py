"""The resume state of a policy training run: one safetensors file (model, EMA and optimizer tensors; configs, step
and data as JSON metadata), written to a temporary name and renamed into place, so a kill never leaves a
half-written state and the previous one stays until the new one is complete. Never pickle.

    save_train_state(run / "train_state.safetensors", step, cfg, model, ema, opt, info)
    st = load_train_state(path)   # st.step, st.train_config, st.model_config, st.model, st.ema, st.optimizer, st.info
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open

from training.optim_state import optimizer_state, optimizer_tensors
from training.policy.checkpoint import save_file_atomic
from training.policy.config import PolicyConfig
from training.train.config import TrainConfig

FORMAT = "ew2d.train_state/1"


@dataclass(frozen=True)
class TrainState:
    step: int  # optimizer steps done (the next batch index)
    train_config: TrainConfig
    model_config: PolicyConfig
    model: dict[str, torch.Tensor]
    ema: dict[str, torch.Tensor] | None
    optimizer: dict
    info: dict[str, Any]


def _cpu(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v.detach().to("cpu").contiguous() for k, v in sd.items()}


def save_train_state(path: str | os.PathLike, step: int, cfg: TrainConfig, model: torch.nn.Module,
                     ema: torch.nn.Module | None, opt: torch.optim.Optimizer, info: dict[str, Any]) -> Path:
    path = Path(path)
    tensors = {f"model.{k}": v for k, v in _cpu(model.state_dict()).items()}
    if ema is not None:
        tensors |= {f"ema.{k}": v for k, v in _cpu(ema.state_dict()).items()}
    opt_t, groups = optimizer_tensors("opt", opt)
    tensors |= _cpu(opt_t)
    meta = {"format": FORMAT, "step": str(int(step)), "train_config": cfg.to_json(),
            "model_config": model.config.to_json(), "opt_groups": groups, "info": json.dumps(info, sort_keys=True)}
    save_file_atomic(tensors, path, meta)
    return path


def load_train_state(path: str | os.PathLike) -> TrainState:
    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = dict(f.metadata() or {})
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError) as e:
        raise ValueError(f"{path}: not a readable train state ({e})") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{path}: format is {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        return TrainState(
            step=int(meta["step"]), train_config=TrainConfig.from_json(meta["train_config"]),
            model_config=PolicyConfig.from_json(meta["model_config"]),
            model={k[6:]: v for k, v in tensors.items() if k.startswith("model.")},
            ema={k[4:]: v for k, v in tensors.items() if k.startswith("ema.")} or None,
            optimizer=optimizer_state("opt", tensors, meta["opt_groups"]), info=json.loads(meta.get("info", "{}")))
    except (KeyError, ValueError, TypeError) as e:
        raise ValueError(f"{path}: bad train state metadata ({e})") from None
