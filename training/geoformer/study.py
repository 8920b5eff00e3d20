"""The GeoFormer stability study: short sim runs of one recipe each ("arms"), logged against iteration.

Training and checkpoint selection see only unpaired frames: the training pools, and held-out unpaired pools for
the selection signals (critic gap, coverage). The sim ground truth (held-out pairs: one state from both cameras)
is read only here, to draw the curves and fill the table; nothing it gives flows back into training.

    python -m training.geoformer.study prepare --dir runs/study            # render and cache the sim frames once
    python -m training.geoformer.study run --dir runs/study --arm fixed [--iterations 2400]
    python -m training.geoformer.study report --dir runs/study --arms a,b,c --md docs/geoformer_study.md \
        --png docs/img/geoformer_study.png
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

from training.geoformer.aligner import Aligner
from training.geoformer import checkpoint as ckpt
from training.geoformer.checkpoint import load_model, save_model
from training.geoformer.config import GeoFormerConfig, get_config
from training.geoformer.data import (get_batch, read_pairs, read_pools, save_pairs, save_pools, sim_pairs,
                                     sim_pools)
from training.geoformer.evaluate import evaluate_pairs, image_metrics
from training.geoformer.study_report import markdown_table, plot, read_curve, summary
from training.geoformer.train import Trainer, train

# arm -> (base config, overrides); "paper" is the paper's table at the CPU-sized resolution and widths
SMALL = dict(height=120, width=160, widths=(16, 32, 64, 128, 256), fc_dim=128)
ARMS: dict[str, tuple[str, dict]] = {
    "sim-small-old": ("sim-small", dict(gate_on="history", lambda_cov=1.0, adv_scale="none")),
    "paper-lr": ("paper", SMALL | dict(gate_on="history", adv_scale="none")),
    "gate-current": ("sim-small", dict(gate_on="current", adv_scale="none")),
    "history-8": ("sim-small", dict(gate_on="history", adv_scale="none", history_size=8)),
    "cov-10": ("sim-small", dict(gate_on="history", adv_scale="none", lambda_cov=10.0)),
    "no-perturb": ("sim-small", dict(gate_on="history", adv_scale="none", perturb_std=0.0)),
    "lr1e-5": ("sim-small", dict(gate_on="history", adv_scale="none", lr_predictor=1e-5, lr_critic=1e-5)),
    "ttur": ("sim-small", dict(gate_on="current", adv_scale="none", lr_predictor=1e-5, lr_critic=1e-4)),
    "rms": ("sim-small", dict(gate_on="current", adv_scale="rms")),
    "default": ("default", {}),
    "default-seed1": ("default", dict(seed=1)),
    # the coverage band's lower bound from the rig's nominal calibration instead of the paper's 0.4: the table-plane
    # homography of the nominal head pose covers 0.540 of the ego canvas (``nominal_coverage``), minus 0.05 for
    # head motion. The adversarial term leans on the lower bound (the default sits at 0.42; the truth is ~0.52)
    "cov-nominal": ("default", dict(coverage_min=0.49)),
    "cov-nominal-seed1": ("default", dict(coverage_min=0.49, seed=1)),
}


SHIP_COMMAND = (
    "python -m training.geoformer.train --sim 64 --config default --threads 1 --out runs/geo-default"
    " && python -m training.geoformer.train --sim 64 --config default --seed 1 --threads 1 --out runs/geo-default-seed1"
    " && python -m training.geoformer.study ship --checkpoint runs/geo-default/geoformer-best.safetensors"
    " runs/geo-default-seed1/geoformer-best.safetensors --out models/geoformer-default.safetensors")


def arm_config(arm: str, iterations: int | None = None) -> GeoFormerConfig:
    try:
        base, changes = ARMS[arm]
    except KeyError:
        raise KeyError(f"unknown study arm {arm!r}; valid: {sorted(ARMS)}") from None
    cfg = get_config(base).replace(**changes)
    return cfg.replace(iterations=iterations) if iterations else cfg


def prepare(root: Path, frames: int = 64, heldout: int = 16, pairs: int = 32) -> None:
    """Training pools (scene seeds 0 / 1), held-out unpaired pools (2 / 3), held-out pairs (7) at 240 x 320."""
    cfg = get_config("sim-small")
    if not (root / "train_pools.safetensors").exists():
        save_pools(root / "train_pools.safetensors", sim_pools(cfg, frames=frames, seed=0), {"seeds": [0, 1]})
    if not (root / "heldout_pools.safetensors").exists():
        save_pools(root / "heldout_pools.safetensors", sim_pools(cfg, frames=heldout, seed=2), {"seeds": [2, 3]})
    if not (root / "eval_pairs.safetensors").exists():
        save_pairs(root / "eval_pairs.safetensors", sim_pairs(pairs, 240, 320, seed=7))
    baselines = evaluate_pairs(read_pairs(root / "eval_pairs.safetensors"))
    (root / "baselines.json").write_text(json.dumps(baselines, indent=1))


def ground_truth_metrics(model, pairs: list[dict]) -> dict[str, float]:
    """Study only: mean PSNR / SSIM of the aligned held-out ego frames against the robot view of the same state."""
    aligner = Aligner(copy.deepcopy(model), "cpu", fused=False)
    rows = [image_metrics(aligner.align(p["ego"], p["robot"])[0], p["robot"]) for p in pairs]
    return {k: sum(r[k] for r in rows) / len(rows) for k in rows[0]}


def run(root: Path, arm: str, iterations: int | None = None, eval_every: int = 50, resume: bool = False) -> dict:
    """One arm from scratch, or (``resume``) on from the training state its last run ended with."""
    torch.set_num_threads(1)
    out = root / arm
    cfg = arm_config(arm, iterations).replace(eval_every=eval_every, checkpoint_every=10 ** 9)
    if resume:
        cfg = ckpt.load_training(out / "train_state.safetensors")["cfg"]
    pools, heldout = read_pools(root / "train_pools.safetensors"), read_pools(root / "heldout_pools.safetensors")
    pairs = read_pairs(root / "eval_pairs.safetensors")
    if not resume:
        (out / "log.jsonl").unlink(missing_ok=True)
    trainer = Trainer(cfg, pools, "cpu")
    if resume:
        trainer.load(out / "train_state.safetensors")
    heldout_batch = get_batch(heldout, 32, torch.Generator().manual_seed(12345), trainer.device)
    curve = out / "curve.jsonl"
    curve.parent.mkdir(parents=True, exist_ok=True)
    with open(curve, "a" if resume else "w") as f:
        def on_eval(step: int, signals: dict) -> None:
            row = {"step": step, **signals, **ground_truth_metrics(trainer.inference_model, pairs)}
            if trainer.ema is not None:  # the trained weights themselves, beside their average
                row |= {f"raw_{k}": v for k, v in ground_truth_metrics(trainer.model, pairs).items()}
            f.write(json.dumps(row) + "\n")
            f.flush()
        if not resume:
            on_eval(0, trainer.evaluate(*heldout_batch))
        t0 = time.perf_counter()
        result = train(trainer, iterations or cfg.iterations, out, heldout_batch, on_eval=on_eval)
    result["seconds"] = time.perf_counter() - t0
    (out / "config.json").write_text(cfg.to_json())
    return result


def settings_text(arm: str) -> str:
    """What an arm changes against the old ``sim-small`` recipe (schedule fields left out)."""
    ref, cfg = dataclasses.asdict(get_config("sim-small")), dataclasses.asdict(arm_config(arm))
    skip = {"iterations", "log_every", "eval_every", "checkpoint_every"}
    diff = [f"{k}={cfg[k]}" for k in cfg if k not in skip and cfg[k] != ref[k]]
    return ", ".join(diff) if diff else "sim-small as registered"


def report(root: Path, arms: list[str], md: Path, png: Path) -> str:
    """The Markdown table (written between the ``<!-- study-table -->`` markers of ``md`` when present) and the
    PNG of every arm's held-out PSNR and coverage, plus ``<png stem>_default.png`` with the default arm alone."""
    curves = {a: read_curve(root, a) for a in arms}
    curves = {a: c for a, c in curves.items() if c}
    baselines = json.loads((root / "baselines.json").read_text())
    cfg = get_config("default")
    table = markdown_table([(a, settings_text(a), summary(c, cfg.coverage_min, cfg.coverage_max))
                            for a, c in curves.items()])
    plot(curves, png, baselines)
    if "default" in curves:  # the shipped (EMA) weights, and the trained weights they average
        trained = [{"step": r["step"], "psnr": r["raw_psnr"]} for r in curves["default"] if "raw_psnr" in r]
        plot({"default (EMA: evaluated, selected, shipped)": curves["default"], "default (trained weights)": trained},
             png.with_name(png.stem + "_default.png"), baselines)
    if md.exists():
        text, start, end = md.read_text(), "<!-- study-table -->", "<!-- /study-table -->"
        if start in text and end in text:
            head, rest = text.split(start, 1)
            md.write_text(head + start + "\n" + table + end + rest.split(end, 1)[1])
    return table


