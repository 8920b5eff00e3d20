"""GeoFormer training, top to bottom: the history buffer, one training step (WGAN-GP critic updates behind the
score-margin gate, then the predictor update, then its EMA), the unpaired held-out eval, checkpoint selection from
unpaired signals only, checkpoints, main. The data (task pools, ``get_batch``, the synthetic and sim sources) is
``training.geoformer.data``; why the default recipe looks as it does is docs/geoformer_study.md.

    python -m training.geoformer.train --sim 64 --config default --threads 1 --out runs/geo-default  # MuJoCo pools
    python -m training.geoformer.train --data DIR [--heldout-data DIR2] --config default --out runs/geo [--resume CKPT]
    python -m training.geoformer.train --synthetic --config tiny-default --out /tmp/geo       # self-contained demo

DIR holds one folder per task with ``ego/`` and ``robot/`` image files (PNG/JPEG). Training is unpaired: every ego
image is paired with a random robot image of the same task's pool (Appendix "Alignment process").
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import torch

from training.device import select_device
from training.geoformer import checkpoint as ckpt
from training.geoformer.config import GeoFormerConfig, config_names, get_config
from training.geoformer.critic import Critic
from training.geoformer.data import TaskPool, get_batch, load_pools, sim_pools, synthetic_pools
from training.geoformer.losses import (adversarial_loss, coverage_loss, critic_loss, displacement_loss,
                                       generator_loss, gradient_penalty, score_margin_gate)
from training.geoformer.model import GeoFormer
from training.geoformer.warp import composite, inverse_align, warp_with_mask
from training.threads import set_torch_threads, thread_count


# ----------------------------------------------------------------------------------------------- history
class History:
    """Ring buffer of recent composites I_rob+ego for the critic (Appendix "Loss design")."""

    def __init__(self, capacity: int):
        self.capacity, self.buf, self.filled, self.ptr = capacity, None, 0, 0

    def push(self, x: torch.Tensor) -> None:
        if self.buf is None:
            self.buf = torch.empty(self.capacity, *x.shape[1:], dtype=x.dtype, device=x.device)
        for img in x.detach():
            self.buf[self.ptr] = img
            self.ptr = (self.ptr + 1) % self.capacity
            self.filled = min(self.filled + 1, self.capacity)

    def sample(self, n: int, gen: torch.Generator) -> torch.Tensor:
        idx = torch.randint(self.filled, (n,), generator=gen)
        return self.buf[idx.to(self.buf.device)]


# ----------------------------------------------------------------------------------------------------- step
class Trainer:
    def __init__(self, cfg: GeoFormerConfig, pools: dict[str, TaskPool], device: str | torch.device = "cpu"):
        if cfg.predictor_updates != 1:
            raise ValueError("predictor_updates: only 1 predictor update per iteration is implemented")
        self.cfg, self.pools, self.device = cfg, pools, select_device(device)
        torch.manual_seed(cfg.seed)  # network initialisation
        self.model = GeoFormer(cfg).to(self.device)
        self.ema = copy.deepcopy(self.model).requires_grad_(False) if cfg.ema_decay > 0 else None
        self.critic = Critic(cfg).to(self.device)
        self.opt_g = torch.optim.Adam(self.model.parameters(), lr=cfg.lr_predictor, betas=cfg.adam_betas)
        self.opt_c = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, betas=cfg.adam_betas)
        self.gen = torch.Generator().manual_seed(cfg.seed)  # every sampling draw (CPU: same on any device)
        self.history = History(cfg.history_size)
        self.step_count = 0
        self.best_score = float("-inf")  # of the selected checkpoint (``selection_score``)
        # critic scores in the units the adversarial term and the gate use: raw (the paper), or per pixel: a critic
        # with unit gradient norm (eq. (17)) changes by at most the RMS pixel difference times sqrt(3 H W)
        self.score_unit = (3 * cfg.height * cfg.width) ** 0.5 if cfg.adv_scale == "rms" else 1.0

    def randn(self, *shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=self.gen).to(self.device)

    def forward(self, ego: torch.Tensor, rob: torch.Tensor, perturb: bool = True):
        p0 = self.cfg.perturb_std * self.randn(ego.shape[0], 8) if perturb else None
        p, deltas = self.model(ego, rob, p0)
        rob_warp, mask = warp_with_mask(rob, self.model.transform(p))
        return composite(rob_warp, mask, ego), mask, deltas

    def step(self) -> dict[str, float]:
        cfg = self.cfg
        ego, rob = get_batch(self.pools, cfg.batch_size, self.gen, self.device)
        comp, mask, deltas = self.forward(ego, rob)
        self.history.push(comp)
        # critic: up to max_critic_updates WGAN-GP updates on history composites, gated by the score margin
        critic_updates, gap = 0, float("nan")
        for _ in range(cfg.max_critic_updates):
            fake = self.history.sample(ego.shape[0], self.gen)
            s_real, s_fake = self.critic.score(ego), self.critic.score(fake)
            with torch.no_grad():  # the gate's s_fake: the history sample, or what the predictor makes now
                s_gate = s_fake.detach() if cfg.gate_on == "history" else self.critic.score(comp.detach())
            gap = float((s_real.mean() - s_gate.mean()).item()) / self.score_unit
            if score_margin_gate(s_real.detach() / self.score_unit, s_gate / self.score_unit, cfg.critic_margin):
                break
            alpha = torch.rand(ego.shape[0], generator=self.gen).to(self.device)
            penalty = gradient_penalty(self.critic, ego, fake, alpha)
            loss_c = critic_loss(s_real, s_fake, penalty, cfg.lambda_grad)
            self.opt_c.zero_grad(set_to_none=True)
            loss_c.backward()
            self.opt_c.step()
            critic_updates += 1
        # predictor: L_G = L_adv + lambda_disp L_disp + lambda_cov L_cov, gradient norm clipped
        self.critic.requires_grad_(False)
        l_adv = adversarial_loss(self.critic.score(comp)) / self.score_unit  # per-pixel units with "rms"
        self.critic.requires_grad_(True)
        l_disp = displacement_loss(deltas)
        l_cov = coverage_loss(mask, cfg.coverage_min, cfg.coverage_max)
        loss_g = generator_loss(l_adv, l_disp, l_cov, cfg.lambda_disp, cfg.lambda_cov)
        self.opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
        self.opt_g.step()
        self.step_count += 1
        if self.ema is not None:
            self.update_ema()
        return {"step": self.step_count, "loss_g": loss_g.item(), "l_adv": l_adv.item(), "l_disp": l_disp.item(),
                "l_cov": l_cov.item(), "coverage": mask.mean().item(), "critic_gap": gap,
                "critic_updates": critic_updates, "grad_norm": float(grad_norm)}

    @torch.no_grad()
    def update_ema(self) -> None:
        """Polyak average of the predictor's weights, decay warmed up as min(d, (1 + t) / (10 + t))."""
        d = min(self.cfg.ema_decay, (1 + self.step_count) / (10 + self.step_count))
        for e, p in zip(self.ema.parameters(), self.model.parameters()):
            e.lerp_(p, 1.0 - d)

    @property
    def inference_model(self) -> GeoFormer:
        """The predictor that is evaluated, selected and shipped: the EMA when enabled, else the trained one."""
        return self.ema if self.ema is not None else self.model

    # ------------------------------------------------------------------------------------------------- eval
    @torch.no_grad()
    def evaluate(self, ego: torch.Tensor, rob: torch.Tensor, model: GeoFormer | None = None) -> dict[str, float]:
        """Unpaired held-out signals, inference mode (no perturbation): the critic gap real - composite (score
        units), the mean coverage, and the agreement: PSNR of the aligned ego frames (paper eq. (5)) against
        the robot frames they were drawn with, other states of the same task (what the scenes share: table,
        fixtures, the robot at rest). ``model``: another predictor judged by this critic (default: the inference
        model)."""
        model = self.inference_model if model is None else model
        p, deltas = model(ego, rob)
        T = model.transform(p)
        rob_warp, mask = warp_with_mask(rob, T)
        comp = composite(rob_warp, mask, ego)
        gap = (self.critic.score(ego).mean() - self.critic.score(comp).mean()) / self.score_unit
        mse = (inverse_align(ego, T) - rob).pow(2).flatten(1).mean(1).clamp_min(1e-10)
        return {"eval_gap": gap.item(), "eval_coverage": mask.mean().item(),
                "eval_disp": displacement_loss(deltas).item(), "eval_agree": (-10 * mse.log10()).mean().item()}

    # ------------------------------------------------------------------------------------------- checkpoint
    def save(self, path: str | Path) -> None:
        hist = self.history.buf[:self.history.filled] if self.history.buf is not None else torch.zeros(0)
        ckpt.save_training(path, self.cfg, self.step_count, self.model, self.critic, self.opt_g, self.opt_c,
                           hist, self.gen, extra={"history_ptr": self.history.ptr, "best_score": self.best_score},
                           ema=self.ema)

    def load(self, path: str | Path) -> None:
        state = ckpt.load_training(path)
        if state["cfg"] != self.cfg:
            raise ValueError(f"{path}: checkpoint config differs from this trainer's config")
        self.model.load_state_dict(state["model"])
        if self.ema is not None:
            self.ema.load_state_dict(state["ema"] or state["model"])
        self.critic.load_state_dict(state["critic"])
        self.opt_g.load_state_dict(state["opt_g"])
        self.opt_c.load_state_dict(state["opt_c"])
        self.gen.set_state(state["rng"])
        self.step_count = state["step"]
        hist = state["history"]
        self.history = History(self.cfg.history_size)
        if hist.ndim == 4 and len(hist):
            self.history.push(hist.to(self.device))
            self.history.ptr = int(state["meta"].get("history_ptr", self.history.ptr))
        self.best_score = float(state["meta"].get("best_score", float("-inf")))


