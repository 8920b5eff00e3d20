"""GeoFormer alignment benchmark: per-frame latency of predict T + inverse-align (paper eq. (5) = eq. (14)) at
240x320, fp32, batch 1 and batch 8, eager vs the fused inference path, side by side with the ORB+RANSAC and
Project+Inpaint baselines on the same frames, in the same run (rounds interleave the paths so machine noise hits
all alike). Also: the floating-point floor = GFLOP per frame / the best fp32 matmul rate sampled in every round,
``ratio_to_floor_b8`` / ``ratio_to_floor_b1`` = fused median / floor, and the fused-vs-eager output difference
(must stay within 1e-4). Image decoding and model loading are excluded, as in the paper.

On a shared machine the wall-clock medians include the time other processes hold the cores; the same figures in
process CPU time (``*_cpu_*``, ``ratio_to_floor_cpu_*``, floor from the matmul's CPU time) leave that out. They are
reported for ``--threads 1`` only (with more threads, OpenMP's spin-waiting counts as CPU time).

    .venv/bin/python bench/alignment.py [--rounds 6] [--threads 1] [--device cpu|cuda] [--checkpoint CKPT]
Last line: one JSON object of the figures. ``--device cuda`` without a GPU prints a note and reports cuda: null.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# OpenMP threads that sleep when idle instead of spinning: on a machine whose cores are shared with other
# processes, spinning workers turn every parallel region into a wait for a descheduled thread (measured
# here: 20x slower at 2 threads). Set before torch loads OpenMP; an OMP_WAIT_POLICY in the env wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from training.device import select_device  # noqa: E402
from training.geoformer.baselines import OrbRansac, project_inpaint  # noqa: E402
from training.geoformer.checkpoint import load_model  # noqa: E402
from training.geoformer.config import get_config  # noqa: E402
from training.geoformer.data import synthetic_pairs  # noqa: E402
from training.geoformer.fused import FusedCascade  # noqa: E402
from training.geoformer.model import GeoFormer, same_size  # noqa: E402
from training.geoformer.sl3 import sl3_exp_series_lean  # noqa: E402
from training.geoformer.warp import inverse_align, inverse_align_lean  # noqa: E402


def gflop_per_frame(cfg) -> float:
    """Multiply-adds x 2 of the N predictors (convs, FC, head); warps and pooling are not counted."""
    total, cin = 0, 6
    for k, w in enumerate(cfg.widths):
        h, wd = same_size(cfg.height, k + 1), same_size(cfg.width, k + 1)
        total += 2 * h * wd * w * cin * 16
        cin = w + 6
    levels = len(cfg.widths)
    total += 2 * cin * same_size(cfg.height, levels) * same_size(cfg.width, levels) * cfg.fc_dim
    total += 2 * cfg.fc_dim * cfg.warp_dim
    return cfg.num_steps * total / 1e9


def matmul_gflops(device: torch.device, n: int = 2048, reps: int = 6, clock=time.perf_counter) -> float:
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    best = float("inf")
    for _ in range(reps):
        t0 = clock()
        a @ b
        if device.type == "cuda":
            torch.cuda.synchronize()
        best = min(best, clock() - t0)
    return 2 * n ** 3 / best / 1e9


def memory_gbs(mb: int = 256, reps: int = 5) -> float:
    """Sustained memory bandwidth (read + write) of one large tensor copy, GB/s."""
    a = torch.empty(mb << 18)
    b = torch.empty_like(a)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        b.copy_(a)
        best = min(best, time.perf_counter() - t0)
    return 2 * a.numel() * 4 / best / 1e9


def stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p95": float(np.percentile(a, 95))}


def run_device(device: torch.device, model: GeoFormer, fused: FusedCascade, ego: torch.Tensor, rob: torch.Tensor,
               rounds: int, per_round: int, orb_frames=None) -> dict:
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    paths = {
        "eager": lambda e, r: inverse_align(e, model.transform(model(e, r)[0])),
        "fused": lambda e, r: inverse_align_lean(e, sl3_exp_series_lean(fused(e, r), model.cfg.exp_terms)),
    }
    times: dict[str, list[float]] = {f"{p}_b{b}{c}": [] for p in paths for b in (1, 8) for c in ("", "_cpu")}
    times |= {"orb_ransac_b1": [], "project_inpaint_b1": []} if orb_frames else {}
    rates: dict[str, list[float]] = {"wall": [], "cpu": []}
    orb = OrbRansac()

    def timed(key: str, fn, e, r) -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        fn(e, r)
        sync()
        n = e.shape[0]
        times[key].append((time.perf_counter() - t0) * 1e3 / n)
        times[key + "_cpu"].append((time.process_time() - c0) * 1e3 / n)

    with torch.no_grad():
        for fn in paths.values():  # warm-up (allocator, oneDNN primitive caches, packed weights)
            fn(ego[:1], rob[:1]), fn(ego, rob)
        sync()
        for _ in range(rounds):
            rates["wall"].append(matmul_gflops(device, reps=3))  # the floor, sampled beside the paths
            rates["cpu"].append(matmul_gflops(device, reps=3, clock=time.process_time))
            for name, fn in paths.items():
                for i in range(per_round):
                    timed(f"{name}_b1", fn, ego[i % 8:i % 8 + 1], rob[i % 8:i % 8 + 1])
                timed(f"{name}_b8", fn, ego, rob)
            for i in range(per_round if orb_frames else 0):
                pair = orb_frames[i % len(orb_frames)]
                t0 = time.perf_counter()
                orb.align(pair["ego"], pair["robot"])
                times["orb_ransac_b1"].append((time.perf_counter() - t0) * 1e3)
                t0 = time.perf_counter()
                project_inpaint(pair["ego"], pair["H_calib"])
                times["project_inpaint_b1"].append((time.perf_counter() - t0) * 1e3)
        # fused == eager (outputs: p and the aligned frames)
        p_e, p_f = model(ego, rob)[0], fused(ego, rob)
        a_e = inverse_align(ego, model.transform(p_e))
        a_f = inverse_align_lean(ego, sl3_exp_series_lean(p_f, model.cfg.exp_terms))
    out = {f"{k}_ms": stats(v) for k, v in times.items()}
    out["matmul_gflops"], out["matmul_gflops_cpu"] = max(rates["wall"]), max(rates["cpu"])
    out["fused_vs_eager_max_abs_p"] = float((p_e - p_f).abs().max())
    out["fused_vs_eager_max_abs_T"] = float((model.transform(p_e) - model.transform(p_f)).abs().max())
    # aligned frames in 8-bit grey levels (a 1e-6 shift of T moves sharp edges by ~1e-4 px)
    out["fused_vs_eager_max_abs_image_levels"] = float((a_e - a_f).abs().max() * 255)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--per-round", type=int, default=5, help="batch-1 frames per path per round")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1, the documented config; 0: torch's default)")
    ap.add_argument("--device", default="cpu", help="cpu | cuda (cuda also runs the cpu figures)")
    ap.add_argument("--checkpoint", help="GeoFormer checkpoint (default: the paper config, random init seed 0)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.checkpoint:
        model = load_model(args.checkpoint)[0]
    else:
        torch.manual_seed(0)
        model = GeoFormer(get_config("paper"))
    cfg = model.cfg
    pairs = synthetic_pairs(8, cfg.height, cfg.width, seed=3)
    to = lambda k: torch.stack([torch.from_numpy(p[k]).permute(2, 0, 1) for p in pairs]).float() / 255  # noqa
    ego, rob = to("ego"), to("robot")

    gflop = gflop_per_frame(cfg)
    cpu = torch.device("cpu")
    rate = matmul_gflops(cpu)
    bw = memory_gbs()
    fc_mb = sum(p.fc.weight.numel() for p in model.predictors) * 4 / 1e6
    model = model.eval()
    res = {"input": f"{cfg.height}x{cfg.width}", "dtype": "float32", "threads": torch.get_num_threads(),
           "gflop_per_frame": gflop, "matmul_gflops": rate, "fp32_floor_ms": gflop / rate * 1e3,
           "memory_gbs": bw, "fc_weights_mb": fc_mb, "fc_weight_read_floor_b1_ms": fc_mb / 1e3 / bw * 1e3}
    res["cpu"] = run_device(cpu, model, FusedCascade(model), ego, rob, args.rounds, args.per_round, pairs)
    rate = res["matmul_gflops"] = max(rate, res["cpu"].pop("matmul_gflops"))  # best rate seen in the run
    res["fp32_floor_ms"] = gflop / rate * 1e3
    cpu_floor = gflop / res["cpu"].pop("matmul_gflops_cpu") * 1e3
    c = res["cpu"]
    res["ratio_to_floor_b8"] = c["fused_b8_ms"]["median"] / res["fp32_floor_ms"]
    res["ratio_to_floor_b1"] = c["fused_b1_ms"]["median"] / res["fp32_floor_ms"]
    one = res["threads"] == 1  # CPU-time figures: one thread only (see the docstring)
    res["fp32_floor_cpu_ms"] = cpu_floor if one else None
    res["ratio_to_floor_cpu_b8"] = c["fused_b8_cpu_ms"]["median"] / cpu_floor if one else None
    res["ratio_to_floor_cpu_b1"] = c["fused_b1_cpu_ms"]["median"] / cpu_floor if one else None
    res["cuda"] = None
    if args.device.startswith("cuda"):
        try:
            dev = select_device(args.device)
        except ValueError as e:
            print(f"note: {e}: CUDA figures skipped")
        else:
            gm = GeoFormer(cfg).to(dev).eval()
            gm.load_state_dict(model.state_dict())
            res["cuda"] = run_device(dev, gm, FusedCascade(gm), ego.to(dev), rob.to(dev), args.rounds,
                                     args.per_round)
            res["cuda"]["device_name"] = torch.cuda.get_device_name(dev)
            res["cuda"]["matmul_gflops"] = max(res["cuda"]["matmul_gflops"], matmul_gflops(dev))
            res["cuda"].pop("matmul_gflops_cpu")

    print(f"GeoFormer @ {res['input']} fp32, {res['threads']} threads: {gflop:.2f} GFLOP/frame, best matmul "
          f"{rate:.0f} GFLOP/s -> fp32 floor {res['fp32_floor_ms']:.1f} ms/frame; at batch 1 the FC layers also "
          f"read {fc_mb:.0f} MB of weights per frame: {res['fc_weight_read_floor_b1_ms']:.1f} ms at {bw:.0f} GB/s")
    for k, v in c.items():
        if k.endswith("_ms") and (one or "_cpu" not in k):
            print(f"  {k[:-3]:22s} mean {v['mean']:7.2f}  median {v['median']:7.2f}  p95 {v['p95']:7.2f} ms/frame")
    print(f"  fused / eager median: b1 {c['fused_b1_ms']['median'] / c['eager_b1_ms']['median']:.3f}, "
          f"b8 {c['fused_b8_ms']['median'] / c['eager_b8_ms']['median']:.3f}; fused vs ORB+RANSAC b1: "
          f"{c['fused_b1_ms']['median'] / c['orb_ransac_b1_ms']['median']:.2f}x")
    print(f"  fused vs eager: max |dp| {c['fused_vs_eager_max_abs_p']:.2e}, max |dT| "
          f"{c['fused_vs_eager_max_abs_T']:.2e} (limit 1e-4); aligned frames differ by at most "
          f"{c['fused_vs_eager_max_abs_image_levels']:.3f} of 255 grey levels")
    print(f"  fused / fp32 floor (medians): b8 {res['ratio_to_floor_b8']:.2f}x (goal 1.6), b1 "
          f"{res['ratio_to_floor_b1']:.2f}x (goal 2.0)" + (f"; in CPU time b8 {res['ratio_to_floor_cpu_b8']:.2f}x, "
                                                         f"b1 {res['ratio_to_floor_cpu_b1']:.2f}x" if one else ""))
    if res["cuda"]:
        g = res["cuda"]
        print(f"  CUDA ({g['device_name']}): fused b1 median {g['fused_b1_ms']['median']:.2f} ms, "
              f"b8 {g['fused_b8_ms']['median']:.2f} ms/frame")
    flat = {k: res[k] for k in ("gflop_per_frame", "matmul_gflops", "fp32_floor_ms", "memory_gbs",
                                "fc_weights_mb", "fc_weight_read_floor_b1_ms", "threads", "ratio_to_floor_b8",
                                "ratio_to_floor_b1", "fp32_floor_cpu_ms", "ratio_to_floor_cpu_b8",
                                "ratio_to_floor_cpu_b1")}
    for k, v in c.items():
        if k.endswith("_cpu_ms") and not one:
            continue
        if k.endswith("_ms"):
            flat |= {f"{k[:-3]}_{s}_ms": x for s, x in v.items()}
        else:
            flat[k] = v
    flat["fused_over_eager_b1_median"] = c["fused_b1_ms"]["median"] / c["eager_b1_ms"]["median"]
    flat["fused_over_eager_b8_median"] = c["fused_b8_ms"]["median"] / c["eager_b8_ms"]["median"]
    flat["fused_over_orb_ransac_b1_median"] = c["fused_b1_ms"]["median"] / c["orb_ransac_b1_ms"]["median"]
    flat["cuda"] = None if res["cuda"] is None else {k: (v["median"] if isinstance(v, dict) else v)
                                                     for k, v in res["cuda"].items()}
    print(json.dumps(flat))


if __name__ == "__main__":
    main()
