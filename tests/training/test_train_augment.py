"""Training-time image augmentation: the shift is a replicate-padded crop of at most ``max_shift`` pixels, 0 keeps
the geometry, blank camera slots stay blank, and the train config's ``aug_shift_px`` is what the trainer uses."""

import pytest
import torch
import torch.nn.functional as F

import training.train.trainer as trainer
from tests.training.synthetic_store import write_store
from training.train.augment import augment_images
from training.train.config import get_train_config
from training.train.trainer import train_stage


def _images(b=6, h=12, w=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(1, 256, (b, h, w, 3), generator=g, dtype=torch.uint8)


def test_no_shift_and_no_jitter_is_the_identity():
    x = _images()
    y = augment_images(x, torch.Generator().manual_seed(1), max_shift=0, brightness=0.0, contrast=0.0)
    assert torch.equal(x, y)


@pytest.mark.parametrize("p", [1, 4])
def test_each_image_is_a_crop_of_its_padded_self_within_the_bound(p):
    x = _images()
    y = augment_images(x, torch.Generator().manual_seed(2), max_shift=p, brightness=0.0, contrast=0.0)
    padded = F.pad(x.permute(0, 3, 1, 2).float(), (p, p, p, p), mode="replicate").permute(0, 2, 3, 1)
    h, w = x.shape[1:3]
    moved = 0
    for i in range(x.shape[0]):
        offsets = [(dy, dx) for dy in range(2 * p + 1) for dx in range(2 * p + 1)
                   if torch.equal(padded[i, dy:dy + h, dx:dx + w].to(torch.uint8), y[i])]
        assert offsets, f"image {i} is not a crop within +-{p} px"
        moved += (p, p) not in offsets
    assert moved > 0  # some image actually moved


def test_a_blank_slot_stays_blank():
    x = torch.zeros(3, 8, 8, 3, dtype=torch.uint8)
    assert torch.equal(augment_images(x, torch.Generator().manual_seed(0)), x)


def test_the_trainer_shifts_by_the_configs_bound(tmp_path, monkeypatch):
    write_store(tmp_path / "r", "R", [30], source_k=3, cameras=("top", "wrist_left", "wrist_right"))
    seen = []
    real = trainer.augment_images

    def spy(images, generator, max_shift=4, **kw):
        seen.append(max_shift)
        return real(images, generator, max_shift=max_shift, **kw)

    monkeypatch.setattr(trainer, "augment_images", spy)
    cfg = get_train_config("test-tiny-stage3").with_(augment=True, aug_shift_px=0, steps=2)
    train_stage(cfg, [tmp_path / "r"], tmp_path / "run", progress=False, device="cpu")
    assert seen and set(seen) == {0}


def test_aug_shift_flag_and_its_check(capsys):
    from training.train.__main__ import parse

    base = ["--config", "test-tiny-stage3", "--data", "x", "--out", "y"]
    assert parse(base).cfg.aug_shift_px == 4
    assert parse(base + ["--aug-shift", "0"]).cfg.aug_shift_px == 0
    with pytest.raises(SystemExit):
        parse(base + ["--aug-shift", "-1"])
    assert "aug_shift_px: must be >= 0" in capsys.readouterr().err
