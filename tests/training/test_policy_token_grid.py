"""The image encoder's token grid (config ``tokens_hw``): ``cpu-small-t34`` pools each camera's feature map to 3x4
tokens instead of ``cpu-small``'s 2x2."""

from __future__ import annotations

import torch

from training.policy.config import get_config
from training.policy.encoders import ImageEncoder
from training.policy.model import PolicyModel


def test_t34_gives_twelve_tokens_per_camera_and_only_the_position_table_grows():
    small, t34 = get_config("cpu-small"), get_config("cpu-small-t34")
    assert (small.tokens_hw, t34.tokens_hw) == ((2, 2), (3, 4))
    enc = ImageEncoder(t34).eval()
    b = 2
    images = [torch.randint(0, 255, (b, 96, 128, 3), dtype=torch.uint8) for _ in t34.cameras]
    with torch.no_grad():
        tokens = enc(images)
    assert tokens.shape == (b, len(t34.cameras) * 12, t34.width)
    # 8 more tokens per camera, each with its own learned position embedding; nothing else changes
    extra = PolicyModel(t34).num_parameters() - PolicyModel(small).num_parameters()
    assert extra == (12 - 4) * t34.width


def test_each_token_is_its_own_block_of_the_feature_map_in_row_major_order():
    enc = ImageEncoder(get_config("cpu-small-t34")).eval()
    with torch.no_grad():
        assert enc.cnn(torch.zeros(1, 3, 96, 128)).shape[-2:] == (6, 8)  # the CNN's map at the 96x128 input
    c = enc.proj.in_features
    images = [torch.zeros(1, 96, 128, 3, dtype=torch.uint8) for _ in range(3)]

    class Known(torch.nn.Module):  # stands in for the CNN: the encoder's pooling and token order on a known map
        def __init__(self, feat):
            super().__init__()
            self.feat = feat

        def forward(self, x):
            return self.feat.expand(x.shape[0], -1, -1, -1)

    def tokens_for(feat):
        enc.cnn = Known(feat)
        with torch.no_grad():
            return enc(images)[0]

    base = tokens_for(torch.zeros(1, c, 6, 8))
    feat = torch.zeros(1, c, 6, 8)
    feat[0, :, 4:6, 6:8] = 1.0  # the bottom-right 2x2 block: grid cell (2, 3), token 2 * 4 + 3 = 11 of each camera
    changed = (tokens_for(feat) - base).abs().sum(-1) > 1e-6
    assert changed.nonzero().flatten().tolist() == [11, 23, 35]
