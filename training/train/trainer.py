"""One training stage of the policy (paper Alg. 1, Sec. III-C): the flow-matching loss on windows of the stage's
data mix, AdamW with the cosine / warmup schedule, gradient clipping, an EMA of the weights, exact resume.

    summary = train_stage(get_train_config("cpu-stage3"), ["data/r_open_box"], "runs/stage3",
                          init="runs/stage2/policy.safetensors")

The run folder holds ``train_state.safetensors`` (resume), ``policy.safetensors`` (the checkpoint the inference
service loads: EMA weights, normalisation stats, config, ``extra`` with stage, step, data), ``metrics.jsonl``
(one line per logged step) and ``loss.png``. Running the same command again resumes where the state left off and
trains the same batches it would have trained without the interruption (batch k, its flow noise and times, its
augmentation and dropout are all drawn from seeds made of (seed, k)). ``max_minutes`` ends a run early at a
saved state, so a long schedule spans several working periods.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
import os
import signal
import time
from collections.abc import Sequence
from pathlib import Path

import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from training.data.catalog import EpisodeCatalog
from training.data.loader import load_window, mix_norm_stats
from training.device import select_device
from training.policy.checkpoint import load_checkpoint, save_checkpoint
from training.policy.config import get_config
from training.policy.flow import sample_flow_time
from training.policy.model import PolicyModel
from training.train.augment import augment_images
from training.train.batches import BatchIndexSampler, StratifiedBatches, rank_slice
from training.train.config import TrainConfig
from training.train.curves import plot_curves
from training.train.ddp import Dist, all_reduce_sum, barrier, init_distributed, shutdown
from training.train.schedule import cosine_with_warmup
from training.train.state import load_train_state, save_train_state

log = logging.getLogger("ew2d.train")

STATE, POLICY, METRICS, CURVES = "train_state.safetensors", "policy.safetensors", "metrics.jsonl", "loss.png"


class Windows(Dataset):
    """(episode position, step) -> one training window with the policy's camera slots (blank where missing)."""

    def __init__(self, catalog: EpisodeCatalog, slots: dict[str, tuple[str, ...]]):
        self.catalog, self.slots = catalog, slots

    def __len__(self) -> int:  # indexed by pairs, not by position
        return sum(r.num_steps for r in self.catalog.episodes)

    def __getitem__(self, key: tuple[int, int]) -> dict:
        e, t = key
        w = load_window(self.catalog, int(e), int(t), self.slots, blank_missing=True)
        return {k: w[k] for k in ("images", "q", "actions", "action_is_pad", "instruction")}


def step_seed(seed: int, k: int, salt: int = 0) -> int:
    return (int(seed) * 1_000_003 + int(k) * 97 + salt) % (2**63)


def flow_draws(cfg_model, batch_size: int, seed: int, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Flow noise (B, H, d_a) and times (B,) of global batch k: the same for any number of processes."""
    g = torch.Generator().manual_seed(step_seed(seed, k, 1))
    noise = torch.randn((batch_size, cfg_model.horizon, cfg_model.action_dim), generator=g)
    return noise, sample_flow_time(batch_size, *cfg_model.time_beta, generator=g)


def _model_config(cfg: TrainConfig, catalog: EpisodeCatalog):
    """The model config with the cameras' resolution set to what the data recorded (serving checks it)."""
    first = load_window(catalog, catalog.by_source()[sorted(cfg.mix)[0]][0], 0, cfg.slots, blank_missing=True)
    h, w = next(iter(first["images"].values())).shape[:2]
    return dataclasses.replace(get_config(cfg.model), camera_hw=(int(h), int(w)))


def _ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float, k: int) -> None:
    d = min(decay, (1 + k) / (10 + k))
    with torch.no_grad():
        for e, p in zip(ema.parameters(), model.parameters()):
            e.lerp_(p.detach(), 1.0 - d)
        for e, b in zip(ema.buffers(), model.buffers()):
            e.copy_(b)


