"""Ground-truth pairs of the human-avatar task episodes (HT): the replay is the generator's episode, both views show
the same state with the avatar's hands, and the evaluation CLI scores them (``--pairs ht``)."""

import json

import cv2
import numpy as np
import pytest
import torch

from services.robot_sim.avatar import HumanScene
from services.robot_sim.ego_camera import EgoCamera
from services.robot_sim.tasks import make_task
from tests.alignment.helpers import make_checkpoint
from training.data.generate.ht import make_task_recording
from training.geoformer.aligner import Aligner
from training.geoformer.checkpoint import save_model
from training.geoformer.config import get_config
from training.geoformer.evaluate import evaluate_pairs, main
from training.data.generate.sources import job_seed
from training.geoformer.ht_pairs import HT_TASKS, episode_pairs, ht_pairs
from training.geoformer.model import GeoFormer

pytestmark = pytest.mark.usefixtures("one_thread")
SEED = job_seed("HT", 0)  # the first open_box episode of the generator


@pytest.fixture(scope="module")
def pairs():
    return episode_pairs("open_box", SEED, 3, 48, 64)


def sleeve_pixels(rgb: np.ndarray) -> int:
    """Pixels of the avatar's dark blue sleeves (SLEEVE_RGBA) or of anything as blue."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return int(((b > r + 25) & (b > g + 10) & (b > 40)).sum())


def test_replay_is_the_generators_episode(pairs):
    rec = make_task_recording("HT", "open_box", SEED, hw=(48, 64))
    ks = [int(round(p["t"] * 30)) for p in pairs]
    assert len(pairs) == 3 and ks == sorted(ks) and ks[-1] > ks[0]  # spread over the episode
    assert all(rec.hands_visible[k] for k in ks)                    # only frames the curation keeps
    assert max(abs(p["t"] - rec.video_t[k]) for p, k in zip(pairs, ks)) < 1e-9
    for p, k in zip(pairs, ks):  # the very frames the generator recorded: same state, same head pose
        assert np.array_equal(p["ego"], rec.frames["ego"][k])


def test_both_views_show_the_avatar(pairs):
    with HumanScene(make_task("open_box"), hw=(48, 64), seed=SEED) as scene:  # the hands parked under the table
        empty = scene.render({"top": scene.camera_pose("top"), "ego": EgoCamera(seed=SEED).pose(0.0)})
    for p in pairs:
        assert p["ego"].shape == p["robot"].shape == (48, 64, 3)
        assert sleeve_pixels(p["robot"]) > sleeve_pixels(empty["top"]) + 10
        assert sleeve_pixels(p["ego"]) > sleeve_pixels(empty["ego"]) + 10
        assert not np.array_equal(p["ego"], p["robot"])
        assert p["H_pose"].shape == p["H_calib"].shape == (3, 3)


def test_evaluation_uses_the_task_reference_view(pairs, tmp_path):
    cfg = get_config("tiny")
    torch.manual_seed(0)
    ref = torch.from_numpy(cv2.resize(pairs[0]["robot"], (cfg.width, cfg.height))).permute(2, 0, 1).contiguous()
    save_model(tmp_path / "m.safetensors", GeoFormer(cfg), references={"open_box": ref})  # another state's view
    aligner = Aligner.from_checkpoint(tmp_path / "m.safetensors", "cpu")
    table = evaluate_pairs(pairs[1:], aligner)
    assert {"raw", "geoformer", "geoformer_reference", "reference_view", "geoformer_reference_fill",
            "orb_ransac", "project_inpaint", "project_inpaint_true_pose"} <= set(table)
    assert {"psnr_dynamic", "ssim_dynamic"} <= set(table["geoformer"])  # the pair's own content (the hands)
    assert 0 < table["dynamic_fraction"]["of_pixels"] < 1
    assert table["project_inpaint_true_pose"]["psnr"] > table["raw"]["psnr"]  # the true head pose helps here too
    assert table["reference_view"]["psnr"] > table["reference_view"]["psnr_dynamic"]  # static scene: right there
    assert all(np.isfinite(v) for row in table.values() for v in row.values())


def test_cli_pairs_ht(capsys, tmp_path):
    ckpt = make_checkpoint(tmp_path / "m.safetensors", tasks=HT_TASKS)
    assert main(["--checkpoint", str(ckpt), "--pairs", "ht", "--n", "1", "--episodes", "1", "--tasks",
                 "pick_place", "--height", "48", "--width", "64", "--device", "cpu"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["pairs"] == "ht" and out["n"] == 1 and "geoformer_reference" in out["methods"]


def test_bad_counts_name_the_field():
    with pytest.raises(ValueError, match="frames"):
        episode_pairs("open_box", SEED, 0)
    with pytest.raises(ValueError, match="episodes"):
        ht_pairs(2, episodes=0)