# ---------------------------------------------------------------------------------------------- selection
def selection_score(signals: dict[str, float], cfg: GeoFormerConfig) -> float | None:
    """Checkpoint selection from unpaired held-out signals only: None (not eligible) while the held-out coverage
    is outside [c_min, c_max], else the agreement (PSNR of aligned held-out ego frames against robot frames of
    other states of the same task). No ground-truth pair is ever read here."""
    if not cfg.coverage_min <= signals["eval_coverage"] <= cfg.coverage_max:
        return None
    return signals["eval_agree"]


def train(trainer: Trainer, iterations: int, out: Path, eval_batch, log=print, on_eval=None,
          data: str = "") -> dict[str, float]:
    """Steps to ``iterations``; every ``eval_every`` the unpaired held-out signals of ``eval_batch`` (ego, robot
    of the same tasks, never paired), the selected checkpoint ``geoformer-best.safetensors`` when they improve."""
    cfg, t0, last = trainer.cfg, time.perf_counter(), {}
    out.mkdir(parents=True, exist_ok=True)
    refs = {t: p.robot[0] for t, p in trainer.pools.items()}
    with open(out / "log.jsonl", "a") as logf:
        while trainer.step_count < iterations:
            last = trainer.step()
            if trainer.step_count % cfg.eval_every == 0 or trainer.step_count == iterations:
                last |= trainer.evaluate(*eval_batch)
                score = selection_score(last, cfg)
                last["selected"] = score is not None and score > trainer.best_score
                if last["selected"]:
                    trainer.best_score = score
                    meta = {"step": trainer.step_count, "data": data, "selection": {
                        k: last[k] for k in ("eval_gap", "eval_coverage", "eval_agree")}}
                    ckpt.save_model(out / "geoformer-best.safetensors", trainer.inference_model, meta, refs)
                if on_eval is not None:
                    on_eval(trainer.step_count, last)
            logf.write(json.dumps(last) + "\n")
            if trainer.step_count % cfg.log_every == 0 or trainer.step_count == iterations:
                rate = trainer.step_count / max(time.perf_counter() - t0, 1e-9)
                log(f"[{trainer.step_count}/{iterations}] loss_g={last['loss_g']:.4f} gap={last['critic_gap']:.3f}"
                    f" cov={last['coverage']:.3f} critic_updates={last['critic_updates']} ({rate:.2f} it/s)")
            if trainer.step_count % cfg.checkpoint_every == 0 or trainer.step_count == iterations:
                trainer.save(out / "train_state.safetensors")
                ckpt.save_model(out / "geoformer.safetensors", trainer.inference_model,
                                meta={"step": trainer.step_count, "data": data}, references=refs)
    return last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="paper", help=f"one of {config_names()}")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="folder of <task>/{ego,robot}/ images")
    src.add_argument("--synthetic", action="store_true", help="synthetic task pools with known homographies")
    src.add_argument("--sim", type=int, metavar="FRAMES", help="MuJoCo task pools: FRAMES ego + robot frames per task")
    ap.add_argument("--heldout", type=int, default=16, metavar="FRAMES",
                    help="with --sim: held-out unpaired frames per task and view (scene seeds seed+2, seed+3)")
    ap.add_argument("--heldout-data", help="with --data: a folder of held-out <task>/{ego,robot}/ images")
    ap.add_argument("--out", required=True)
    ap.add_argument("--iterations", type=int)
    ap.add_argument("--resume", help="training checkpoint to continue from")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    ap.add_argument("--threads", type=thread_count, help="torch intra-op threads (1: bit-reproducible CPU runs)")
    ap.add_argument("--seed", type=int, help="the trainer's seed (initialisation, sampling; default: the config's)")
    ap.add_argument("--data-seed", type=int, default=0, help="scene seed of --sim / --synthetic pools (held-out: +2)")
    args = ap.parse_args(argv)
    set_torch_threads(args.threads)
    cfg = get_config(args.config)
    cfg = cfg if args.seed is None else cfg.replace(seed=args.seed)
    ds = args.data_seed
    if args.synthetic:
        pools, heldout = synthetic_pools(cfg, seed=ds), synthetic_pools(cfg, frames=8, seed=ds + 2)
        data = "synthetic planar task pools"
    elif args.sim:
        pools, heldout = sim_pools(cfg, frames=args.sim, seed=ds), sim_pools(cfg, frames=args.heldout, seed=ds + 2)
        data = (f"MuJoCo sim, tasks {sorted(pools)}: {args.sim} ego (moving head camera, scene seeds 0..) and "
                f"{args.sim} robot top-camera frames (other states) per task, unpaired; {args.heldout} held-out")
    else:
        pools = load_pools(args.data, cfg)
        heldout = load_pools(args.heldout_data, cfg) if args.heldout_data else pools
        data = f"image folders {args.data} (held-out: {args.heldout_data or 'the training pools'})"
    trainer = Trainer(cfg, pools, args.device)
    if args.resume:
        trainer.load(args.resume)
    eval_batch = get_batch(heldout, 32, torch.Generator().manual_seed(12345), trainer.device)
    last = train(trainer, args.iterations or cfg.iterations, Path(args.out), eval_batch, data=data)
    print(json.dumps(last))
    return 0


if __name__ == "__main__":
    sys.exit(main())
