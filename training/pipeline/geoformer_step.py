"""Stage 2's GeoFormer, trained on the task's own unpaired data (paper Alg. 1: "train GeoFormer on unpaired HT-ego
and R images, then freeze it"): image pools exported from the HT store's ego frames and the R store's top-camera
frames (every ``stride``-th frame; the last episode of each store held out for checkpoint selection), then
``training.geoformer.train`` with the named recipe. Selection uses only unpaired signals (that trainer's rule)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from shared.episodes import Episode, EpisodeStore
from training.geoformer.train import main as geoformer_train

DONE = "done.json"


def export_pools(store: Path, camera: str, view: str, task: str, train_dir: Path, heldout_dir: Path,
                 stride: int, max_frames: int) -> tuple[int, int]:
    """Frames of ``camera`` into <dir>/<task>/<view>/ (PNG); returns (training frames, held-out frames)."""
    s = EpisodeStore(store, create=False)
    idx = s.episode_indices()
    if not idx:
        raise ValueError(f"{store}: no episodes to train GeoFormer on")
    counts = [0, 0]
    for k, i in enumerate(idx):
        held = k == len(idx) - 1 and len(idx) > 1
        ep = Episode(s.episodes_dir / f"episode_{i:06d}")
        if camera not in ep.cameras:
            raise ValueError(f"{ep.path}: no {camera!r} camera (it has {list(ep.cameras)})")
        folder = (heldout_dir if held else train_dir) / task / view
        folder.mkdir(parents=True, exist_ok=True)
        for t in range(0, len(ep), stride):
            if counts[held] >= max_frames:
                break
            cv2.imwrite(str(folder / f"{i:06d}_{t:06d}.png"), cv2.cvtColor(ep.frame(camera, t), cv2.COLOR_RGB2BGR))
            counts[held] += 1
    return counts[0], counts[1]


def train_geoformer(ht: Path, r: Path, task: str, out: Path, config: str, iterations: int, stride: int = 15,
                    max_frames: int = 2000, device: str = "auto") -> dict:
    """Export the pools, train, and return where the selected model is; skipped when ``out`` holds a finished run."""
    done = out / DONE
    if done.is_file():
        return json.loads(done.read_text())
    pools, heldout = out / "pools", out / "pools_heldout"
    n_ego = export_pools(ht, "ego", "ego", task, pools, heldout, stride, max_frames)
    n_rob = export_pools(r, "top", "robot", task, pools, heldout, stride, max_frames)
    argv = ["--data", str(pools), "--heldout-data", str(heldout if n_ego[1] and n_rob[1] else pools),
            "--config", config, "--out", str(out / "run"), "--iterations", str(iterations), "--device", device]
    if geoformer_train(argv) != 0:
        raise RuntimeError("GeoFormer training failed")
    best = out / "run" / "geoformer-best.safetensors"
    model = best if best.is_file() else out / "run" / "geoformer.safetensors"
    result = {"checkpoint": str(model), "config": config, "iterations": iterations,
              "frames": {"ego": n_ego, "robot": n_rob}}
    done.write_text(json.dumps(result))
    return result
