"""The shipped default model (models/geoformer-default.safetensors): small enough for the repo, loads as the
registered "default" config, carries its provenance (training data, iterations, held-out PSNR / SSIM, the
reproducing command, documented in the README and the study), and aligns a frame; ``study.ship`` writes such
files (float16 weights, meta measured on the stored weights)."""

import json
from pathlib import Path

import numpy as np
import torch

from tests.conftest import REPO
from training.geoformer import checkpoint as ckpt
from training.geoformer.aligner import Aligner
from training.geoformer.config import get_config
from training.geoformer.data import save_pairs, synthetic_pairs
from training.geoformer.model import GeoFormer
from training.geoformer.study import ship

DEFAULT = REPO / "models" / "geoformer-default.safetensors"


def test_default_model_file_is_small_and_loads_as_the_default_config():
    assert DEFAULT.stat().st_size <= 20 * 1024 * 1024
    model, meta, refs = ckpt.load_model(DEFAULT)
    assert model.cfg == get_config("default").replace(seed=model.cfg.seed)  # the recipe; the run's seed
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert set(refs) == {"open_box", "pick_place"}
    for key in ("data", "iterations", "heldout_psnr", "heldout_ssim", "command", "selection", "quality"):
        assert key in meta, key
    assert meta["iterations"] <= model.cfg.iterations
    assert meta["heldout_psnr"] > meta["quality"]["raw"]["psnr"]  # better than the unaligned ego frame


def test_reproducing_command_is_documented():
    _, meta, _ = ckpt.load_model(DEFAULT)
    for doc in ("training/geoformer/README.md", "docs/geoformer_study.md"):
        text = (REPO / doc).read_text()
        for part in meta["command"].split(" && "):
            assert part in text, (doc, part)


def test_default_model_aligns_a_frame():
    aligner = Aligner.from_checkpoint(DEFAULT, "cpu")
    robot = aligner.references["open_box"].permute(1, 2, 0).numpy()
    ego = np.ascontiguousarray(robot[::-1])  # any RGB frame of any size
    out, T = aligner.align(ego, robot)
    assert out.shape == ego.shape and out.dtype == np.uint8 and torch.isfinite(T).all()


def test_ship_stores_float16_weights_and_measured_meta(tmp_path: Path):
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = GeoFormer(cfg)
    src = tmp_path / "best.safetensors"
    ckpt.save_model(src, model, {"step": 7, "data": "synthetic", "selection": {"eval_agree": 1.0}})
    save_pairs(tmp_path / "pairs.safetensors", synthetic_pairs(2, 48, 64, seed=3))
    meta = ship(src, tmp_path / "m.safetensors", tmp_path / "pairs.safetensors", "python -m x")
    assert meta["iterations"] == 7 and meta["command"] == "python -m x" and meta["data"] == "synthetic"
    loaded, stored_meta, _ = ckpt.load_model(tmp_path / "m.safetensors")
    assert stored_meta == json.loads(json.dumps(meta))
    assert (tmp_path / "m.safetensors").stat().st_size < 0.6 * src.stat().st_size  # half-size weights
    for a, b in zip(model.parameters(), loaded.parameters()):
        assert torch.allclose(a, b, atol=1e-3, rtol=1e-3)
    assert meta["heldout_psnr"] == round(meta["quality"]["geoformer"]["psnr"], 4)


def test_ship_picks_the_candidate_with_the_best_unpaired_agreement(tmp_path: Path):
    cfg = get_config("tiny")
    paths = []
    for seed, agree in ((0, 11.0), (1, 12.5), (2, 9.0)):
        torch.manual_seed(seed)
        paths.append(tmp_path / f"seed{seed}.safetensors")
        ckpt.save_model(paths[-1], GeoFormer(cfg), {"step": 10 + seed, "selection": {"eval_agree": agree}})
    save_pairs(tmp_path / "pairs.safetensors", synthetic_pairs(1, 48, 64, seed=3))
    meta = ship(paths, tmp_path / "m.safetensors", tmp_path / "pairs.safetensors", "cmd")
    assert meta["step"] == 11 and [c["eval_agree"] for c in meta["candidates"]] == [11.0, 12.5, 9.0]
    torch.manual_seed(1)
    expected = GeoFormer(cfg)
    for a, b in zip(expected.parameters(), ckpt.load_model(tmp_path / "m.safetensors")[0].parameters()):
        assert torch.allclose(a, b, atol=1e-3, rtol=1e-3)