def _build(cfg: TrainConfig, catalog: EpisodeCatalog, run: Path, init: str | None, device: torch.device):
    """Model, EMA, optimizer and the first step: from the run's state when there is one, else fresh / from init."""
    state_file = run / STATE
    if state_file.is_file():
        st = load_train_state(state_file)
        if st.train_config != cfg:
            raise ValueError(f"{run}: holds a run of a different config ({st.train_config.name}, "
                             f"{st.train_config.to_json()}); use another --out or the same config")
        model = PolicyModel(st.model_config)
        model.load_state_dict(st.model)
        model.to(device)
        ema = None
        if st.ema is not None:
            ema = copy.deepcopy(model).requires_grad_(False)
            ema.load_state_dict(st.ema)
        opt = _optimizer(cfg, model)
        opt.load_state_dict(st.optimizer)
        return model, ema, opt, st.step, st.info
    if init:
        model = load_checkpoint(init, device="cpu").model.train()
    else:
        torch.manual_seed(cfg.seed)
        model = PolicyModel(_model_config(cfg, catalog))
    model.set_stats(mix_norm_stats(catalog, cfg.mix, seed=cfg.seed, num_samples=50_000))
    model.to(device)
    ema = copy.deepcopy(model).requires_grad_(False) if cfg.ema_decay > 0 else None
    return model, ema, _optimizer(cfg, model), 0, {"init": init}


def _optimizer(cfg: TrainConfig, model: torch.nn.Module) -> torch.optim.Optimizer:
    decay = [p for p in model.parameters() if p.dim() >= 2]
    other = [p for p in model.parameters() if p.dim() < 2]
    return torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                              {"params": other, "weight_decay": 0.0}], lr=cfg.peak_lr, betas=(0.9, 0.95))


def train_stage(cfg: TrainConfig, data: Sequence[str | Path], out: str | Path, *, init: str | None = None,
                device: str = "auto", max_minutes: float | None = None, until_step: int | None = None,
                progress: bool = True) -> dict:
    """Train (or resume) one stage into the run folder ``out``; returns a summary (also the last metrics line).
    ``max_minutes`` / ``until_step`` end this call early at a saved state (the run stays resumable)."""
    dev = select_device(device)
    d = init_distributed(dev)
    if d.enabled and dev.type == "cuda":
        dev = torch.device("cuda", d.local_rank)
        torch.cuda.set_device(dev)
    try:
        return _train(cfg, data, Path(out), init, dev, d, max_minutes, until_step, progress)
    finally:
        shutdown(d)


def _train(cfg, data, run: Path, init, dev, d: Dist, max_minutes, until_step, progress) -> dict:
    catalog = EpisodeCatalog.open(list(data))
    dropped = catalog.drop(lambda r: r.meta.get("success") is False) if cfg.drop_failed else 0
    rows = rank_slice(cfg.batch_size, d.rank, d.world)
    batches = StratifiedBatches(catalog, cfg.mix, cfg.batch_size, cfg.seed)  # checks the mix against the data
    model, ema, opt, start, info = _build(cfg, catalog, run, init, dev)
    net = DistributedDataParallel(model) if d.enabled else model
    info = {**info, "data": [str(p) for p in data], "frames_per_source": catalog.frames_per_source(),
            "dropped_failed_episodes": dropped}
    stop_at = cfg.steps if until_step is None else max(start, min(cfg.steps, int(until_step)))
    loader = DataLoader(Windows(catalog, cfg.slots), num_workers=cfg.num_workers, pin_memory=dev.type == "cuda",
                        batch_sampler=BatchIndexSampler(batches, start, stop_at, d.rank, d.world),
                        persistent_workers=False)
    stop_flag = {"stop": False}
    old = signal.signal(signal.SIGTERM, lambda *_: stop_flag.update(stop=True)) if d.main else None
    deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
    bar = tqdm(total=cfg.steps, initial=start, desc=f"stage {cfg.stage} {cfg.name}", disable=not (progress and d.main))
    k, t0, losses, wall0 = start, time.monotonic(), [], float(info.get("wall_s", 0.0))
    if d.main:
        run.mkdir(parents=True, exist_ok=True)
        _truncate_metrics(run / METRICS, start)
    saved = start
    try:
        for batch in loader:
            loss, gnorm, lr = _step(cfg, net, model, opt, batch, k, rows, d)
            if ema is not None:
                _ema_update(ema, model, cfg.ema_decay, k)
            k += 1
            losses.append(loss)
            bar.update(1)
            if d.main and (k % cfg.log_every == 0 or k == cfg.steps):
                _log_metrics(run, k, losses, lr, gnorm, wall0 + time.monotonic() - t0)
                bar.set_postfix(loss=f"{sum(losses) / len(losses):.4f}", lr=f"{lr:.2e}")
                losses = []
            out_of_time = deadline is not None and time.monotonic() > deadline
            if k % cfg.save_every == 0 or k == stop_at or out_of_time or stop_flag["stop"]:
                info["wall_s"] = wall0 + time.monotonic() - t0
                _save(cfg, run, k, model, ema, opt, info, d)
                saved = k
            if out_of_time or stop_flag["stop"]:
                break
    except BaseException:
        # a dead DataLoader worker (e.g. a SIGTERM meant for the run that hit the worker too), Ctrl-C or a bad
        # batch: keep the steps done since the last save. Single-process only: a DDP peer may not reach the barrier.
        if not d.enabled and k > saved:
            info["wall_s"] = wall0 + time.monotonic() - t0
            _save(cfg, run, k, model, ema, opt, info, d)
            log.warning("%s: stopped by an error at step %d; saved a resumable state there", run, k)
        raise
    finally:
        bar.close()
        if old is not None:
            signal.signal(signal.SIGTERM, old)
    if k == start and d.main and not (run / POLICY).is_file():
        _save(cfg, run, k, model, ema, opt, info, d)
    return _summary(cfg, run, k, info)