def pick_candidate(checkpoints: list[Path]) -> tuple[Path, list[dict]]:
    """Of several runs' selected checkpoints (e.g. seeds), the one with the best unpaired selection score (held-out
    agreement, ``train.selection_score``); ground truth is not read. -> (path, every candidate's signals)."""
    rows = [{"checkpoint": str(c), "step": m.get("step"), **m.get("selection", {})}
            for c, m in ((c, load_model(c)[1]) for c in checkpoints)]
    best = max(range(len(rows)), key=lambda i: rows[i].get("eval_agree", float("-inf")))
    return checkpoints[best], rows


def ship(checkpoints: list[Path] | Path, out: Path, pairs_path: Path, command: str) -> dict:
    """The shipped model: the candidate picked by ``pick_candidate``, its weights in float16 (half the file), its
    meta plus the held-out quality measured here on the ground-truth pairs with the weights as stored (after the
    pick), the candidates and the reproducing command."""
    checkpoints = [checkpoints] if isinstance(checkpoints, Path) else list(checkpoints)
    checkpoint, candidates = pick_candidate(checkpoints)
    model, meta, refs = load_model(checkpoint)
    if not pairs_path.exists():
        save_pairs(pairs_path, sim_pairs(32, 240, 320, seed=7))
    pairs = read_pairs(pairs_path)
    tmp = out.with_name(out.name + ".draft")
    save_model(tmp, model, meta, refs, dtype=torch.float16)
    table = evaluate_pairs(pairs, Aligner.from_checkpoint(tmp, "cpu"))
    tmp.unlink()
    quality = {"pairs": f"{len(pairs)} held-out MuJoCo pairs (scene seeds 7000.., 240x320), same state from both "
                        "cameras", **{m: {k: round(v, 4) for k, v in table[m].items()} for m in table}}
    meta = meta | {"name": out.stem, "iterations": meta.get("step"),
                   "heldout_psnr": round(table["geoformer"]["psnr"], 4),
                   "heldout_ssim": round(table["geoformer"]["ssim"], 4), "quality": quality, "command": command}
    if len(candidates) > 1:
        meta["candidates"] = candidates
    save_model(out, model, meta, refs, dtype=torch.float16)
    return meta


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=("prepare", "run", "report", "ship"))
    ap.add_argument("--checkpoint", nargs="+", help="ship: runs' selected checkpoints (geoformer-best.safetensors);"
                                                      " the best by unpaired held-out agreement is shipped")
    ap.add_argument("--out", default="models/geoformer-default.safetensors", help="ship: where to write")
    ap.add_argument("--dir", default="runs/study")
    ap.add_argument("--arm", default="default", help=f"one of {sorted(ARMS)}")
    ap.add_argument("--arms", default=",".join(ARMS))
    ap.add_argument("--iterations", type=int)
    ap.add_argument("--resume", action="store_true", help="run: continue the arm's last run to --iterations")
    ap.add_argument("--eval-every", type=int, default=50)
    ap.add_argument("--md", default="docs/geoformer_study.md")
    ap.add_argument("--png", default="docs/img/geoformer_study.png")
    args = ap.parse_args(argv)
    root = Path(args.dir)
    if args.command == "prepare":
        prepare(root)
    elif args.command == "run":
        print(json.dumps(run(root, args.arm, args.iterations, args.eval_every, args.resume)))
    elif args.command == "ship":
        print(json.dumps(ship([Path(c) for c in args.checkpoint], Path(args.out), root / "eval_pairs.safetensors",
                              SHIP_COMMAND)))
    else:
        print(report(root, args.arms.split(","), Path(args.md), Path(args.png)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
