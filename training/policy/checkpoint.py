"""Policy checkpoints: one safetensors file holding the weights, the normalisation stats (model buffers), the
config and free-form ``extra`` metadata as JSON strings in the safetensors header. Never pickle.

    save_checkpoint("runs/x/policy.safetensors", model, stats, {"step": 1000, "stage": 3})
    ckpt = load_checkpoint("runs/x/policy.safetensors", device="cuda")
    ckpt.model, ckpt.config, ckpt.stats, ckpt.extra

Writes go to a temporary file in the same directory and are renamed into place, so a reader (e.g. a server
reloading) never sees a half-written checkpoint.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from training.policy.config import PolicyConfig
from training.policy.model import PolicyModel
from training.policy.stats import NormStats

FORMAT = "ew2d.policy/1"


class CheckpointError(ValueError):
    pass


@dataclass(frozen=True)
class Checkpoint:
    model: PolicyModel
    config: PolicyConfig
    stats: NormStats
    extra: dict[str, Any]
    path: Path


def save_file_atomic(tensors: dict[str, torch.Tensor], path: str | os.PathLike, metadata: dict[str, str]) -> Path:
    """safetensors ``save_file`` to a temporary file in the same folder, renamed into place: readers never see a
    half-written file and a kill leaves the previous one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata=metadata)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_checkpoint(path: str | os.PathLike, model: PolicyModel, stats: NormStats | None = None,
                    extra: dict[str, Any] | None = None) -> Path:
    """Write ``model`` (with ``stats`` set into it when given) and JSON-serialisable ``extra`` to ``path``."""
    path = Path(path)
    if stats is not None:
        model.set_stats(stats)
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    meta = {"format": FORMAT, "config": model.config.to_json(), "extra": json.dumps(extra or {}, sort_keys=True)}
    save_file_atomic(tensors, path, meta)
    return path


def read_metadata(path: str | os.PathLike) -> dict[str, str]:
    """The safetensors header metadata (format, config, extra) without loading the weights."""
    try:
        with safe_open(str(path), framework="pt") as f:
            return dict(f.metadata() or {})
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{path}: not a readable safetensors file ({e})") from None


def load_checkpoint(path: str | os.PathLike, device: str | torch.device = "cpu") -> Checkpoint:
    """Load a checkpoint written by ``save_checkpoint``; the model is in eval mode on ``device``."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    meta = read_metadata(path)
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: format is {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        config = PolicyConfig.from_json(meta["config"])
        extra = json.loads(meta.get("extra", "{}"))
    except (KeyError, ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: bad config/extra metadata ({e})") from None
    model = PolicyModel(config)
    try:
        model.load_state_dict(load_file(str(path), device="cpu"), strict=True)
    except (RuntimeError, SafetensorError) as e:
        raise CheckpointError(f"{path}: weights do not match config {config.name!r} ({e})") from None
    model.to(device).eval()
    return Checkpoint(model=model, config=config, stats=model.stats(), extra=extra, path=path)
