"""Optimizer state as safetensors tensors + JSON (no pickle): how GeoFormer and policy training save their
optimizers for exact resume.

    tensors, groups_json = optimizer_tensors("opt", opt)        # {"opt.<param idx>.<name>": tensor}, JSON
    opt.load_state_dict(optimizer_state("opt", tensors, groups_json))
"""

from __future__ import annotations

import json

import torch


def optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], str]:
    sd = opt.state_dict()
    tensors = {f"{prefix}.{idx}.{name}": (v if torch.is_tensor(v) else torch.tensor(v))
               for idx, state in sd["state"].items() for name, v in state.items()}
    return tensors, json.dumps(sd["param_groups"])


def optimizer_state(prefix: str, tensors: dict[str, torch.Tensor], groups_json: str) -> dict:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith(prefix + "."):
            idx, name = key[len(prefix) + 1:].split(".", 1)
            state.setdefault(int(idx), {})[name] = v
    groups = json.loads(groups_json)
    for g in groups:
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
    return {"state": state, "param_groups": groups}