def _step(cfg, net, model, opt, batch, k, rows, d: Dist) -> tuple[float, float, float]:
    lr = cosine_with_warmup(k, cfg.warmup_steps, cfg.peak_lr, cfg.final_lr, cfg.decay_end)
    for g in opt.param_groups:
        g["lr"] = lr
    torch.manual_seed(step_seed(cfg.seed, k, 2 + d.rank))  # dropout
    if cfg.augment:
        g = torch.Generator().manual_seed(step_seed(cfg.seed, k, 100 + d.rank))
        batch["images"] = {c: augment_images(v, g, max_shift=cfg.aug_shift_px) for c, v in batch["images"].items()}
    noise, times = flow_draws(model.config, cfg.batch_size, cfg.seed, k)
    pad = batch["action_is_pad"]
    keep_local = (~pad).sum().to(torch.float64)
    keep_all = all_reduce_sum(keep_local.clone(), d)
    model.train()
    loss = net(batch, noise[rows], times[rows])  # PolicyModel.forward is its loss (so DDP can wrap it)
    # the mean over the global batch's kept chunk steps, whatever their split over processes (DDP averages grads)
    scaled = loss * (keep_local / keep_all.clamp_min(1.0) * d.world).to(loss.dtype)
    opt.zero_grad(set_to_none=True)
    scaled.backward()
    gnorm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip))
    opt.step()
    value = all_reduce_sum(scaled.detach().to(torch.float64).cpu(), d) / d.world
    return float(value), gnorm, lr


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop the log rows past ``step`` (logged after the state a run resumes from; they are trained again), so a
    resumed run's log has each step once. Written atomically; a torn last line is dropped too."""
    if not path.is_file():
        return
    keep, changed = [], False
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
            ok = int(row["step"]) <= step
        except (ValueError, KeyError, TypeError):
            ok = False
        if ok:
            keep.append(line)
        changed |= not ok
    if changed:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(x + "\n" for x in keep))
        os.replace(tmp, path)


def _log_metrics(run: Path, k: int, losses: list[float], lr: float, gnorm: float, wall_s: float) -> None:
    row = {"step": k, "loss": sum(losses) / len(losses), "lr": lr, "grad_norm": gnorm, "wall_s": round(wall_s, 2)}
    with open(run / METRICS, "a") as f:
        f.write(json.dumps(row) + "\n")


def _save(cfg: TrainConfig, run: Path, k: int, model, ema, opt, info: dict, d: Dist) -> None:
    if d.main:
        save_train_state(run / STATE, k, cfg, model, ema, opt, info)
        shipped = ema if ema is not None else model
        save_checkpoint(run / POLICY, shipped, extra={
            "trained": k > 0, "stage": cfg.stage, "step": k, "steps": cfg.steps, "train_config": cfg.name,
            "data": info["data"], "frames_per_source": info["frames_per_source"], "init": info.get("init"),
            "wall_s": round(info.get("wall_s", 0.0), 1), "ema": ema is not None,
            "dropped_failed_episodes": info.get("dropped_failed_episodes", 0)})
        if (run / METRICS).is_file():
            plot_curves(run / METRICS, run / CURVES, title=f"stage {cfg.stage} ({cfg.name})")
    barrier(d)


def _summary(cfg: TrainConfig, run: Path, k: int, info: dict) -> dict:
    last = {}
    if (run / METRICS).is_file():
        lines = (run / METRICS).read_text().strip().splitlines()
        last = json.loads(lines[-1]) if lines else {}
    return {"stage": cfg.stage, "config": cfg.name, "step": k, "steps": cfg.steps, "done": k >= cfg.steps,
            "loss": last.get("loss"), "wall_s": round(info.get("wall_s", 0.0), 1),
            "checkpoint": str(run / POLICY), "run": str(run)}
