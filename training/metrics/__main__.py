"""python -m training.metrics compare STORE_A STORE_B [--out DIR]   action-distribution alignment (IoU_PCA, OVL)
python -m training.metrics pair HUMAN_STORE ROBOT_STORE [--out DIR]  episode + frame pairing (and PSNR of pairs)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from training.metrics.compare import SAMPLES, action_alignment, pair_episodes
from training.metrics.image import psnr
from training.metrics.kde import GRID_POINTS
from training.metrics.pairing import FRAME_STRIDE, LAMBDA_DUR, median_then_mean
from training.metrics.pca_support import GRID_BINS
from training.metrics.plots import plot_kdes, plot_pca_support
from training.metrics.stores import open_episodes, sample_episodes, sample_frames


def cmd_compare(args) -> dict:
    rng = np.random.default_rng(args.seed)
    eps_a, eps_b = open_episodes(args.store_a, args.source_a), open_episodes(args.store_b, args.source_b)
    a = sample_frames([e.action for e in eps_a], args.samples, rng)
    b = sample_frames([e.action for e in eps_b], args.samples, rng)
    res = action_alignment(a, b, args.bins, args.grid)
    labels = (args.label_a or Path(args.store_a).name, args.label_b or Path(args.store_b).name)
    print(f"{labels[0]} ({len(eps_a)} episodes, {len(a)} frames) vs {labels[1]} ({len(eps_b)} episodes, "
          f"{len(b)} frames)")
    print(f"IoU_PCA ({args.bins}x{args.bins}) {res.support.iou:.4f}")
    for name, g in res.groups.items():
        print(f"OVL {name:<11} {g.ovl:.4f}")
    print(f"OVL mean        {res.mean_ovl:.4f}")
    out = {"labels": labels, "episodes": {"a": len(eps_a), "b": len(eps_b)}, "seed": args.seed,
           **res.to_json()}
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        plot_pca_support(res.support, d / "pca_support.png", labels)
        plot_kdes(res.groups, d / "kde.png", labels)
        (d / "alignment.json").write_text(json.dumps(out, indent=1))
        print(f"wrote {d / 'pca_support.png'}, {d / 'kde.png'}, {d / 'alignment.json'}")
    return out


def pair_psnr(ep_h, ep_r, frames, args) -> list[float]:
    return [psnr(ep_h.frame(args.camera_human, i), ep_r.frame(args.camera_robot, j))
            for i, j in zip(frames.frames_ego, frames.frames_robot)]


def cmd_pair(args) -> dict:
    if (args.camera_human is None) != (args.camera_robot is None):
        raise ValueError("--camera-human, --camera-robot: give both or neither")
    rng = np.random.default_rng(args.seed)
    hum = open_episodes(args.human_store, args.source_human, min_steps=2)
    rob = open_episodes(args.robot_store, args.source_robot, min_steps=2)
    n = min(len(hum), len(rob), args.episodes or len(hum))
    hum, rob = sample_episodes(hum, n, rng), sample_episodes(rob, n, rng)
    res = pair_episodes([e.action for e in hum], [e.action for e in rob], args.lambda_dur, args.stride)
    out = {"episodes": n, "lambda_dur": args.lambda_dur, "stride": args.stride, **res.to_json()}
    scores = []
    for p, (e, r), f in zip(out["pairs"], res.pairs, res.frames):
        p["ego"], p["robot"] = hum[e].index, rob[r].index  # store episode indices
        n_frames = "-" if f is None else len(f.frames_ego)
        print(f"human episode {hum[e].index:>4} <-> robot episode {rob[r].index:>4}  C_pair "
              f"{res.cost[e, r]:.4f}  frame pairs {n_frames}" + (f"  skipped: {p['skipped']}" if f is None else ""))
        if f is not None and args.camera_human:
            p["psnr"] = pair_psnr(hum[e], rob[r], f, args)
            scores.append(p["psnr"])
    print(f"mean C_pair {float(np.mean([p['c_pair'] for p in out['pairs']])):.4f} over {n} pairs")
    if scores:
        out["psnr_median_then_mean"] = median_then_mean(scores)
        print(f"PSNR (per-pair median, then mean) {out['psnr_median_then_mean']:.3f} dB")
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "pairing.json").write_text(json.dumps(out, indent=1))
        print(f"wrote {d / 'pairing.json'}")
    return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m training.metrics", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("compare", help="IoU_PCA and per-group OVL between the actions of two stores")
    c.add_argument("store_a")
    c.add_argument("store_b")
    c.add_argument("--out", help="folder for pca_support.png, kde.png, alignment.json")
    c.add_argument("--source-a", help="only episodes of this source tag in STORE_A (HB, HT, G, R)")
    c.add_argument("--source-b", help="only episodes of this source tag in STORE_B")
    c.add_argument("--label-a")
    c.add_argument("--label-b")
    c.add_argument("--samples", type=int, default=SAMPLES, help="random frames per store (default %(default)s)")
    c.add_argument("--bins", type=int, default=GRID_BINS, help="PCA grid cells per axis (default %(default)s)")
    c.add_argument("--grid", type=int, default=GRID_POINTS, help="KDE grid points (default %(default)s)")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=cmd_compare)
    q = sub.add_parser("pair", help="Hungarian episode pairing and DTW frame pairing, human vs robot")
    q.add_argument("human_store")
    q.add_argument("robot_store")
    q.add_argument("--out", help="folder for pairing.json")
    q.add_argument("--source-human", help="only episodes of this source tag in HUMAN_STORE")
    q.add_argument("--source-robot", help="only episodes of this source tag in ROBOT_STORE")
    q.add_argument("--episodes", type=int, help="episodes sampled from each store (default: as many as both have)")
    q.add_argument("--lambda-dur", type=float, default=LAMBDA_DUR, help="duration penalty (default %(default)s)")
    q.add_argument("--stride", type=int, default=FRAME_STRIDE, help="frame sampling stride (default %(default)s)")
    q.add_argument("--camera-human", help="camera of the human episodes for PSNR of the frame pairs")
    q.add_argument("--camera-robot", help="camera of the robot episodes for PSNR of the frame pairs")
    q.add_argument("--seed", type=int, default=0)
    q.set_defaults(func=cmd_pair)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
