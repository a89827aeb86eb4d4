"""Parameter counts of the paper preset against DeepV2D's networks, counted layer by layer.

The reference is written out from DeepV2D's TensorFlow code (motion.py, depth.py, hg.py,
layer_ops.py, pose_regressors.py; avg view pooling, per-pair pose regressor at 192 x 1088):
every conv is ``kernel_volume * c_in * c_out + c_out``; every trainable batch norm (depth network
only: the motion network's is frozen) adds ``2 c``.
"""

import pytest
import torch

from deepv2cd.models import DeepV2cD, ModelConfig


def conv(k: int, cin: int, cout: int) -> int:
    return k * cin * cout + cout


def bn(c: int) -> int:
    return 2 * c


def deepv2d_motion() -> int:
    n = 0
    # pose regressor on (keyframe, frame j), 6 channels; its 2 x 9 "valid" conv at 192 x 1088
    pose = [(49, 6, 32), (7, 32, 32), (7, 32, 32), (9, 32, 64), (5, 64, 64), (5, 64, 64), (9, 64, 128),
            (9, 128, 128), (9, 128, 256), (9, 256, 256), (9, 256, 256), (9, 256, 256), (9, 256, 256),
            (18, 256, 512), (1, 512, 6)]
    n += sum(conv(*layer) for layer in pose)
    # feature encoder: 7x7, 3 residual blocks of 32, a strided one to 64, 3 more, a 1x1
    n += conv(49, 3, 32) + 3 * 2 * conv(9, 32, 32)
    n += conv(9, 32, 64) + conv(9, 64, 64) + conv(1, 32, 64) + 3 * 2 * conv(9, 64, 64) + conv(1, 64, 64)
    # residual-flow U-Net on 128 channels
    enc = [(49, 128, 32), (49, 32, 32), (25, 32, 64), (25, 64, 64), (9, 64, 128), (9, 128, 128),
           (9, 128, 256), (9, 256, 256), (9, 256, 512), (9, 512, 512)]
    dec = [(9, 512, 256), (9, 512, 256), (9, 256, 128), (9, 256, 128), (9, 128, 64), (9, 128, 64),
           (9, 64, 32), (9, 64, 32), (9, 32, 32), (9, 32, 32), (9, 32, 2), (9, 32, 2)]
    n += sum(conv(*layer) for layer in enc + dec)
    return n


def _preact(k, cin, cout):
    return bn(cin) + conv(k, cin, cout)


def _hg2d(n, dim, expand=64):
    dim2 = dim + expand
    count = 2 * _preact(9, dim, dim) + _preact(9, dim, dim2) + _preact(9, dim2, dim)
    return count + (_hg2d(n - 1, dim2) if n > 1 else _preact(9, dim2, dim2))


def _hg3d(n, dim, expand=48):
    dim2 = dim + expand
    count = 2 * _preact(27, dim, dim) + _preact(27, dim, dim2) + _preact(27, dim2, dim)
    return count + (_hg3d(n - 1, dim2) if n > 1 else 2 * _preact(27, dim2, dim2))


def deepv2d_depth() -> int:
    n = conv(49, 3, 32) + 3 * 2 * _preact(9, 32, 32)
    n += _preact(9, 32, 64) + _preact(9, 64, 64) + conv(1, 32, 64) + 3 * 2 * _preact(9, 64, 64)
    n += 2 * _hg2d(4, 64) + conv(1, 64, 32)
    n += conv(1, 64, 32) + 2 * _preact(27, 32, 32)
    n += 2 * _hg3d(4, 32)
    n += 2 * (bn(32) + conv(27, 32, 32) + conv(27, 32, 32) + conv(1, 32, 1))  # two depth heads
    return n


def uncertainty_head(c_in: int, dim: int, layers: int) -> int:
    widths = [c_in] + [dim] * (layers - 1) + [1]
    return bn(c_in) + sum(conv(27, a, b) for a, b in zip(widths[:-1], widths[1:]))


@pytest.fixture(scope="module")
def paper_counts():
    torch.manual_seed(0)
    return DeepV2cD(ModelConfig.preset("paper")).num_parameters()


def test_paper_preset_matches_deepv2d(paper_counts):
    ref_motion, ref_depth = deepv2d_motion(), deepv2d_depth()
    print(f"\nparameters, paper preset: motion {paper_counts['motion']:,} (DeepV2D {ref_motion:,}), "
          f"depth {paper_counts['depth']:,} (DeepV2D {ref_depth:,}), "
          f"uncertainty head {paper_counts['uncertainty']:,}, total {paper_counts['total']:,}")
    assert 12e6 < ref_motion < 16e6 and 28e6 < ref_depth < 36e6  # DeepV2D: ~14 M and ~32 M
    assert abs(paper_counts["motion"] - ref_motion) <= 0.15 * ref_motion
    assert abs(paper_counts["depth"] - ref_depth) <= 0.15 * ref_depth


def test_uncertainty_head_adds_what_it_should(paper_counts):
    cfg = ModelConfig.preset("paper")
    expected = uncertainty_head(cfg.volume_dim, cfg.uncertainty_dim, cfg.uncertainty_layers)
    assert paper_counts["uncertainty"] == expected == 83_969
    plain = DeepV2cD(cfg.replace(uncertainty_head=False)).num_parameters()
    assert paper_counts["total"] - plain["total"] == expected
