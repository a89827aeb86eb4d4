"""Parameter counts against DeepV2D's TensorFlow networks, counted layer by layer.

The reference tallies are written out from DeepV2D's code (``modules/motion.py``, ``depth.py``,
``networks/hg.py``, ``layer_ops.py``, ``pose_regressors.py``): every conv and transposed conv is
``kernel_volume * c_in * c_out + c_out`` (slim keeps the bias); the depth network's batch norm has
a scale and a shift (``2 c``); the motion encoder's is slim's default, a shift only (``c``). For
DeepV2D's KITTI model (``cfgs/kitti.yaml``: ``STRUCTURE.MODE: concat``, ``MOTION.STACK_FRAMES:
True``, 5 frames at 192 x 1088) the tally gives 13,896,124 motion and 36,652,018 depth parameters.
"""

import pytest
import torch

from deepv2cd.models import DeepV2cD, ModelConfig

# DeepV2D's KITTI model, counted from the TensorFlow code
DEEPV2D_KITTI_MOTION = 13_896_124
DEEPV2D_KITTI_DEPTH = 36_652_018


def conv(k: int, cin: int, cout: int) -> int:
    return k * cin * cout + cout


def _preact(k, cin, cout, bn_per_channel=2):
    return bn_per_channel * cin + conv(k, cin, cout)


def motion_encoder() -> int:
    """7x7/2, 3 residual blocks of 32, a strided one to 64, 3 more, a 1x1; shift-only batch norm."""
    n = conv(49, 3, 32) + 3 * 2 * _preact(9, 32, 32, 1)
    n += _preact(9, 32, 64, 1) + _preact(9, 64, 64, 1) + conv(1, 32, 64) + 3 * 2 * _preact(9, 64, 64, 1)
    return n + conv(1, 64, 64)


def flow_unet() -> int:
    enc = [(49, 128, 32), (49, 32, 32), (25, 32, 64), (25, 64, 64), (9, 64, 128), (9, 128, 128),
           (9, 128, 256), (9, 256, 256), (9, 256, 512), (9, 512, 512)]
    dec = [(9, 512, 256), (9, 512, 256), (9, 256, 128), (9, 256, 128), (9, 128, 64), (9, 128, 64),
           (9, 64, 32), (9, 64, 32), (9, 32, 32), (9, 32, 32), (9, 32, 2), (9, 32, 2)]
    return sum(conv(*layer) for layer in enc + dec)


def pose_regressor(cin: int, cout: int) -> int:
    """Strided CNN at half resolution; at 192 x 1088 its last map is 2 x 9, read by a 2x9 'valid' conv."""
    layers = [(49, cin, 32), (7, 32, 32), (7, 32, 32), (9, 32, 64), (5, 64, 64), (5, 64, 64), (9, 64, 128),
              (9, 128, 128), (9, 128, 256), (9, 256, 256), (9, 256, 256), (9, 256, 256), (9, 256, 256),
              (18, 256, 512), (1, 512, cout)]
    return sum(conv(*layer) for layer in layers)


def _hg(n, dim, expand, k, bottom_convs):
    dim2 = dim + expand
    count = 2 * _preact(k, dim, dim) + _preact(k, dim, dim2) + _preact(k, dim2, dim)
    return count + (_hg(n - 1, dim2, expand, k, bottom_convs) if n > 1 else bottom_convs * _preact(k, dim2, dim2))


def depth_encoder() -> int:
    n = conv(49, 3, 32) + 3 * 2 * _preact(9, 32, 32)
    n += _preact(9, 32, 64) + _preact(9, 64, 64) + conv(1, 32, 64) + 3 * 2 * _preact(9, 64, 64)
    return n + 2 * _hg(4, 64, 64, 9, 1) + conv(1, 64, 32)


def depth_head(cin: int) -> int:
    return 2 * cin + conv(27, cin, 32) + conv(27, 32, 32) + conv(1, 32, 1)


def deepv2d_depth(mode: str) -> int:
    if mode == "concat":  # [F_key, 4 warped] = 160 channels, 3x3x3 conv to 48, residual pair, HG width 48
        n = conv(27, 5 * 32, 48) + 2 * _preact(27, 48, 48)
        return depth_encoder() + n + 2 * _hg(4, 48, 48, 27, 2) + 2 * depth_head(48)
    n = conv(1, 64, 32) + 2 * _preact(27, 32, 32)  # per pair, then the mean over pairs
    return depth_encoder() + n + 2 * _hg(4, 32, 48, 27, 2) + 2 * depth_head(32)


def uncertainty_head(c_in: int, dim: int, layers: int) -> int:
    widths = [c_in] + [dim] * (layers - 1) + [1]
    return 2 * c_in + sum(conv(27, a, b) for a, b in zip(widths[:-1], widths[1:]))


@pytest.fixture(scope="module")
def counts():
    torch.manual_seed(0)
    return {name: DeepV2cD(ModelConfig.preset(name)).num_parameters() for name in ("paper", "deepv2d-kitti")}


def test_the_tally_reproduces_deepv2d_kitti():
    assert motion_encoder() + flow_unet() + pose_regressor(15, 24) == DEEPV2D_KITTI_MOTION
    assert deepv2d_depth("concat") == DEEPV2D_KITTI_DEPTH


def test_deepv2d_kitti_preset_has_deepv2d_kitti_parameters(counts):
    got = counts["deepv2d-kitti"]
    print(f"\ndeepv2d-kitti: motion {got['motion']:,} (DeepV2D {DEEPV2D_KITTI_MOTION:,}), "
          f"depth {got['depth']:,} (DeepV2D {DEEPV2D_KITTI_DEPTH:,}), uncertainty {got['uncertainty']:,}")
    assert got["motion"] == DEEPV2D_KITTI_MOTION
    assert got["depth"] == DEEPV2D_KITTI_DEPTH


def test_paper_preset_is_the_avg_pooling_pairwise_network(counts):
    got = counts["paper"]
    assert got["motion"] == motion_encoder() + flow_unet() + pose_regressor(6, 6) == 13_872_778
    assert got["depth"] == deepv2d_depth("avg") == 32_117_890
    # the two presets differ exactly by the view concatenation and the stacked regressor
    assert counts["deepv2d-kitti"]["motion"] - got["motion"] == pose_regressor(15, 24) - pose_regressor(6, 6)


def test_uncertainty_head_adds_what_it_should(counts):
    cfg = ModelConfig.preset("paper")
    expected = uncertainty_head(cfg.volume_dim, cfg.uncertainty_dim, cfg.uncertainty_layers)
    assert counts["paper"]["uncertainty"] == expected == 83_969
    assert counts["deepv2d-kitti"]["uncertainty"] == uncertainty_head(48, 32, 4)
    plain = DeepV2cD(cfg.replace(uncertainty_head=False)).num_parameters()
    assert counts["paper"]["total"] - plain["total"] == expected
